"""Shared fixtures: each shipped hand is derived once per test session."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rollgen import pipeline

ROOT = Path(__file__).resolve().parent.parent
SPECS = {"two_finger_ellipse": ROOT / "specs" / "two_finger_ellipse.yaml",
         "three_finger_rail": ROOT / "specs" / "three_finger_rail.yaml"}
SPATIAL_SPECS = {"three_finger_ball": ROOT / "specs" / "three_finger_ball.yaml",
                 "three_finger_ellipsoid": ROOT / "specs" / "three_finger_ellipsoid.yaml"}


class Hand:
    """A derived hand with its Python model and random consistent states."""

    def __init__(self, name: str):
        self.name = name
        self.path = SPECS[name]
        self.model = pipeline.model_for(str(self.path))
        self.pm = pipeline.python_for(self.model)
        self.params = self.pm.params
        self.x0 = pipeline.assembled_state(self.model)
        self._states = None
        m = self.model
        self.nq, self.nc = m.nq, m.nc

    @property
    def states(self) -> list[np.ndarray]:
        if self._states is None:
            self._states = pipeline.random_states_for(self.model, 20, seed=1)
        return self._states

    def split(self, x):
        nq, nc = self.nq, self.nc
        return dict(X=x[0:3], Xdot=x[3:6], q=x[6:6 + nq], qdot=x[6 + nq:6 + 2 * nq],
                    xi_o=x[6 + 2 * nq:6 + 2 * nq + nc], xi_f=x[6 + 2 * nq + nc:])

    def velocity(self, x):
        """d(state)/dt for the kinematic part: Xdot, qdot and the contact rates (accelerations 0)."""
        v = np.zeros_like(x)
        nq = self.nq
        v[0:3] = x[3:6]
        v[6:6 + nq] = x[6 + nq:6 + 2 * nq]
        v[6 + 2 * nq:] = self.pm.contact_rates(x, self.params)
        return v


_hands: dict[str, Hand] = {}


@pytest.fixture(scope="session", params=list(SPECS))
def hand(request) -> Hand:
    if request.param not in _hands:
        _hands[request.param] = Hand(request.param)
    return _hands[request.param]


def spec_variant(name: str, replace: dict[str, str]) -> str:
    """The text of a shipped spec with some lines replaced (for variant and bad-input tests)."""
    text = SPECS[name].read_text()
    for old, new in replace.items():
        assert old in text, old
        text = text.replace(old, new)
    return text
