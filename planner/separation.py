"""The separation each pair of UAVs is planned with: R plus the tracking margin, but never more
than the formation itself allows.

At the rendezvous the UAVs sit at their formation points, so a pair whose points are closer than
R + margin can only be planned with what the formation gives it (never less than R, which the
scenario loader guarantees the formation keeps). A small allowance keeps the terminal node
feasible.
"""

from __future__ import annotations

import numpy as np
from rendezvous.planner.scenario import Scenario

TERMINAL_ALLOWANCE = 2.0  # m below the formation distance the requirement stops


def required_separation(scenario: Scenario, points: tuple[int, ...]) -> np.ndarray:
    """(N, N) planned minimum distance between UAVs i and j (diagonal: 0)."""
    offs = scenario.formation.offsets[list(points)]
    d = np.linalg.norm(offs[:, None, :] - offs[None, :, :], axis=-1)
    want = scenario.planning_separation
    out = np.clip(d - TERMINAL_ALLOWANCE, scenario.separation, want)
    np.fill_diagonal(out, 0.0)
    return out
