"""Pictures of a simulation (matplotlib; Pillow for the GIF): stick-figure frames like the memo's
Figures 5.1-5.4, an animation, tracking error against the linear error dynamics, friction
ratios and forces.  Numbers only: the geometry comes in as a ``Drawing``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..layout import Layout  # noqa: E402
from .simulate import (Trajectory, cone_ratios, contact_mu, friction_ratios,  # noqa: E402
                       linear_error_prediction, tracking_errors)

INSIDE, OUTSIDE, CONE = "#1f77b4", "#d62728", "0.25"
COLORS = ["#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2"]


@dataclass
class Drawing:
    object_outline: np.ndarray  # (P, 2) in the object frame
    tip_outlines: list[np.ndarray]  # (P, 2) per finger, in its fingertip frame
    pose: Callable  # state -> (chains [(n, 2)], tip frames [(x, y, c, s)])
    names: list[str]


def _rot(c, s, pts):
    return pts @ np.array([[c, s], [-s, c]])


def _extent(drawing: Drawing, traj: Trajectory, idx) -> tuple:
    pts = []
    for k in idx:
        chains, _ = drawing.pose(traj.state[k])
        pts += [c for c in chains]
        x, y, th = traj.state[k][:3]
        pts.append(_rot(np.cos(th), np.sin(th), drawing.object_outline) + [x, y])
    allp = np.vstack(pts)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    pad = 0.12 * max(hi - lo)
    return lo[0] - pad, hi[0] + pad, lo[1] - pad, hi[1] + pad


def draw_hand(ax, drawing: Drawing, traj: Trajectory, k: int, mu, force_scale: float, t_label=True,
              cone_len: float = 0.3):
    """One snapshot: links as segments, joints as dots, outlines, contact forces with their
    friction cones (dotted); a force outside its cone is red.  ``mu``: one value or one per
    contact (``simulate.contact_mu``)."""
    x, y, th = traj.state[k][:3]
    obj = _rot(np.cos(th), np.sin(th), drawing.object_outline) + [x, y]
    ax.fill(obj[:, 0], obj[:, 1], color="0.88", zorder=1)
    ax.plot(obj[:, 0], obj[:, 1], color="0.2", lw=1.2, zorder=2)
    ax.plot([x], [y], "+", color="0.2", ms=6, zorder=3)
    chains, tips = drawing.pose(traj.state[k])
    for i, (chain, tip) in enumerate(zip(chains, tips)):
        col = COLORS[i % len(COLORS)]
        ax.plot(chain[:, 0], chain[:, 1], "-", color=col, lw=2.2, zorder=4)
        ax.plot(chain[:-1, 0], chain[:-1, 1], "o", color=col, ms=4, zorder=5)
        out = _rot(tip[2], tip[3], drawing.tip_outlines[i]) + tip[:2]
        ax.plot(out[:, 0], out[:, 1], color=col, lw=1.4, zorder=4)
    nc = len(chains)
    frames = traj.frames[k].reshape(nc, 4)
    fc = traj.fc[k].reshape(nc, 2)
    mu = np.broadcast_to(np.asarray(mu, float), (nc,))
    _, ratio = cone_ratios(traj.fc[k], traj.frames[k], mu)
    for i in range(nc):
        p, n = frames[i, :2], frames[i, 2:]
        t = np.array([-n[1], n[0]])
        for sgn in (1, -1):  # cone edges: n +- mu t, drawn from the contact point, dotted
            e = (n + sgn * mu[i] * t) / np.hypot(1, mu[i])
            ax.plot([p[0], p[0] + cone_len * e[0]], [p[1], p[1] + cone_len * e[1]], ":", color=CONE, lw=1.0, zorder=6)
        f = fc[i] * force_scale
        col = OUTSIDE if ratio[0, i] > 1 else INSIDE
        ax.annotate("", xy=p + f, xytext=p, arrowprops=dict(arrowstyle="-|>", color=col, lw=1.8), zorder=7)
    if t_label:
        ax.set_title(f"t = {traj.t[k]:.2f} s", fontsize=9)
    ax.set_aspect("equal")


def _force_scale(traj: Trajectory, extent) -> float:
    mags = np.linalg.norm(traj.fc.reshape(len(traj.t), -1, 2), axis=2)
    peak = float(np.nanpercentile(mags, 95)) if mags.size else 1.0  # robust to the start-up transient
    return 0.3 * max(extent[1] - extent[0], extent[3] - extent[2]) / max(peak, 1e-9)


def plot_frames(drawing: Drawing, traj: Trajectory, man: dict, path: Path, title: str, n: int = 8) -> None:
    idx = np.linspace(0, len(traj.t) - 1, n).astype(int)
    ext = _extent(drawing, traj, idx)
    scale = _force_scale(traj, ext)
    cols = 4
    rows = int(np.ceil(n / cols))
    aspect = (ext[3] - ext[2]) / (ext[1] - ext[0])
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, (3.2 * aspect + 0.5) * rows + 0.5), squeeze=False)
    for ax, k in zip(axes.ravel(), idx):
        draw_hand(ax, drawing, traj, int(k), contact_mu(man), scale)
        ax.set_xlim(ext[0], ext[1])
        ax.set_ylim(ext[2], ext[3])
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[len(idx):]:
        ax.axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("x [m]", fontsize=8)
    for ax in axes[:, 0]:
        ax.set_ylabel("y [m]", fontsize=8)
    fig.suptitle(f"{title}   (arrows: contact forces, 1 m of arrow = {1 / scale:.2g} N; dotted: friction cones; "
                 "red: outside the cone)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def animate(drawing: Drawing, traj: Trajectory, man: dict, path: Path, title: str, frames: int = 50, fps: int = 10) -> None:
    from matplotlib.animation import FuncAnimation, PillowWriter

    idx = np.linspace(0, len(traj.t) - 1, frames).astype(int)
    ext = _extent(drawing, traj, idx)
    scale = _force_scale(traj, ext)
    fig, ax = plt.subplots(figsize=(4.6, 4.4))

    def update(j):
        ax.clear()
        draw_hand(ax, drawing, traj, int(idx[j]), contact_mu(man), scale, t_label=False)
        ax.set_xlim(ext[0], ext[1])
        ax.set_ylim(ext[2], ext[3])
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(f"{title}  t = {traj.t[idx[j]]:.2f} s", fontsize=9)

    anim = FuncAnimation(fig, update, frames=len(idx))
    anim.save(str(path), writer=PillowWriter(fps=fps), dpi=60)
    plt.close(fig)


def plot_tracking(traj: Trajectory, man: dict, params, path: Path, title: str) -> None:
    """Tracking error E = X_d - X against the linear error dynamics (CHS 4.15).  Planar: x, y,
    theta on one axis.  Spatial: the position error (linear, ERRATA E8) and, on a second panel,
    the angle of R_d R^T (not linear)."""
    lay = Layout.from_manifest(man)
    err = tracking_errors(traj, lay)
    E = err["linear"]
    pred = linear_error_prediction(E[0], err["linear_rate"][0], float(params[0]), float(params[1]), traj.t)
    dev = float(np.max(np.abs(E - pred)))
    if lay.dim == 2:
        fig, ax = plt.subplots(figsize=(7, 3.6))
        axes = [ax]
        comps = (("x", "m"), ("y", "m"), ("θ", "rad"))
    else:
        fig, axes = plt.subplots(1, 2, figsize=(11, 3.6))
        ax = axes[0]
        comps = (("x", "m"), ("y", "m"), ("z", "m"))
    for j, (lab, unit) in enumerate(comps):
        ax.plot(traj.t, E[:, j], color=COLORS[j], lw=1.8, label=f"E_{lab} [{unit}]")
        ax.plot(traj.t, pred[:, j], "--", color="k", lw=0.9, label="Ë + K_v Ė + K_p E = 0" if j == 0 else None)
    ax.set_xlabel("t [s]")
    ax.legend(fontsize=8)
    if lay.dim == 2:
        ax.set_ylabel("tracking error E = X_d − X")
        ax.set_title(f"{title}: tracking error (max deviation from the linear error dynamics {dev:.1e})", fontsize=9)
    else:
        ax.set_ylabel("position error p_d − p [m]")
        ax.set_title(f"position error (max deviation from the linear error dynamics {dev:.1e})", fontsize=9)
        ang = err["orientation"]
        axes[1].plot(traj.t, ang, color=COLORS[3], lw=1.8, label="angle of R_d Rᵀ [rad]")
        axes[1].set_xlabel("t [s]")
        axes[1].set_ylabel("orientation error [rad]")
        axes[1].set_title(f"orientation error (max {float(np.max(ang)):.2e} rad, final {float(ang[-1]):.1e})",
                          fontsize=9)
        axes[1].set_ylim(bottom=0)
        axes[1].legend(fontsize=8)
        fig.suptitle(f"{title}: tracking error", fontsize=10)
    for a in axes:
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_friction(traj: Trajectory, man: dict, path: Path, title: str) -> None:
    _, ratio = friction_ratios(traj, man)
    fig, ax = plt.subplots(figsize=(7, 3.6))
    cap = 3.0
    for i, f in enumerate(man["fingers"]):
        r = np.where(np.isfinite(ratio[:, i]), ratio[:, i], np.nan)
        ax.plot(traj.t, np.clip(r, 0, cap), color=COLORS[i % len(COLORS)], lw=1.5, label=f"{f['name']}")
        lost = ~np.isfinite(ratio[:, i])
        if lost.any():
            ax.plot(traj.t[lost], np.full(lost.sum(), cap), "|", color=COLORS[i % len(COLORS)], ms=8)
    ax.axhline(1.0, color=OUTSIDE, lw=1.2, ls="--", label="cone edge (ratio 1)")
    ax.set_ylim(0, cap * 1.05)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|f_t| / (μ f_n)")
    ax.set_title(f"{title}: friction ratio per contact (ticks at the top: f_n ≤ 0, contact lost)", fontsize=9)
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_forces(traj: Trajectory, man: dict, path: Path, title: str) -> None:
    """Per contact the normal force f_n and the tangential force (planar: signed f_t along the
    tangent (-n_y, n_x); spatial: |f_t|), and the internal and manipulation force."""
    fn, _ = friction_ratios(traj, man)
    K, nc = fn.shape
    d = Layout.from_manifest(man).dim
    f = traj.fc.reshape(K, nc, d)
    n = traj.frames.reshape(K, nc, 2 * d)[:, :, d:]
    if d == 2:
        ft, ft_name = f[:, :, 0] * (-n[:, :, 1]) + f[:, :, 1] * n[:, :, 0], "f_t"
    else:
        ft, ft_name = np.linalg.norm(f - fn[:, :, None] * n, axis=2), "|f_t|"
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for i, fi in enumerate(man["fingers"]):
        col = COLORS[i % len(COLORS)]
        axes[0].plot(traj.t, fn[:, i], color=col, lw=1.5, label=f"f_n {fi['name']}")
        axes[0].plot(traj.t, ft[:, i], "--", color=col, lw=1.0, label=f"{ft_name} {fi['name']}")
    axes[0].axhline(0, color="k", lw=0.6)
    axes[0].set_xlabel("t [s]")
    axes[0].set_ylabel("contact force [N]")
    axes[0].set_title("normal (solid) and tangential (dashed) contact forces" if d == 2 else
                      "normal f_n (solid) and tangential |f_t| (dashed) contact forces", fontsize=9)
    axes[0].legend(fontsize=7, ncol=2)
    axes[1].plot(traj.t, np.linalg.norm(traj.fN, axis=1), color="k", lw=1.5, label="|f_N| (internal)")
    axes[1].plot(traj.t, np.linalg.norm(traj.fc - traj.fN, axis=1), color=COLORS[2], lw=1.2,
                 label="|f_c − f_N| (manipulation)")
    axes[1].set_xlabel("t [s]")
    axes[1].set_ylabel("force [N]")
    axes[1].set_title("internal and manipulation force", fontsize=9)
    axes[1].legend(fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_slip(t: np.ndarray, slip_speed: np.ndarray, gap: np.ndarray, in_contact: np.ndarray, names: list[str],
              loss_gap: float, path: Path, title: str) -> None:
    """A physics plant's contacts: slip speed (log scale) and gap per contact over time, the
    periods without contact shaded, the gap at which a contact counts as lost dashed."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for i, name in enumerate(names):
        col = COLORS[i % len(COLORS)]
        axes[0].semilogy(t, np.maximum(slip_speed[:, i], 1e-12), color=col, lw=1.2, label=name)
        axes[1].plot(t, gap[:, i], color=col, lw=1.2, label=name)
        off = ~in_contact[:, i]
        for ax in axes:
            if off.any():
                ax.fill_between(t, 0, 1, where=off, color=col, alpha=0.15, transform=ax.get_xaxis_transform(),
                                label=f"{name}: no contact" if ax is axes[0] else None)
    axes[1].axhline(loss_gap, color=OUTSIDE, ls="--", lw=1.0, label="contact lost")
    axes[1].axhline(0, color="k", lw=0.6)
    axes[0].set_ylabel("slip speed [m/s]")
    axes[1].set_ylabel("gap [m] (< 0: penetration)")
    axes[0].set_title("tangential speed of the fingertip relative to the object", fontsize=9)
    axes[1].set_title("gap along the normal", fontsize=9)
    for ax in axes:
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def write_pictures(out: Path, drawing: Drawing, traj: Trajectory, man: dict, params, title: str,
                   gif: bool = True) -> list[str]:
    """frames.png, tracking.png, friction.png, forces.png (and animation.gif) in ``out``; a
    spatial hand's ``drawing`` is a ``plot3d.Drawing3D`` and its scenes are drawn in 3-D."""
    out = Path(out)
    from .plot3d import Drawing3D, animate_3d, plot_frames_3d

    spatial = isinstance(drawing, Drawing3D)
    if spatial:
        plot_frames_3d(drawing, traj, man, params, out / "frames.png", title)
    else:
        plot_frames(drawing, traj, man, out / "frames.png", title)
    plot_tracking(traj, man, params, out / "tracking.png", title)
    plot_friction(traj, man, out / "friction.png", title)
    plot_forces(traj, man, out / "forces.png", title)
    names = ["frames.png", "tracking.png", "friction.png", "forces.png"]
    if gif:
        if spatial:
            animate_3d(drawing, traj, man, params, out / "animation.gif", title)
        else:
            animate(drawing, traj, man, out / "animation.gif", title)
        names.append("animation.gif")
    return names


