"""Wind estimation on the ground, from each vehicle's telemetry, fused across the fleet.

Every vehicle sends its ground velocity (GLOBAL_POSITION_INT vx, vy, vz in cm/s), its heading
(ATTITUDE yaw, a float; VFR_HUD's heading is whole degrees, used only without ATTITUDE) and its
airspeed (VFR_HUD). One wind sample per position report is

    w = v_ground,h - V_air,h (cos psi, sin psi),   V_air,h = sqrt(V_air^2 - v_z^2)

(north, east; the air velocity's direction is taken as the heading, i.e. coordinated flight
without sideslip). A vehicle that sends ArduPilot's WIND message (direction the wind blows FROM
in degrees, speed m/s) contributes that too, as its own estimate with `wind_message_sigma`.

Per vehicle, the samples of the last `window` seconds (the vehicle's own clock, time_boot_ms) are
fitted by least squares; when the vehicle has flown through enough headings (`scale_span`) the
fit also estimates a scale on the airspeed (an airspeed sensor reading equivalent rather than
true airspeed, or miscalibrated), which a fixed heading cannot separate from the wind. Its
uncertainty is the residual scatter over the square root of the number of independent samples
(one per `decorrelation` seconds), never below `sigma_floor`. The fleet estimate is the
inverse-variance mean of the vehicles' estimates; its uncertainty grows by the vehicles'
disagreement when they disagree more than their own uncertainties say (a Birge ratio), so a wind
that is not uniform shows as an uncertain estimate. A step of the air (the last
`change_recent` seconds of the vehicles' samples apart from the rest of their windows by the
same vector, larger than `change_jump`) drops each vehicle's samples from before the step (where
its samples first move past half the jump), so the estimate follows within seconds, not a
window; the WIND messages (an autopilot's own, filtered estimate, which lags a step) are left
out for `wind_message_lag` seconds after it. The estimate says when the last step was
(`changed_at`): from then on it is made of samples of the new air only.
Pure bookkeeping on pymavlink messages: it opens nothing and can be fed from any link.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class WindOptions:
    window: float = 6.0  # s of samples per vehicle
    min_samples: int = 4  # per vehicle, on either side of a step to detect it
    fit_samples: int = 2  # per vehicle, for its fit
    decorrelation: float = 1.0  # s between independent samples
    sigma_floor: float = 0.1  # m/s
    scale_span: float = math.radians(60.0)  # heading spread that lets the airspeed scale be fitted
    wind_message_sigma: float = 0.5  # m/s, trust in a WIND message
    # s after a detected step of the air during which WIND messages are left out (an autopilot's
    # own estimate is filtered: it lags a step by a few of its time constants)
    wind_message_lag: float = 10.0
    max_pairing: float = 0.6  # s between a position report and the heading / airspeed it uses
    # a change of the air: when the samples of the last `change_recent` seconds differ from the
    # rest of the window by more than `change_jump` (m/s), the older ones are dropped (0: never)
    change_recent: float = 1.5
    change_jump: float = 1.5


@dataclass(frozen=True)
class WindEstimate:
    """Wind (north, east, m/s: where the air moves to) and its 1-sigma uncertainty."""

    north: float
    east: float
    sigma_north: float
    sigma_east: float
    vehicles: int  # vehicles that contributed
    samples: int  # telemetry samples used
    t: float  # s: latest sample time (vehicle clock)
    per_vehicle: dict[int, tuple[float, float]] = field(default_factory=dict)
    airspeed_scale: dict[int, float] = field(default_factory=dict)
    # s (vehicle clock): the last step of the air detected, whose samples from before it the
    # estimate no longer uses (None: none detected)
    changed_at: float | None = None

    @property
    def vector(self) -> tuple[float, float]:
        return (self.north, self.east)

    @property
    def sigma(self) -> float:
        """Horizontal 1-sigma (m/s), the larger axis."""
        return max(self.sigma_north, self.sigma_east)

    @property
    def speed(self) -> float:
        return math.hypot(self.north, self.east)

    @property
    def from_direction(self) -> float:
        """Degrees clockwise from north the wind blows from (meteorological)."""
        return math.degrees(math.atan2(-self.east, -self.north)) % 360.0

    def to_json(self) -> dict[str, Any]:
        return {"north_mps": self.north, "east_mps": self.east, "sigma_north_mps": self.sigma_north,
                "sigma_east_mps": self.sigma_east, "speed_mps": self.speed,
                "from_deg": self.from_direction, "vehicles": self.vehicles, "samples": self.samples,
                "t_s": self.t, "changed_at_s": self.changed_at}


@dataclass
class _Sample:
    t: float
    vn: float
    ve: float
    va: float  # horizontal airspeed
    psi: float


class _VehicleWind:
    """One vehicle's pairing of position, attitude and airspeed reports, and its fit."""

    def __init__(self, options: WindOptions) -> None:
        self.o = options
        self.samples: deque[_Sample] = deque()
        self.yaw: tuple[float, float] | None = None  # (t, rad)
        self.hud: tuple[float, float, float] | None = None  # (t, airspeed, heading rad)
        self.last_t = 0.0
        self.wind_msg: deque[tuple[float, float, float]] = deque()  # (t, north, east)
        self.wind_msg_from = -math.inf  # s: WIND messages before this are left out

    def observe(self, msg: Any, t_wall: float | None) -> None:
        kind = msg.get_type()
        if kind == "ATTITUDE":
            self.yaw = (msg.time_boot_ms / 1000.0, float(msg.yaw))
        elif kind == "VFR_HUD":
            t = self.last_t if t_wall is None else t_wall
            self.hud = (t, float(msg.airspeed), math.radians(float(msg.heading)))
        elif kind == "WIND":
            if self.last_t < self.wind_msg_from:
                return
            frm = math.radians(float(msg.direction))
            speed = float(msg.speed)
            self.wind_msg.append((self.last_t, -speed * math.cos(frm), -speed * math.sin(frm)))
        elif kind == "GLOBAL_POSITION_INT":
            t = msg.time_boot_ms / 1000.0
            self.last_t = t
            if self.hud is None:
                return
            psi = None
            if self.yaw is not None and abs(self.yaw[0] - t) <= self.o.max_pairing:
                psi = self.yaw[1]
            elif self.yaw is None:
                psi = self.hud[2]
            if psi is None:
                return
            vn, ve, vz = msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0
            va = self.hud[1]
            vah = math.sqrt(max(va * va - vz * vz, 1.0))
            self.samples.append(_Sample(t, vn, ve, vah, psi))
        self._trim()

    def recent_jump(self) -> tuple[np.ndarray, np.ndarray, float] | None:
        """How far the wind of the last `change_recent` seconds is from the air the older samples
        of the window were fitted to (2,), with that older fit (wind (2,), airspeed scale), or
        None (too few samples either side)."""
        o = self.o
        cut = self.last_t - o.change_recent
        old = [q for q in self.samples if q.t < cut]
        new = [q for q in self.samples if q.t >= cut]
        if len(old) < o.min_samples or len(new) < o.min_samples:
            return None
        w_old, scale = _least_squares(old, o.scale_span)[:2]
        recent = np.mean([_wind_of(q, scale) for q in new], axis=0)
        return recent - w_old, w_old, scale

    def change_time(self, w_old: np.ndarray, scale: float, jump: np.ndarray) -> float | None:
        """When this vehicle's samples moved by `jump` from `w_old`: the first of two samples in a
        row past half of it (along it), or None (none such)."""
        unit = jump / float(np.linalg.norm(jump) ** 2)
        past = [float((_wind_of(q, scale) - w_old) @ unit) > 0.5 for q in self.samples]
        ts = [q.t for q in self.samples]
        return next((ts[k] for k in range(len(ts) - 1) if past[k] and past[k + 1]), None)

    def forget_before(self, t: float) -> None:
        """Drop the samples before `t` (a step of the air), and the WIND messages until
        `wind_message_lag` after it."""
        self.samples = deque(q for q in self.samples if q.t >= t)
        self.wind_msg_from = t + self.o.wind_message_lag
        self.wind_msg = deque(m for m in self.wind_msg if m[0] >= self.wind_msg_from)

    def _trim(self) -> None:
        cut = self.last_t - self.o.window
        while self.samples and self.samples[0].t < cut:
            self.samples.popleft()
        while self.wind_msg and self.wind_msg[0][0] < cut:
            self.wind_msg.popleft()

    def fit(self) -> tuple[np.ndarray, np.ndarray, float, int] | None:
        """(wind (2,), covariance (2, 2), airspeed scale, samples) or None (too few samples)."""
        o = self.o
        est: list[tuple[np.ndarray, np.ndarray]] = []
        scale = 1.0
        n = len(self.samples)
        if n >= o.fit_samples:
            w, scale, resid, dof = _least_squares(list(self.samples), o.scale_span)
            s2 = float(resid @ resid) / dof
            independent = max(1.0, (self.samples[-1].t - self.samples[0].t) / o.decorrelation)
            var = max(s2 / independent, o.sigma_floor ** 2)
            est.append((np.asarray(w, dtype=float), np.eye(2) * var))
        if self.wind_msg:
            m = np.array([(wn, we) for _, wn, we in self.wind_msg]).mean(axis=0)
            est.append((m, np.eye(2) * o.wind_message_sigma ** 2))
        if not est:
            return None
        info = sum(np.linalg.inv(c) for _, c in est)
        cov = np.linalg.inv(info)
        w = cov @ sum(np.linalg.inv(c) @ m for m, c in est)
        return w, cov, scale, n


