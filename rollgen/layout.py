"""Where every number sits in the vectors passed to and from the generated code.

One object for planar (DIM 2) and spatial (DIM 3) hands, built from the dimension and the
fingers' joint counts; the C header's index macros, model.json's ``layout`` and every runtime
module (simulation harness, assembly, validation, plots, firmware) read it instead of literal
offsets.  Plain integers: no SymPy, no numerics.

    state = [pose, twist, q (NQ), qdot (NQ), xi_o, xi_f]
        planar:  pose = (x, y, theta), twist = (xdot, ydot, thetadot), one parameter per contact
        spatial: pose = (p (3), Q (4)), twist = (v (3), omega (3)), (u, v) per contact
    ref   = [pose_d, twist_d, accel_d]     (9 planar, 19 spatial)
    acc   = [twist_dot, qddot]             (3 + NQ, 6 + NQ)
    fc, fN: DIM per contact; frames, residual: 2 DIM per contact (point then normal);
    G: NTWIST x DIM NC; Jbar: DIM NC x NQ, one DIM x DIM block per finger.

Example: ``Layout.of(2, [2, 2])`` (the memo's two-finger hand) has state q at 6:10, qdot at
10:14, xi_o at 14:16 and xi_f at 16:18 (NSTATE 18)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Layout:
    dim: int  # 2 (planar) or 3 (spatial)
    joints: tuple[int, ...]  # joints per finger, in spec order
    state: dict[str, slice] = field(init=False, compare=False)
    ref: dict[str, slice] = field(init=False, compare=False)

    def __post_init__(self):
        if self.dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, not {self.dim}")
        pose = {"position": self.dim, "orientation": 1 if self.dim == 2 else 4}
        twist = {"velocity": self.dim, "angular_velocity": 1 if self.dim == 2 else 3}
        sizes = [*pose.items(), *twist.items(), ("q", self.nq), ("qdot", self.nq),
                 ("xi_o", self.nxi * self.nc), ("xi_f", self.nxi * self.nc)]
        state = _segments(sizes)
        state["pose"] = slice(0, state["orientation"].stop)
        state["twist"] = slice(state["velocity"].start, state["angular_velocity"].stop)
        state["xi"] = slice(state["xi_o"].start, state["xi_f"].stop)
        ref = _segments([("pose_d", self.npose), ("twist_d", self.ntwist), ("accel_d", self.ntwist)])
        object.__setattr__(self, "state", state)
        object.__setattr__(self, "ref", ref)

    @classmethod
    def of(cls, dim: int, joints) -> Layout:
        return cls(int(dim), tuple(int(n) for n in joints))

    @classmethod
    def from_manifest(cls, man: dict) -> Layout:
        """The layout of a generated hand from its model.json."""
        return cls.of(man.get("space", 2), [len(f["joints"]) for f in man["fingers"]])

    # sizes ------------------------------------------------------------------------------
    @property
    def nq(self) -> int:
        return sum(self.joints)

    @property
    def nc(self) -> int:
        return len(self.joints)

    @property
    def nxi(self) -> int:
        """Contact parameters per contact on each body: 1 on a curve, 2 on a surface."""
        return self.dim - 1

    @property
    def npose(self) -> int:
        return 3 if self.dim == 2 else 7

    @property
    def ntwist(self) -> int:
        """Object velocity coordinates: 3 planar (xdot, ydot, thetadot), 6 spatial (v, omega)."""
        return 3 if self.dim == 2 else 6

    @property
    def nstate(self) -> int:
        return self.state["xi_f"].stop

    @property
    def nref(self) -> int:
        return self.ref["accel_d"].stop

    def sizes(self) -> dict[str, int]:
        """Lengths of the output arrays (C macros NAME_N<KEY>, model.json)."""
        nc, d = self.nc, self.dim
        return {"twist": self.ntwist, "acc": self.ntwist + self.nq, "fc": d * nc, "xi_dot": 2 * self.nxi * nc,
                "g_rows": self.ntwist, "g_cols": d * nc, "jbar_rows": d * nc, "frames": 2 * d * nc,
                "residual": 2 * d * nc, "xi": self.nxi}

    # per finger ---------------------------------------------------------------------------
    def joints_of(self, i: int) -> slice:
        """Finger i's joints within q (and qdot, tau, Jbar's columns)."""
        a = sum(self.joints[:i])
        return slice(a, a + self.joints[i])

    def rows_of(self, i: int) -> slice:
        """Contact i's rows of Jbar (and its entries of fc, fN and G's columns)."""
        return slice(self.dim * i, self.dim * (i + 1))

    def xi_of(self, i: int, side: str) -> slice:
        """Contact i's parameters on the object (side 'o') or the fingertip ('f') in the state."""
        a = self.state[f"xi_{side}"].start + self.nxi * i
        return slice(a, a + self.nxi)

    def finger_variables(self, i: int) -> dict[str, int]:
        """Finger i's state indices by the names a spec's ``hold`` uses: planar xi_o, xi_f,
        q1, q2, ...; spatial u_o, v_o, u_f, v_f, q1, q2, q3."""
        out: dict[str, int] = {}
        for side in ("o", "f"):
            s = self.xi_of(i, side)
            names = [f"xi_{side}"] if self.dim == 2 else [f"u_{side}", f"v_{side}"]
            out.update(zip(names, range(s.start, s.stop)))
        q0 = self.state["q"].start + self.joints_of(i).start
        out.update({f"q{j + 1}": q0 + j for j in range(self.joints[i])})
        return out

    # emitted forms ----------------------------------------------------------------------
    def to_json(self) -> dict:
        """model.json's ``layout``: [offset, length] of every segment and the array sizes."""
        seg = lambda d: {k: [s.start, s.stop - s.start] for k, s in d.items()}  # noqa: E731
        return {"dim": self.dim, "state": seg(self.state), "ref": seg(self.ref), "sizes": self.sizes()}

    def macros(self) -> list[tuple[str, int, str]]:
        """(suffix, value, comment) of the header's layout macros: NAME_<suffix>."""
        out = [(f"STATE_{k.upper()}_OFFSET", s.start, f"state[{s.start}:{s.stop}] {k}")
               for k, s in self.state.items()]
        out += [(f"REF_{k.upper()}_OFFSET", s.start, f"ref[{s.start}:{s.stop}] {k}") for k, s in self.ref.items()]
        doc = {"twist": "object velocity coordinates", "acc": "acc = [twist_dot, qddot]",
               "fc": "contact forces (also fN): DIM per contact", "xi_dot": "contact-parameter rates",
               "g_rows": "rows of G", "g_cols": "columns of G (= rows of Jbar)", "jbar_rows": "rows of Jbar",
               "frames": "contact_frames: point and inward normal per contact",
               "residual": "constraint_residual: 2 DIM per contact", "xi": "contact parameters per body and contact"}
        out += [(k.upper() if k.startswith(("g_", "jbar_")) else f"N{k.upper()}", v, doc[k])
                for k, v in self.sizes().items()]
        return out


def _segments(sizes) -> dict[str, slice]:
    out, a = {}, 0
    for name, n in sizes:
        out[name] = slice(a, a + n)
        a += n
    return out