def plot_grasp(series: dict, path: Path, title: str) -> None:
    """Grasp quality along the motion: the indices of Section 3, epsilon_l1 and cond(J-bar)."""
    t = np.asarray(series["t"])
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    axes[0].plot(t, series["manipulability_index"], color=COLORS[0], label="σ_min(G J̄⁻ᵀ) manipulability")
    axes[0].plot(t, series["force_closure_index"], color=COLORS[1], label="σ_max(G J̄⁻ᵀ) force closure")
    axes[0].set_ylabel("singular value")
    axes[1].plot(t, series["epsilon_l1"], color=COLORS[2], label="ε_L1 (Ferrari–Canny)")
    axes[1].plot(t, series["prehensility_margin"], color=COLORS[3], ls="--", label="prehensility LP margin")
    axes[1].set_ylabel("quality")
    axes[2].plot(t, series["cond_jbar"], color="k", label="cond₂(J̄)")
    axes[2].set_ylabel("condition number")
    lost = [tk for tk, fc in zip(t, series["force_closure"]) if not fc]
    for ax in axes:
        for tk in lost:
            ax.axvline(tk, color=OUTSIDE, alpha=0.15, lw=2)
        ax.set_xlabel("t [s]")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{title}: grasp quality along the motion" + (" (red: not force closure)" if lost else
                                                                 " (force closure throughout)"), fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