def _wind_of(q: _Sample, scale: float) -> np.ndarray:
    """One sample's wind (north, east) with the airspeed times `scale`."""
    return np.array([q.vn - scale * q.va * math.cos(q.psi), q.ve - scale * q.va * math.sin(q.psi)])


def _least_squares(samples: list[_Sample], scale_span: float
                   ) -> tuple[np.ndarray, float, np.ndarray, int]:
    """(wind (2,), airspeed scale, residuals, degrees of freedom) of samples: the scale is
    fitted too once their headings span `scale_span`, else taken as 1."""
    n = len(samples)
    arr = np.array([(q.vn, q.ve, q.va, q.psi) for q in samples])
    vn, ve, va, psi = arr.T
    dn, de = va * np.cos(psi), va * np.sin(psi)
    c = np.exp(1j * psi).mean()
    span = 2.0 * math.sqrt(max(0.0, -2.0 * math.log(max(abs(c), 1e-12))))  # ~ 2 circular std
    if span >= scale_span:
        a = np.zeros((2 * n, 3))
        a[:n, 0], a[n:, 0] = dn, de
        a[:n, 1], a[n:, 2] = 1.0, 1.0
        y = np.concatenate([vn, ve])
        x, *_ = np.linalg.lstsq(a, y, rcond=None)
        return np.asarray(x[1:], dtype=float), float(x[0]), y - a @ x, max(2 * n - 3, 1)
    w = np.array([np.mean(vn - dn), np.mean(ve - de)])
    return w, 1.0, np.concatenate([vn - dn - w[0], ve - de - w[1]]), max(2 * n - 2, 1)


