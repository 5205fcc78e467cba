"""The flights and trims behind `rendezvous envelope`: one JSBSim airframe, one state at a time.

`trim_point(fdm, altitude, speed, bank, gamma)` trims the model in calm air at an airspeed, a bank
(a steady coordinated turn, JSBSim's turn trim) and a flight-path angle, and returns the trimmed
controls or None when JSBSim cannot trim there. `fly_energy_run(fdm, ...)` trims at a speed and
bank in level flight, steps the throttle to full or idle and flies on with a simple hold (bank on
the aileron, sideslip and yaw rate on the rudder, airspeed on the pitch attitude and elevator) so
that the speed and the turn stay what they were and the engine's excess or missing power goes into
the climb or the descent. It measures the specific excess power g sin(gamma) + dV/dt as the slope
of the specific energy V^2/2 + g h over a window after the transient, divided by the mean speed,
and the rate over the first seconds (the onset, while the engine spools). Units SI, angles in
radians.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from rendezvous.sim.aircraft import FT, G_ACCEL, quiet_stdout

TRIM_FULL = 1  # JSBSim simple trim modes: full (wings level) ...
TRIM_TURN = 5  # ... and steady turn at ic/phi


@dataclass(frozen=True)
class TrimPoint:
    speed: float  # m/s airspeed
    bank: float  # rad
    gamma: float  # rad
    throttle: float  # 0..1
    elevator: float  # total elevator (pitch trim + command), -1..1
    aileron: float
    rudder: float
    alpha: float  # rad
    theta: float  # rad


@dataclass(frozen=True)
class HoldGains:
    """The simple hold's gains (normalized controls per rad, rad/s, rad per m/s), scaled with the
    dynamic pressure of the trimmed state. Tuned on the J3Cub; the run reports when they fail."""

    pitch: float = 2.5  # elevator per rad of pitch-attitude error
    pitch_rate: float = 0.6  # elevator per rad/s of pitch rate (less the steady-turn rate)
    speed: float = 0.03  # rad of pitch attitude per m/s of airspeed error
    speed_integral: float = 0.01  # rad per m of accumulated airspeed error
    roll: float = 1.4  # aileron per rad of bank error
    roll_rate: float = 0.25
    roll_integral: float = 0.3
    sideslip: float = 1.5  # rudder per rad of sideslip
    yaw_rate: float = 0.6  # rudder per rad/s of yaw-rate error (to the coordinated-turn rate)


@dataclass(frozen=True)
class EnergyRun:
    """One full- or idle-throttle flight at a speed and a lateral acceleration."""

    speed: float  # m/s, the trimmed (and held) airspeed
    lateral: float  # m/s^2, the lateral acceleration asked for (bank = atan(lateral / g))
    throttle: float  # the throttle stepped to at t = 0
    altitude: float  # m, where the run started (set so the window is centred on the nominal)
    ok: bool  # held the speed and the bank over the window
    note: str  # why not, or ""
    energy_rate: float  # sustained g sin(gamma) + dV/dt over the window (m/s^2)
    onset: float  # the same over the first `onset_seconds` after the throttle step
    rise_time: float  # s until the rate (1 s windows) first reaches 90 % of the sustained one
    drift: float  # second half of the window minus first half (m/s^2): not yet settled if large
    window: tuple[float, float]  # s after the throttle step
    mean_speed: float  # m/s over the window
    speed_error: float  # max |V - speed| over the window
    mean_altitude: float  # m over the window
    mean_gamma: float  # rad
    lateral_measured: float  # V_horizontal * d(course)/dt over the window (m/s^2)
    bank_error: float  # max |bank - bank asked| over the window (rad)
    max_sideslip: float  # rad
    elevator_mean: float  # total elevator over the window
    elevator_saturated: float  # share of the window with the elevator at a stop
    trim_throttle: float  # throttle of the trim the run started from

    @property
    def bank(self) -> float:
        return math.atan2(self.lateral, G_ACCEL)


_READ = ("velocities/vt-fps", "attitude/phi-rad", "attitude/theta-rad", "velocities/p-rad_sec",
         "velocities/q-rad_sec", "velocities/r-rad_sec", "aero/beta-rad", "position/h-sl-meters",
         "velocities/v-north-fps", "velocities/v-east-fps", "velocities/v-down-fps",
         "fcs/elevator-pos-norm")
_WRITE = ("fcs/aileron-cmd-norm", "fcs/elevator-cmd-norm", "fcs/rudder-cmd-norm", "fcs/throttle-cmd-norm")


@contextlib.contextmanager
def quiet_jsbsim() -> Iterator[None]:
    """No JSBSim console output inside: its log records (failed-trim diagnostics go through
    jsbsim's logger, which writes to Python's stdout) and C-level stdout."""
    import jsbsim

    class _Drop(jsbsim.FGLogger):
        def set_level(self, level) -> None:  # noqa: ANN001
            pass

        def file_location(self, filename: str, line: int) -> None:
            pass

        def message(self, message: str) -> None:
            pass

        def format(self, format) -> None:  # noqa: ANN001, A002
            pass

        def flush(self) -> None:
            pass

    old = jsbsim.get_logger()
    jsbsim.set_logger(_Drop())
    try:
        with quiet_stdout():
            yield
    finally:
        jsbsim.set_logger(old)


def _set_ic(fdm, altitude: float, speed: float, bank: float, gamma: float) -> None:  # noqa: ANN001
    fdm["ic/terrain-elevation-ft"] = 0.0
    fdm["ic/lat-geod-deg"] = 0.0
    fdm["ic/long-gc-deg"] = 0.0
    fdm["ic/h-sl-ft"] = altitude / FT
    fdm["ic/vt-fps"] = speed / FT
    fdm["ic/psi-true-deg"] = 0.0
    fdm["ic/gamma-deg"] = math.degrees(gamma)
    fdm["ic/phi-deg"] = math.degrees(bank)
    for name in ("ic/p-rad_sec", "ic/q-rad_sec", "ic/r-rad_sec"):
        fdm[name] = 0.0
    for name in ("atmosphere/wind-north-fps", "atmosphere/wind-east-fps", "atmosphere/wind-down-fps"):
        fdm[name] = 0.0
    fdm["atmosphere/turb-type"] = 0
    # the trim starts from the controls it finds: a neutral start, not the last run's
    for name in ("fcs/aileron-cmd-norm", "fcs/elevator-cmd-norm", "fcs/rudder-cmd-norm",
                 "fcs/pitch-trim-cmd-norm"):
        fdm[name] = 0.0
    fdm["fcs/throttle-cmd-norm"] = 0.5


def trim_point(fdm, altitude: float, speed: float, bank: float = 0.0,  # noqa: ANN001
               gamma: float = 0.0) -> TrimPoint | None:
    """Trim at `speed` (m/s), `bank` (rad: a steady coordinated turn) and `gamma` (rad) at
    `altitude` (m above sea level), engine running, calm air; None when JSBSim cannot."""
    import jsbsim

    _set_ic(fdm, altitude, speed, bank, gamma)
    fdm.run_ic()
    fdm["propulsion/set-running"] = -1
    fdm.run()
    try:
        with quiet_jsbsim():
            fdm["simulation/do_simple_trim"] = TRIM_TURN if abs(bank) > 1e-6 else TRIM_FULL
    except jsbsim.TrimFailureError:
        return None
    return TrimPoint(speed=speed, bank=bank, gamma=gamma, throttle=fdm["fcs/throttle-cmd-norm"],
                     elevator=fdm["fcs/pitch-trim-cmd-norm"] + fdm["fcs/elevator-cmd-norm"],
                     aileron=fdm["fcs/aileron-cmd-norm"], rudder=fdm["fcs/rudder-cmd-norm"],
                     alpha=fdm["aero/alpha-rad"], theta=fdm["attitude/theta-rad"])


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


def _rate(t: np.ndarray, energy: np.ndarray, speed: np.ndarray, mask: np.ndarray) -> float:
    """Slope of the specific energy over the masked samples divided by their mean speed."""
    if np.count_nonzero(mask) < 3:
        return math.nan
    slope = np.polyfit(t[mask], energy[mask], 1)[0]
    return float(slope / np.mean(speed[mask]))


def fly_energy_run(fdm, altitude: float, speed: float, lateral: float, throttle: float,  # noqa: ANN001
                   settle: float = 20.0, window: float = 20.0, onset_seconds: float = 2.0,
                   gains: HoldGains | None = None, speed_tolerance: float = 1.0,
                   bank_tolerance: float = math.radians(3.0)) -> EnergyRun | None:
    """Trim level at `speed` with the bank of a coordinated turn at `lateral` m/s^2, step the
    throttle to `throttle` and hold speed and bank for settle + window seconds (dt of `fdm`).

    None when the state cannot be trimmed (beyond the bank limit at this speed, say).
    """
    k = gains or HoldGains()
    bank_c = math.atan2(lateral, G_ACCEL)
    trim = trim_point(fdm, altitude, speed, bank_c, 0.0)
    if trim is None:
        return None
    pm = fdm.get_property_manager()
    rd = [pm.get_node(name, True).get_double_value for name in _READ]
    ail_w, elev_w, rud_w, thr_w = (pm.get_node(name, True).set_double_value for name in _WRITE)
    (vt, phi_n, theta_n, p_n, q_n, r_n, beta_n, h_n, vn_n, ve_n, vd_n, elev_pos) = rd
    pitch_trim = fdm["fcs/pitch-trim-cmd-norm"]
    dt = fdm.get_delta_t()
    steps = int(round((settle + window) / dt))
    log = np.empty((steps, 9))
    thr_w(throttle)
    i_speed = 0.0
    i_roll = 0.0
    theta0, ail0, rud0, elev0 = trim.theta, trim.aileron, trim.rudder, trim.elevator
    for n in range(steps):
        v = vt() * FT
        phi, theta, q = phi_n(), theta_n(), q_n()
        s = (speed / v) ** 2 if v > 1.0 else 1.0
        ev = v - speed
        i_speed = _clip(i_speed + ev * dt, -0.3 / k.speed_integral, 0.3 / k.speed_integral)
        theta_c = theta0 + k.speed * ev + k.speed_integral * i_speed
        v_safe = max(v, 1.0)
        q_c = G_ACCEL / v_safe * math.tan(phi) * math.sin(phi)
        elev = _clip(elev0 + s * (k.pitch * (theta - theta_c) + k.pitch_rate * (q - q_c)), -1.0, 1.0)
        ephi = bank_c - phi
        i_roll = _clip(i_roll + ephi * dt, -0.3 / k.roll_integral, 0.3 / k.roll_integral)
        ail = _clip(ail0 + s * (k.roll * ephi - k.roll_rate * p_n() + k.roll_integral * i_roll), -1.0, 1.0)
        r_c = G_ACCEL * math.sin(phi) / v_safe
        rud = _clip(rud0 - s * k.sideslip * beta_n() + k.yaw_rate * (r_n() - r_c), -1.0, 1.0)
        ail_w(ail)
        elev_w(elev - pitch_trim)
        rud_w(rud)
        fdm.run()
        log[n] = ((n + 1) * dt, vt() * FT, h_n(), vn_n() * FT, ve_n() * FT, vd_n() * FT, phi_n(),
                  elev_pos(), beta_n())
        if not math.isfinite(log[n, 1]) or log[n, 2] < 10.0:
            log = log[: n + 1]
            break
    return _analyse(log, speed, lateral, throttle, altitude, settle, window, onset_seconds,
                    bank_c, trim.throttle, speed_tolerance, bank_tolerance)


def _analyse(log: np.ndarray, speed: float, lateral: float, throttle: float,
             altitude: float, settle: float, window: float, onset_seconds: float, bank_c: float,
             trim_throttle: float, speed_tolerance: float, bank_tolerance: float) -> EnergyRun:
    t, v, h, vn, ve, vd, phi, elev, beta = log.T
    energy = 0.5 * v * v + G_ACCEL * h
    w = (t > settle) & (t <= settle + window + 1e-9)
    complete = t[-1] >= settle + window - 1e-6
    if not complete or np.count_nonzero(w) < 10:
        return EnergyRun(speed, lateral, throttle, altitude, False, "the flight diverged (left the "
                         "air or lost its airspeed)", math.nan, math.nan, math.nan, math.nan,
                         (settle, settle + window), math.nan, math.nan, math.nan, math.nan, math.nan,
                         math.nan, math.nan, math.nan, math.nan, trim_throttle)
    e = _rate(t, energy, v, w)
    mid = settle + 0.5 * window
    drift = _rate(t, energy, v, w & (t > mid)) - _rate(t, energy, v, w & (t <= mid))
    onset = _rate(t, energy, v, t <= onset_seconds + 1e-9)
    rise = math.nan
    for t0 in np.arange(0.0, settle + window - 1.0, 0.25):
        r = _rate(t, energy, v, (t > t0) & (t <= t0 + 1.0 + 1e-9))
        if math.isfinite(e) and abs(r) >= 0.9 * abs(e):
            rise = float(t0 + 1.0)
            break
    course = np.unwrap(np.arctan2(ve[w], vn[w]))
    chi_rate = np.polyfit(t[w], course, 1)[0]
    vh = np.hypot(vn[w], ve[w])
    lat_m = float(np.mean(vh) * chi_rate)
    gamma = np.arcsin(np.clip(-vd[w] / np.maximum(v[w], 1.0), -1.0, 1.0))
    speed_err = float(np.max(np.abs(v[w] - speed)))
    bank_err = float(np.max(np.abs(phi[w] - bank_c)))
    sat = float(np.mean(np.abs(elev[w]) >= 0.999))
    notes = []
    if speed_err > speed_tolerance:
        notes.append(f"airspeed off by up to {speed_err:.1f} m/s"
                     + (" with the elevator at its stop" if sat > 0.05 else ""))
    if bank_err > bank_tolerance:
        notes.append(f"bank off by up to {math.degrees(bank_err):.1f} deg")
    return EnergyRun(
        speed=speed, lateral=lateral, throttle=throttle, altitude=altitude, ok=not notes,
        note="; ".join(notes), energy_rate=e, onset=onset, rise_time=rise, drift=drift,
        window=(settle, settle + window), mean_speed=float(np.mean(v[w])), speed_error=speed_err,
        mean_altitude=float(np.mean(h[w])), mean_gamma=float(np.mean(gamma)),
        lateral_measured=abs(lat_m), bank_error=bank_err, max_sideslip=float(np.max(np.abs(beta[w]))),
        elevator_mean=float(np.mean(elev[w])), elevator_saturated=sat, trim_throttle=trim_throttle)
