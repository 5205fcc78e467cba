"""Trim data of an airframe over its speed band: the autopilot's feed-forward terms.

`trim_table(airframe, altitude, speeds)` trims the JSBSim model level and at +-2 deg of climb at
each speed (a few milliseconds each, cached per process) and keeps throttle, total elevator and
angle of attack, plus how much throttle one m/s^2 of specific excess power costs above and below
level trim. Speeds where the model cannot be trimmed are left out. `TrimTable.at(v)` is a fast
scalar lookup (linear interpolation, clamped at the ends).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

from sim.aircraft import G_ACCEL, Aircraft, SimError

CLIMB_DEG = 2.0


@dataclass(frozen=True)
class TrimTable:
    airframe: str
    altitude: float
    speeds: tuple[float, ...]  # m/s, increasing
    throttle: tuple[float, ...]  # level trim, 0..1
    elevator: tuple[float, ...]  # total elevator, -1..1
    alpha: tuple[float, ...]  # rad
    throttle_per_climb: tuple[float, ...]  # d throttle / d (g sin gamma) above level, per m/s^2
    throttle_per_sink: tuple[float, ...]  # same below level (positive number)

    def at(self, v: float) -> tuple[float, float, float, float, float]:
        """(throttle, elevator, alpha, throttle per m/s^2 up, per m/s^2 down) at airspeed v."""
        sp = self.speeds
        if v <= sp[0] or len(sp) == 1:
            i, w = 0, 0.0
        elif v >= sp[-1]:
            i, w = len(sp) - 2, 1.0
        else:
            i = 0
            while sp[i + 1] < v:
                i += 1
            w = (v - sp[i]) / (sp[i + 1] - sp[i])
        j = min(i + 1, len(sp) - 1)

        def f(col: tuple[float, ...]) -> float:
            return col[i] + w * (col[j] - col[i])

        return (f(self.throttle), f(self.elevator), f(self.alpha), f(self.throttle_per_climb),
                f(self.throttle_per_sink))


@functools.lru_cache(maxsize=16)
def trim_table(airframe: str, altitude: float, speeds: tuple[float, ...]) -> TrimTable:
    """Trim `airframe` at `altitude` (m) at each of `speeds` (m/s)."""
    import jsbsim

    ac = Aircraft(airframe)
    rows = []
    dg = G_ACCEL * math.sin(math.radians(CLIMB_DEG))
    for v in speeds:
        try:
            level = ac.start(0.0, 0.0, altitude, v, 0.0, 0.0)
            alpha = ac["aero/alpha-rad"]
        except jsbsim.TrimFailureError:
            continue
        try:
            up = (ac.start(0.0, 0.0, altitude, v, 0.0, math.radians(CLIMB_DEG)).throttle
                  - level.throttle) / dg
        except jsbsim.TrimFailureError:
            up = (1.0 - level.throttle) / 0.5  # cannot climb at 2 deg here: about 0.5 m/s^2 left
        try:
            down = (level.throttle
                    - ac.start(0.0, 0.0, altitude, v, 0.0, -math.radians(CLIMB_DEG)).throttle) / dg
        except jsbsim.TrimFailureError:
            down = level.throttle / 0.5
        rows.append((v, level.throttle, level.elevator, alpha, max(up, 0.05), max(down, 0.05)))
    if not rows:
        raise SimError(None, "sim.airframe", f"{airframe} cannot be trimmed in level flight at "
                                             f"{altitude:g} m anywhere in {min(speeds):g}.."
                                             f"{max(speeds):g} m/s")
    cols = list(zip(*rows, strict=True))
    return TrimTable(airframe, altitude, *(tuple(float(x) for x in c) for c in cols))
