"""Trim data of an airframe over its speed band: the autopilot's feed-forward terms.

`trim_table(airframe, altitude, speeds)` trims the JSBSim model level and at +-2 deg of climb at
each speed (a few milliseconds each, cached per process) and keeps throttle, total elevator and
angle of attack, plus how much throttle one m/s^2 of specific excess power costs above and below
level trim. Speeds where the model cannot be trimmed are left out. `TrimTable.at(v)` is a fast
scalar lookup (linear interpolation, clamped at the ends).
"""

from __future__ import annotations

import bisect
import functools
import math
from dataclasses import dataclass

from rendezvous.sim.aircraft import G_ACCEL, Aircraft, SimError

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

    def __post_init__(self) -> None:
        # rows as tuples for a fast scalar lookup
        cols = (self.throttle, self.elevator, self.alpha, self.throttle_per_climb, self.throttle_per_sink)
        object.__setattr__(self, "_rows", tuple(zip(*cols, strict=True)))

    def at(self, v: float) -> tuple[float, float, float, float, float]:
        """(throttle, elevator, alpha, throttle per m/s^2 up, per m/s^2 down) at airspeed v."""
        sp = self.speeds
        rows = self._rows  # type: ignore[attr-defined]
        n = len(sp)
        if n == 1 or v <= sp[0]:
            return rows[0]
        if v >= sp[-1]:
            return rows[-1]
        i = bisect.bisect_right(sp, v) - 1
        w = (v - sp[i]) / (sp[i + 1] - sp[i])
        a, b = rows[i], rows[i + 1]
        return (a[0] + w * (b[0] - a[0]), a[1] + w * (b[1] - a[1]), a[2] + w * (b[2] - a[2]),
                a[3] + w * (b[3] - a[3]), a[4] + w * (b[4] - a[4]))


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
