"""The SCP iterate: a trajectory of every UAV at the nodes, and the formation's location."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Nominal:
    """A trajectory of every UAV: states (N, K+1, 6), controls (N, K+1, 3), formation (2,)."""

    states: np.ndarray
    controls: np.ndarray
    formation: np.ndarray

    def copy(self) -> Nominal:
        return Nominal(self.states.copy(), self.controls.copy(), self.formation.copy())
