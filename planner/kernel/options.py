"""How a subproblem is formed: `TranscriptionOptions`, and which avoidance constraints it has."""

from __future__ import annotations

from dataclasses import dataclass

OBJECTIVES = ("l2", "energy")


@dataclass(frozen=True)
class TranscriptionOptions:
    objective: str = "l2"  # "l2": sum ||u|| h (SOCP), "energy": sum ||u||^2 h (QP)
    discretization: str = "foh"  # "foh" (exact, first-order hold) or "trapezoid" (the paper's)
    substeps: int = 4  # RK4 steps per interval for "foh"
    soft: bool = False  # the penalized form with slacks (never infeasible)
    defect_weight: float = 1e4  # penalty per scaled unit of virtual control
    avoid_weight: float = 1e3  # penalty per unit of avoidance slack (AVOID_SLACK_SCALE metres)
    energy_weight: float = 1e3  # penalty per unit of energy slack
    active_set: bool = True  # avoidance rows only where the trust region can make them active
    active_reach_cap: float = 150.0  # m: rows farther than this from binding wait for the next step
    midpoint_speed: bool = False  # the speed bounds also at each interval's midpoint
    margin_freeze_trust: float = 25.0  # m: below this position trust the chord margins stay fixed
    zone_polygon: int = 0  # 0: the zone as second-order cones; M > 2: an inscribed M-gon (for QPs)
    # the separation rows of this many nodes before the rendezvous node are linearized along the
    # pair's formation offset (where the pair ends) instead of along the nominal where the
    # nominal's half-space would cut off the formation's own relative position and the nominal
    # points within 60 degrees of the offset (docs/planner.md); the rendezvous node itself has no
    # separation rows: the formation fixes the pair's distance there
    end_direction_nodes: int = 1
    end_direction_cos: float = 0.5
    # a proximal term (w / 2) sum ((s - s_bar) / trust)^2 over the free states, once the position
    # trust radius is below prox_below: the steps stop wandering along the flat valleys of the
    # objective at the trust region's edge (docs/planner.md); prox_weight 0: none
    prox_weight: float = 0.03
    prox_below: float = 100.0  # m


@dataclass(frozen=True)
class Avoid:
    """Which avoidance constraints a subproblem includes."""

    obstacles: bool = True
    separation: bool = True


ALL_AVOIDANCE = Avoid(True, True)
NO_AVOIDANCE = Avoid(False, False)
