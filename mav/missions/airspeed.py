"""True and equivalent airspeed in the ISA troposphere, and the airspeed band a vehicle flies.

The plan's airspeed V is true airspeed (TAS). ArduPlane flies DO_CHANGE_SPEED airspeeds as
equivalent airspeed (EAS = TAS * sqrt(rho / rho0)), about 5 % less than TAS at 1 km AMSL, and
ignores an airspeed outside its AIRSPEED_MIN..AIRSPEED_MAX (EAS) without a word. `eas_from_tas`
and `tas_from_eas` convert at an altitude AMSL (ISA, standard sea-level pressure and temperature);
`AirspeedBand` is a vehicle's band and says which commanded airspeed it would refuse.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

RHO0 = 1.225  # kg/m^3, ISA sea level
_LAPSE = 2.25577e-5  # 1/m: T/T0 = 1 - L h / T0 in the ISA troposphere
_EXPONENT = 4.2559  # g / (R L) - 1


def density_ratio(alt_amsl: float | np.ndarray) -> float | np.ndarray:
    """rho / rho0 in the ISA troposphere at `alt_amsl` metres (valid below 11 km)."""
    return (1.0 - _LAPSE * np.asarray(alt_amsl, dtype=float)) ** _EXPONENT


def eas_from_tas(tas: float | np.ndarray, alt_amsl: float | np.ndarray) -> float | np.ndarray:
    """Equivalent airspeed (m/s) of a true airspeed `tas` at `alt_amsl` metres."""
    return np.asarray(tas, dtype=float) * np.sqrt(density_ratio(alt_amsl))


def tas_from_eas(eas: float | np.ndarray, alt_amsl: float | np.ndarray) -> float | np.ndarray:
    """True airspeed (m/s) of an equivalent airspeed `eas` at `alt_amsl` metres."""
    return np.asarray(eas, dtype=float) / np.sqrt(density_ratio(alt_amsl))


@dataclass(frozen=True)
class AirspeedBand:
    """A vehicle's commanded-airspeed band, EAS m/s (ArduPlane's AIRSPEED_MIN..AIRSPEED_MAX)."""

    minimum: float
    maximum: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.minimum) and math.isfinite(self.maximum)
                and 0 < self.minimum <= self.maximum):
            raise ValueError(f"airspeed band must be 0 < min <= max, got {self.minimum}..{self.maximum}")

    def contains(self, eas: float, margin: float = 0.0) -> bool:
        return self.minimum + margin <= eas <= self.maximum - margin

    def clip(self, eas: float, margin: float = 0.0) -> float:
        lo, hi = self.minimum + margin, self.maximum - margin
        return float(min(max(eas, lo), hi)) if lo <= hi else 0.5 * (self.minimum + self.maximum)

    def __str__(self) -> str:
        return f"{self.minimum:g}..{self.maximum:g} m/s EAS"
