"""Pictures of a spatial (3-D) simulation on matplotlib's 3-D axes (mpl_toolkits.mplot3d):
snapshots of the hand -- the object's surface in its pose, each finger as sticks through its
joint origins with its fingertip surface, the contact forces as arrows (red outside their
friction cone, blue inside) and the friction cones as rays at atan(mu) about the inward
normal -- and an animation of the same scene.  Tracking, friction and force plots are the
dimension-generic ones of ``plot``.  Numbers only: the geometry comes in as a ``Drawing3D``
(built on the SymPy side by ``rollgen.emit.drawing``)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Line3DCollection  # noqa: E402

from ..layout import Layout  # noqa: E402
from . import quaternion  # noqa: E402
from .plot import COLORS, CONE, INSIDE, OUTSIDE  # noqa: E402
from .simulate import Trajectory, cone_ratios, contact_mu  # noqa: E402

# parameter rectangle the surfaces are drawn over: (u, v) = (longitude, latitude), the chart of
# the built-in sphere and ellipsoid (poles at v = +-pi/2) and of the shipped general surfaces
U_RANGE = (0.0, 2.0 * np.pi)
V_RANGE = (-0.5 * np.pi, 0.5 * np.pi)


@dataclass
class Drawing3D:
    """The geometry of a spatial hand as numeric callables (no SymPy).

    object_surface(u, v, params) and tip_surfaces[i](u, v, params): points c(u, v) of the
    object's (object frame) and finger i's fingertip surface (fingertip frame), arrays of u, v
    broadcast, returned with a leading axis of 3; pose(state, params) -> (chains, tips): per
    finger the (k, 3) stick points (finger base, joint origins, fingertip frame origin) and the
    fingertip frame (origin (3,), rotation (3, 3)), base frame."""

    object_surface: Callable
    tip_surfaces: list[Callable]
    pose: Callable
    names: list[str]


def surface_mesh(surf: Callable, params, nu: int, nv: int) -> np.ndarray:
    """(nu, nv, 3) points of a surface over the (u, v) rectangle, its body frame."""
    u, v = np.meshgrid(np.linspace(*U_RANGE, nu), np.linspace(*V_RANGE, nv), indexing="ij")
    pts = [np.broadcast_to(np.asarray(c, float), u.shape) for c in surf(u, v, params)]
    return np.stack(pts, axis=-1)


class Scene:
    """Everything drawn at one sample, in the base frame, with the meshes shared over a run."""

    def __init__(self, drawing: Drawing3D, traj: Trajectory, man: dict, params, obj_res=(25, 13), tip_res=(12, 7)):
        self.drawing, self.traj, self.man = drawing, traj, man
        self.params = np.asarray(params, float)
        self.lay = Layout.from_manifest(man)
        self.mu = contact_mu(man)
        self.obj_mesh = surface_mesh(drawing.object_surface, self.params, *obj_res)
        self.tip_meshes = [surface_mesh(s, self.params, *tip_res) for s in drawing.tip_surfaces]

    def object_at(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        x = self.traj.state[k]
        p = x[self.lay.state["position"]]
        R = quaternion.rotation(x[self.lay.state["orientation"]])
        return p, self.obj_mesh @ R.T + p

    def hand_at(self, k: int):
        chains, tips = self.drawing.pose(self.traj.state[k], self.params)
        return chains, [m @ R.T + o for m, (o, R) in zip(self.tip_meshes, tips)]

    def extent(self, idx) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) corners of a box holding the scene at all samples ``idx``, padded."""
        pts = []
        for k in idx:
            chains, tips = self.hand_at(int(k))
            pts += [c for c in chains] + [t.reshape(-1, 3) for t in tips] + [self.object_at(int(k))[1].reshape(-1, 3)]
        allp = np.vstack(pts)
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        pad = 0.06 * float(np.max(hi - lo))
        return lo - pad, hi + pad

    def force_scale(self, size: float) -> float:
        """Metres of arrow per newton: the 95th percentile force is 0.2 ``size`` long."""
        nc = self.lay.nc
        mags = np.linalg.norm(self.traj.fc.reshape(len(self.traj.t), nc, 3), axis=2)
        peak = float(np.nanpercentile(mags, 95)) if mags.size else 1.0  # robust to the start-up transient
        return 0.2 * size / max(peak, 1e-9)