class FleetWindEstimator:
    """Feed every vehicle's telemetry with `observe(uav, msg)`; `estimate()` fuses them."""

    def __init__(self, options: WindOptions | None = None) -> None:
        self.options = options or WindOptions()
        self._vehicles: dict[int, _VehicleWind] = {}
        self.changed_at: float | None = None  # s (vehicle clock): the last step of the air seen

    def observe(self, uav: int, msg: Any, t_wall: float | None = None) -> None:
        """One pymavlink message from vehicle `uav` (others than the four used are ignored)."""
        if msg.get_type() not in ("GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD", "WIND"):
            return
        v = self._vehicles.get(uav)
        if v is None:
            v = self._vehicles[uav] = _VehicleWind(self.options)
        v.observe(msg, t_wall)

    def reset(self) -> None:
        """Forget every sample (after a known change of the air, or between flights)."""
        self._vehicles.clear()
        self.changed_at = None

    def _detect_change(self) -> bool:
        """A step of the air: at least two vehicles, and two thirds of those that can tell, see
        the same jump (within half of it) of more than `change_jump` in their last
        `change_recent` seconds; then every vehicle forgets its samples from before the step
        (before the first two samples in a row past half the fleet's jump; the vehicles that
        cannot tell, before the median of those times). A wrong airspeed scale shows as jumps
        that differ with each vehicle's heading, and a single vehicle's jump as that vehicle's
        own air."""
        o = self.options
        if o.change_jump <= 0.0:
            return False
        jumps = {u: j for u, v in self._vehicles.items() if (j := v.recent_jump()) is not None}
        big = [j[0] for j in jumps.values() if float(np.linalg.norm(j[0])) > o.change_jump]
        if len(big) < 2 or 3 * len(big) < 2 * len(jumps):
            return False
        mid = np.median(np.array(big), axis=0)
        if any(float(np.linalg.norm(j - mid)) > 0.5 * float(np.linalg.norm(mid)) for j in big):
            return False
        since = {u: self._vehicles[u].change_time(w_old, scale, mid)
                 for u, (_, w_old, scale) in jumps.items()}
        known = [t for t in since.values() if t is not None]
        default = (float(np.median(known)) if known
                   else max(v.last_t for v in self._vehicles.values()) - o.change_recent)
        for u, v in self._vehicles.items():
            t = since.get(u)
            v.forget_before(default if t is None else t)
        self.changed_at = default
        return True

    def estimate(self) -> WindEstimate | None:
        """The fused estimate, or None before any vehicle has enough samples."""
        self._detect_change()
        fits = {u: f for u, v in self._vehicles.items() if (f := v.fit()) is not None}
        if not fits:
            return None
        ws = np.array([f[0] for f in fits.values()])
        infos = [np.linalg.inv(f[1]) for f in fits.values()]
        info = sum(infos)
        cov = np.linalg.inv(info)
        w = cov @ sum(i @ x for i, x in zip(infos, ws, strict=True))
        if len(fits) > 1:  # disagreement beyond the stated uncertainties inflates the result
            chi2 = float(sum((x - w) @ i @ (x - w) for i, x in zip(infos, ws, strict=True)))
            birge = chi2 / (2.0 * (len(fits) - 1))
            if birge > 1.0:
                cov = cov * birge
        t = max(v.last_t for v in self._vehicles.values())
        return WindEstimate(north=float(w[0]), east=float(w[1]), sigma_north=math.sqrt(cov[0, 0]),
                            sigma_east=math.sqrt(cov[1, 1]), vehicles=len(fits),
                            samples=sum(f[3] for f in fits.values()), t=t,
                            per_vehicle={u: (float(f[0][0]), float(f[0][1])) for u, f in fits.items()},
                            airspeed_scale={u: f[2] for u, f in fits.items()},
                            changed_at=self.changed_at)
