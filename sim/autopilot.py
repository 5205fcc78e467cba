"""The SITL tracking autopilot: guidance, energy control, time tracking and inner loops.

Two guidance modes feed one control stage:
- TRACK follows a `TimedReference` (the mission's schedule as a smooth path in time). The
  commanded acceleration is the reference acceleration plus PD on position and velocity error,
  split along and across the *air* velocity (wind estimated from ground vs air velocity, as an
  autopilot with an airspeed sensor does): the lateral part becomes a bank angle atan(a/g), the
  along-track part an airspeed rate, the vertical error a climb rate. The reference runs on its
  own clock that is held back while the aircraft is far behind it (so a late aircraft follows the
  path instead of cutting across) and catches up, a little faster than planned, once it is close.
- LOITER circles a centre at a radius, altitude and airspeed (no mission, before start, after
  the mission).
The control stage is TECS-style: total specific energy rate (dV/dt + g sin gamma) -> throttle
(trim + feed-forward + PI), flight-path angle -> pitch (+ trim angle of attack), and when the
throttle saturates part of the missing energy rate is taken from the climb. Inner loops: roll
(PID on aileron with a rate-limited bank command), pitch (PD on elevator with turn
compensation), yaw damper / turn coordinator on the rudder. All per-step work is scalar float
arithmetic: it runs once per aircraft per simulation step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rendezvous.sim.aircraft import G_ACCEL, AircraftSample, TrimmedControls
from rendezvous.sim.reference import TimedReference
from rendezvous.sim.trimtable import TrimTable

TRACK = "track"
LOITER = "loiter"


@dataclass(frozen=True)
class AutopilotConfig:
    # airframe limits the autopilot respects
    speed_min: float = 20.0  # airspeed (m/s)
    speed_max: float = 40.0
    bank_max: float = math.radians(40.0)
    roll_rate_max: float = math.radians(45.0)  # slew of the bank command (rad/s)
    climb_max: float = 3.0  # m/s
    sink_max: float = 3.0  # m/s
    pitch_min: float = math.radians(-15.0)
    pitch_max: float = math.radians(18.0)
    # trajectory tracking (TRACK)
    k_lat_p: float = 0.12  # 1/s^2
    k_lat_d: float = 0.55  # 1/s
    k_lon_p: float = 0.06
    k_lon_d: float = 0.45
    k_h: float = 0.35  # climb rate per m of altitude error (1/s)
    position_error_max: float = 60.0  # m, the PD saturates beyond it
    speed_rate_max: float = 1.2  # |commanded dV/dt| (m/s^2)
    lead_start: float = 60.0  # m: reference ahead by more than this is slowed down ...
    lead_stop: float = 160.0  # ... and held at this distance ahead
    catch_up_gain: float = 0.1  # 1/s: reference clock speed-up per s of lag
    catch_up_max: float = 0.15  # at most 15 % faster than planned
    # loiter
    loiter_gain: float = 1.2  # convergence to the circle
    loiter_course_gain: float = 0.5  # 1/s
    # energy (TECS)
    k_energy_p: float = 0.25  # throttle per m/s^2 of energy-rate error
    k_energy_i: float = 0.15  # throttle per m/s of accumulated energy-rate error
    climb_trade: float = 0.8  # share of the energy rate a pinned throttle misses taken from the climb
    saturation_time_constant: float = 0.5  # s
    # inner loops
    k_gamma_p: float = 0.8
    k_gamma_i: float = 0.4
    k_roll_p: float = 1.4
    k_roll_d: float = 0.25
    k_roll_i: float = 0.3
    k_pitch_p: float = 2.5
    k_pitch_d: float = 0.6
    k_yaw_beta: float = 1.5
    k_yaw_r: float = 0.6
    k_turn_throttle: float = 0.15  # throttle per unit of (load factor - 1)
    gain_speed: float = 30.0  # m/s at which the inner-loop gains hold
    # estimation
    wind_time_constant: float = 3.0  # s
    accel_time_constant: float = 0.25  # s, low-pass on dV/dt


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class Autopilot:
    """One aircraft's autopilot. Call `update` once per simulation step."""

    def __init__(self, config: AutopilotConfig, trim: TrimTable, dt: float,
                 trimmed: TrimmedControls) -> None:
        self.cfg = config
        self.trim = trim
        self.dt = float(dt)
        self.trimmed = trimmed
        self.mode = LOITER
        self.reference: TimedReference | None = None
        self.t_start = 0.0
        self.tau = 0.0  # reference clock (s since mission start), <= t - t_start
        self.loiter_center = (0.0, 0.0)
        self.loiter_radius = 150.0
        self.loiter_direction = 1  # +1 clockwise (right turns), -1 counter-clockwise
        self.loiter_altitude = 0.0
        self.loiter_speed = 0.5 * (config.speed_min + config.speed_max)
        # state
        self._wind_n = self._wind_e = 0.0
        self._wind_ok = False
        self._va_prev = -1.0
        self._vdot = 0.0
        self._bank_cmd = 0.0
        self._i_roll = trimmed.aileron
        self._i_gamma = 0.0
        self._i_energy = 0.0
        self._sat = 0.0  # 0..1: how much the throttle has been pinned at a limit lately
        # last commands (telemetry, logs)
        self.bank_cmd = 0.0
        self.gamma_cmd = 0.0
        self.speed_rate_cmd = 0.0
        self.position_error = 0.0

    # -- modes ------------------------------------------------------------------------------

    def track(self, reference: TimedReference, t_start: float, tau: float = 0.0) -> None:
        """Follow `reference`, whose time 0 is at `t_start`, from reference time `tau`."""
        self.reference = reference
        self.t_start = float(t_start)
        self.tau = float(tau)
        self.mode = TRACK

    def loiter(self, center: tuple[float, float], altitude: float, radius: float | None = None,
               direction: int | None = None, airspeed: float | None = None) -> None:
        self.mode = LOITER
        self.loiter_center = (float(center[0]), float(center[1]))
        self.loiter_altitude = float(altitude)
        if radius is not None and radius > 0.0:
            self.loiter_radius = float(radius)
        if direction is not None:
            self.loiter_direction = 1 if direction >= 0 else -1
        if airspeed is not None:
            self.loiter_speed = _clip(float(airspeed), self.cfg.speed_min + 2.0,
                                      self.cfg.speed_max - 2.0)

    @property
    def wind(self) -> tuple[float, float]:
        """The estimated wind (north, east) in m/s."""
        return self._wind_n, self._wind_e

    # -- the step ---------------------------------------------------------------------------

    def update(self, t: float, x: float, y: float, h: float, vn: float, ve: float, vu: float,
               s: AircraftSample) -> tuple[float, float, float, float]:
        """Controls (aileron, total elevator, rudder, throttle) for the state at time t."""
        cfg = self.cfg
        dt = self.dt
        va = s.airspeed if s.airspeed > 1.0 else 1.0
        # airspeed rate (low-pass of the finite difference)
        if self._va_prev < 0.0:
            self._va_prev = va
        a = dt / (cfg.accel_time_constant + dt)
        self._vdot += a * ((va - self._va_prev) / dt - self._vdot)
        self._va_prev = va
        # wind = ground velocity - air velocity (horizontal)
        vah = math.sqrt(max(va * va - vu * vu, 1.0))
        heading = s.psi + s.beta
        wn_m = vn - vah * math.cos(heading)
        we_m = ve - vah * math.sin(heading)
        if self._wind_ok:
            b = dt / (cfg.wind_time_constant + dt)
            self._wind_n += b * (wn_m - self._wind_n)
            self._wind_e += b * (we_m - self._wind_e)
        else:
            self._wind_n, self._wind_e, self._wind_ok = wn_m, we_m, True
        # air-relative horizontal axes: tangent (tn, te) and right normal (-te, tn)
        an, ae = vn - self._wind_n, ve - self._wind_e
        na = math.hypot(an, ae)
        if na < 1.0:
            tn, te = math.cos(s.psi), math.sin(s.psi)
        else:
            tn, te = an / na, ae / na

        if self.mode == TRACK and self.reference is not None:
            a_t, a_n, hdot = self._track(t, x, y, h, vn, ve, vu, tn, te)
        else:
            a_t, a_n, hdot = self._loiter(x, y, h, vn, ve, va)

        # commands: bank, climb, airspeed rate (kept inside the airspeed band)
        bank = math.atan2(a_n, G_ACCEL)
        bank = _clip(bank, -cfg.bank_max, cfg.bank_max)
        vmin = cfg.speed_min * math.sqrt(1.0 / max(math.cos(s.phi), 0.5))
        vdot_c = _clip(a_t, -cfg.speed_rate_max, cfg.speed_rate_max)
        vdot_c = _clip(vdot_c, 0.5 * (vmin - va), 0.5 * (cfg.speed_max - va))
        hdot = _clip(hdot, -cfg.sink_max, cfg.climb_max)
        sin_alt = hdot / va
        thr_trim, _, _, k_up, k_down = self.trim.at(va)
        # a turn at load factor n needs the lift coefficient of level flight at va / sqrt(n):
        # angle of attack and elevator from the trim table there
        cos_bank = math.cos(s.phi)
        _, elev_trim, alpha_trim, _, _ = self.trim.at(va * math.sqrt(cos_bank if cos_bank > 0.3 else 0.3))
        # total energy rate (dV/dt + g sin gamma) -> throttle
        e_c = vdot_c + G_ACCEL * sin_alt
        e_m = self._vdot + G_ACCEL * _clip(vu / va, -1.0, 1.0)
        # TECS balance: while the throttle is pinned the energy rate it cannot give is taken
        # from the climb (a share climb_trade of it), so that the speed, i.e. the timing, holds
        short = (e_c - e_m) * self._sat
        sin_g = _clip(sin_alt - cfg.climb_trade * short / G_ACCEL, -cfg.sink_max / va,
                      cfg.climb_max / va)
        gamma_c = math.asin(_clip(sin_g, -0.5, 0.5))
        self.bank_cmd, self.gamma_cmd, self.speed_rate_cmd = bank, gamma_c, vdot_c
        ff = e_c * (k_up if e_c > 0.0 else k_down)
        turn = (1.0 / max(cos_bank, 0.3) - 1.0) * cfg.k_turn_throttle  # induced drag in turns
        err = e_c - e_m
        thr = thr_trim + ff + turn + cfg.k_energy_p * err + self._i_energy
        pinned = False  # at a limit while asked for more in that direction
        if thr > 1.0:
            pinned, thr = err > 0.0, 1.0
        elif thr < 0.0:
            pinned, thr = err < 0.0, 0.0
        self._sat += dt / (cfg.saturation_time_constant + dt) * ((1.0 if pinned else 0.0) - self._sat)
        if not pinned:
            self._i_energy = _clip(self._i_energy + cfg.k_energy_i * err * dt, -0.3, 0.3)

        # flight path -> pitch -> elevator
        gamma = math.asin(_clip(vu / va, -1.0, 1.0))
        eg = gamma_c - gamma
        self._i_gamma = _clip(self._i_gamma + cfg.k_gamma_i * eg * dt, -0.15, 0.15)
        theta_c = gamma_c + alpha_trim + cfg.k_gamma_p * eg + self._i_gamma
        theta_c = _clip(theta_c, cfg.pitch_min, cfg.pitch_max)
        q_c = G_ACCEL / va * math.tan(s.phi) * math.sin(s.phi)
        scale = (cfg.gain_speed / va) ** 2  # gains are for gain_speed: scale with dynamic pressure
        elev = elev_trim - scale * (cfg.k_pitch_p * (theta_c - s.theta) - cfg.k_pitch_d * (s.q - q_c))
        elev = _clip(elev, -1.0, 1.0)

        # bank -> aileron (rate-limited command)
        step = cfg.roll_rate_max * dt
        prev = self._bank_cmd
        self._bank_cmd = prev + _clip(bank - prev, -step, step)
        p_c = (self._bank_cmd - prev) / dt
        ephi = self._bank_cmd - s.phi
        self._i_roll = _clip(self._i_roll + cfg.k_roll_i * ephi * dt, -0.3, 0.3)
        ail = _clip(scale * (cfg.k_roll_p * ephi - cfg.k_roll_d * (s.p - p_c)) + self._i_roll,
                    -1.0, 1.0)

        # rudder: sideslip to zero, yaw rate to the coordinated-turn rate
        r_c = G_ACCEL * math.sin(s.phi) / va
        rud = _clip(self.trimmed.rudder - scale * cfg.k_yaw_beta * s.beta
                    + cfg.k_yaw_r * (s.r - r_c), -1.0, 1.0)
        return ail, elev, rud, thr

    # -- guidance ---------------------------------------------------------------------------

    def _track(self, t: float, x: float, y: float, h: float, vn: float, ve: float, vu: float,
               tn: float, te: float) -> tuple[float, float, float]:
        cfg = self.cfg
        ref = self.reference
        assert ref is not None
        rx, ry, rh, rvx, rvy, rvh, rax, ray, rah = ref.at(self.tau)
        ex, ey, eh = rx - x, ry - y, rh - h
        dist = math.hypot(ex, ey)
        self.position_error = math.sqrt(ex * ex + ey * ey + eh * eh)
        # reference clock: held back while far ahead of the aircraft, catching up when close
        rv = math.hypot(rvx, rvy)
        ahead = (ex * rvx + ey * rvy) / rv if rv > 1e-3 else 0.0
        lag = (t - self.t_start) - self.tau
        rate = 1.0 + min(cfg.catch_up_max, cfg.catch_up_gain * lag) if lag > 0.0 else 1.0
        if ahead > cfg.lead_start:
            rate *= max(0.0, (cfg.lead_stop - ahead) / (cfg.lead_stop - cfg.lead_start))
        self.tau = min(self.tau + rate * self.dt, t - self.t_start + self.dt)
        # PD on saturated position error and velocity error, plus reference acceleration
        if dist > cfg.position_error_max:
            k = cfg.position_error_max / dist
            ex, ey = ex * k, ey * k
        evx, evy = rvx - vn, rvy - ve
        e_t = ex * tn + ey * te
        e_n = -ex * te + ey * tn
        ev_t = evx * tn + evy * te
        ev_n = -evx * te + evy * tn
        a_t = rax * tn + ray * te + cfg.k_lon_p * e_t + cfg.k_lon_d * ev_t
        a_n = -rax * te + ray * tn + cfg.k_lat_p * e_n + cfg.k_lat_d * ev_n
        hdot = rvh + cfg.k_h * _clip(eh, -50.0, 50.0)
        return a_t, a_n, hdot

    def _loiter(self, x: float, y: float, h: float, vn: float, ve: float, va: float
                ) -> tuple[float, float, float]:
        cfg = self.cfg
        cx, cy = self.loiter_center
        r = self.loiter_radius
        d = self.loiter_direction
        dx, dy = x - cx, y - cy
        rho = math.hypot(dx, dy)
        vg = math.hypot(vn, ve)
        if rho < 1e-6:
            chi_d = math.atan2(ve, vn)
        else:
            bearing = math.atan2(dy, dx)
            chi_d = bearing + d * (0.5 * math.pi + math.atan(cfg.loiter_gain * (rho - r) / r))
        chi = math.atan2(ve, vn)
        near = max(0.0, 1.0 - abs(rho - r) / r)
        a_n = d * near * vg * vg / r + cfg.loiter_course_gain * vg * _wrap(chi_d - chi)
        a_t = 0.3 * (self.loiter_speed - va)
        hdot = cfg.k_h * _clip(self.loiter_altitude - h, -50.0, 50.0)
        self.position_error = 0.0
        return a_t, a_n, hdot