def _perp(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing the unit n to a right-handed orthonormal frame."""
    a = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    t1 = np.cross(n, a)
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(n, t1)


def cone_rays(p: np.ndarray, n: np.ndarray, mu: float, length: float, rays: int = 8) -> np.ndarray:
    """(rays, 3) end points of friction-cone generators from contact point p: unit directions at
    the angle atan(mu) about the inward normal n, ``length`` long."""
    n = n / np.linalg.norm(n)
    t1, t2 = _perp(n)
    phi = np.linspace(0, 2 * np.pi, rays, endpoint=False)
    alpha = np.arctan(mu)
    d = np.cos(alpha) * n[None, :] + np.sin(alpha) * (np.cos(phi)[:, None] * t1 + np.sin(phi)[:, None] * t2)
    return p[None, :] + length * d


def draw_scene(ax, scene: Scene, k: int, force_scale: float, cone_len: float, palm: np.ndarray | None = None):
    """One snapshot on 3-D axes ``ax``."""
    traj, lay = scene.traj, scene.lay
    nc = lay.nc
    if palm is not None:  # the finger bases joined, for orientation (not a modelled body)
        ring = np.vstack([palm, palm[:1]])
        ax.plot(ring[:, 0], ring[:, 1], ring[:, 2], color="0.6", lw=1.0, ls="-", zorder=1)
    p, obj = scene.object_at(k)
    ax.plot_surface(obj[..., 0], obj[..., 1], obj[..., 2], color="0.8", alpha=0.15, linewidth=0, shade=False)
    ax.plot_wireframe(obj[..., 0], obj[..., 1], obj[..., 2], color="0.5", lw=0.35, alpha=0.45)
    ax.plot([p[0]], [p[1]], [p[2]], "+", color="0.2", ms=6)
    chains, tips = scene.hand_at(k)
    for i, (chain, tip) in enumerate(zip(chains, tips)):
        col = COLORS[i % len(COLORS)]
        ax.plot_surface(tip[..., 0], tip[..., 1], tip[..., 2], color=col, alpha=0.35, linewidth=0, shade=False)
        ax.plot_wireframe(tip[..., 0], tip[..., 1], tip[..., 2], color=col, lw=0.4, alpha=0.8)
        ax.plot(chain[:, 0], chain[:, 1], chain[:, 2], "-", color=col, lw=3.0)
        ax.plot(chain[:-1, 0], chain[:-1, 1], chain[:-1, 2], "o", color=col, ms=4.5, mec="k", mew=0.5)
        ax.plot(chain[:1, 0], chain[:1, 1], chain[:1, 2], "s", color=col, ms=6, mec="k", mew=0.5)
    frames = traj.frames[k].reshape(nc, 6)
    fc = traj.fc[k].reshape(nc, 3)
    _, ratio = cone_ratios(traj.fc[k], traj.frames[k], scene.mu, 3)
    segments = []
    for i in range(nc):  # the cones: generators and rim, one collection (no autoscaling per line)
        pc, n = frames[i, :3], frames[i, 3:]
        ends = cone_rays(pc, n, float(scene.mu[i]), cone_len)
        segments += [[pc, e] for e in ends] + [[a, b] for a, b in zip(ends, np.roll(ends, -1, axis=0))]
    ax.add_collection3d(Line3DCollection(segments, colors=CONE, linewidths=0.6, alpha=0.8))
    for i in range(nc):
        pc = frames[i, :3]
        f = fc[i] * force_scale
        col = OUTSIDE if not ratio[0, i] <= 1 else INSIDE
        ax.quiver(pc[0], pc[1], pc[2], f[0], f[1], f[2], color=col, lw=2.0, arrow_length_ratio=0.25)
        ax.plot([pc[0]], [pc[1]], [pc[2]], "o", color=col, ms=3)


def _setup_axes(ax, box: tuple[np.ndarray, np.ndarray], view, labels: bool = True, ticks: int = 7,
                zoom: float = 1.05):
    """Fixed limits, equal aspect (the box's sides in proportion), orthographic view."""
    lo, hi = box
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(hi - lo), zoom=zoom)
    ax.set_proj_type("ortho")  # no perspective: touching bodies look touching, lengths compare
    ax.view_init(elev=view[0], azim=view[1])
    ax.tick_params(labelsize=ticks, pad=0)
    if labels:
        ax.set_xlabel("x [m]", fontsize=ticks + 1, labelpad=-4)
        ax.set_ylabel("y [m]", fontsize=ticks + 1, labelpad=-4)
        ax.set_zlabel("z [m]", fontsize=ticks + 1, labelpad=-4)
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(matplotlib.ticker.MaxNLocator(4))


def _palm(scene: Scene) -> np.ndarray | None:
    chains, _ = scene.hand_at(0)
    bases = np.array([c[0] for c in chains])
    return bases if len(bases) >= 3 else None


def _legend_handles(scene: Scene) -> list:
    h = [Line2D([], [], color=COLORS[i % len(COLORS)], lw=3, marker="o", ms=4, label=f"finger {n}")
         for i, n in enumerate(scene.drawing.names)]
    h += [Line2D([], [], color=INSIDE, lw=2, label="contact force (inside cone)"),
          Line2D([], [], color=OUTSIDE, lw=2, label="contact force (outside cone)"),
          Line2D([], [], color=CONE, lw=0.8, label="friction cone (half angle atan μ)"),
          Line2D([], [], color="0.6", lw=1.0, label="finger bases (palm)")]
    return h


VIEW = (28, -60)


def _arrow_unit(scale: float, size: float) -> str:
    """'1 cm of arrow = 0.62 N' (cm for a hand under half a metre, else m)."""
    unit, length = ("cm", 0.01) if size < 0.5 else ("m", 1.0)
    return f"1 {unit} of arrow = {length / scale:.3g} N"


def _framing(scene: Scene, n: int):
    """For n snapshots: their sample indices, the common box, its size, the force scale, the cone
    length and the palm outline."""
    idx = np.linspace(0, len(scene.traj.t) - 1, n).astype(int)
    box = scene.extent(idx)
    size = float(np.max(box[1] - box[0]))
    return idx, box, size, scene.force_scale(size), 0.12 * size, _palm(scene)


def plot_frames_3d(drawing: Drawing3D, traj: Trajectory, man: dict, params, path: Path, title: str,
                   n: int = 8) -> None:
    scene = Scene(drawing, traj, man, params)
    idx, box, size, scale, cone_len, palm = _framing(scene, n)
    cols = 4
    rows = int(np.ceil(n / cols))
    fig = plt.figure(figsize=(4.2 * cols, 4.0 * rows + 0.9))
    for j, k in enumerate(idx):
        ax = fig.add_subplot(rows, cols, j + 1, projection="3d")
        draw_scene(ax, scene, int(k), scale, cone_len, palm)
        _setup_axes(ax, box, VIEW)
        ax.set_title(f"t = {traj.t[k]:.2f} s", fontsize=9, pad=-2)
    fig.legend(handles=_legend_handles(scene), loc="lower center", ncol=len(drawing.names) + 5, fontsize=8,
               frameon=False)
    fig.suptitle(f"{title}   (arrows: contact forces on the object, {_arrow_unit(scale, size)}; grey rays: "
                 "friction cones; red: outside the cone)", fontsize=10)
    fig.subplots_adjust(left=0.0, right=0.98, bottom=0.05, top=0.93, wspace=0.1, hspace=0.06)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def animate_3d(drawing: Drawing3D, traj: Trajectory, man: dict, params, path: Path, title: str, frames: int = 50,
               fps: int = 10) -> None:
    from matplotlib.animation import PillowWriter

    scene = Scene(drawing, traj, man, params, obj_res=(22, 12), tip_res=(10, 6))
    idx, box, size, scale, cone_len, palm = _framing(scene, frames)
    fig = plt.figure(figsize=(5.0, 5.0))
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    fig.subplots_adjust(left=0.0, right=0.94, bottom=0.03, top=0.93)
    _setup_axes(ax, box, VIEW)
    ax.set_autoscale_on(False)
    fixed = set(ax.get_children())  # the axes themselves stay; each frame's artists are replaced

    def update(j):
        for a in set(ax.get_children()) - fixed:
            a.remove()
        draw_scene(ax, scene, int(idx[j]), scale, cone_len, palm)
        ax.set_title(f"{title}\nt = {traj.t[idx[j]]:.2f} s   (arrows: {_arrow_unit(scale, size)})", fontsize=8)

    writer = PillowWriter(fps=fps)
    with writer.saving(fig, str(path), dpi=80):  # one draw per frame (FuncAnimation.save draws twice)
        for j in range(len(idx)):
            update(j)
            writer.grab_frame()
    plt.close(fig)
