"""Discrete PID (thesis eq. 3.23) and the cascaded angle -> rate controller (thesis fig. 3.4).

    e   = setpoint - measured
    out = Kp e + Ki sum(e dt) + Kd d(e)/dt                                   (eq. 3.23)

Departures from the textbook form, each standard practice (simple-pid, PX4 mc_rate_control):

- Derivative on measurement: the D term is -Kd d(measured)/dt, so a setpoint step gives no
  derivative kick; for a constant setpoint it equals eq. 3.23's term. The first update after
  construction or reset() has no D term (there is no previous measurement).
- The integral is kept as the I *term* (sum of Ki e dt, output units), clamped to
  +-integral_limit and to the output limits, and not integrated further while the output is
  saturated in the direction the error pushes (conditional integration): no windup.
- Output clamped to [out_min, out_max].
- ``error_wrap`` (e.g. 2 pi for a yaw angle loop) wraps the error and the measurement change into
  [-wrap/2, wrap/2), so heading 179 deg -> -179 deg is a 2 deg error, not 358 deg.
- A NaN/inf input or a dt <= 0 (or NaN) returns the previous output unchanged, leaves the state
  alone and sets ``flags`` (FLAG_NAN / FLAG_BAD_DT); no exception in the control loop.

Cascade (fig. 3.4): the angle loop (rad -> rad/s) produces the rate setpoint, the rate loop
(rad/s -> normalised torque) produces the output. Units of PidSettings / make_cascade:

- angle loop: P in 1/s (rad/s of rate setpoint per rad of angle error), output limited to
  +-rate_max_dps (converted to rad/s);
- rate loop: P in 1/(rad/s), I in 1/rad, D in s/rad; output = normalised body torque in
  [-out_max, out_max], where 1.0 is the airframe's full differential thrust on that axis (the
  mixer input, as PX4's actuator_controls).

The default gains are PX4's multicopter defaults (MC_ROLL_P 6.5 -> 5 here, MC_ROLLRATE_P 0.15,
_I 0.2, _D 0.003, MC_YAW_P 2.8, MC_YAWRATE_P 0.2, _I 0.1). They assume a small quad whose full
roll/pitch torque gives about 100-300 rad/s^2 of angular acceleration (yaw about 20-60): tests/
test_pid.py closes the loop on such a plant with a 20 ms motor lag at 250 Hz and checks the
step response.
"""
import math

from shared_algos._compat import const, is_finite
from shared_algos.pid_settings import PARAMS, PidSettings  # noqa: F401  (the settings, apart: a board loads them without this code)

FLAG_NAN = const(1)        # NaN/inf setpoint or measurement: previous output returned
FLAG_BAD_DT = const(2)     # dt <= 0 or NaN/inf: previous output returned
FLAG_SATURATED = const(4)  # info: the output hit out_min or out_max

_DEG_TO_RAD = math.pi / 180.0


def _clamp(x, lo, hi):
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


def _wrap(x, period):
    """Wrap x into [-period/2, period/2)."""
    half = 0.5 * period
    return x - period * math.floor((x + half) / period)


def _finite_number(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not is_finite(v):
        raise ValueError("Pid %s must be a finite number, got %r" % (name, v))
    return float(v)


class Pid:
    """PID controller; ``update(setpoint, measured, dt_s)`` -> output. See the module docstring.

    kp, ki, kd: gains (output units per error unit, per error*s, per error/s).
    out_min, out_max: output limits (out_min < out_max).
    integral_limit: |I term| limit in output units (None: only the output limits).
    error_wrap: period for angle errors (e.g. 2*pi), None for no wrap.
    """

    def __init__(self, kp, ki, kd, out_min, out_max, integral_limit=None, error_wrap=None):
        self.kp = _finite_number("kp", kp)
        self.ki = _finite_number("ki", ki)
        self.kd = _finite_number("kd", kd)
        self.out_min = _finite_number("out_min", out_min)
        self.out_max = _finite_number("out_max", out_max)
        if not self.out_min < self.out_max:
            raise ValueError("Pid out_min=%r must be below out_max=%r" % (out_min, out_max))
        # derived once: the I term lives in the output range (widened to include 0) and
        # within +-integral_limit
        i_lo = min(self.out_min, 0.0)
        i_hi = max(self.out_max, 0.0)
        if integral_limit is None:
            self.integral_limit = None
        else:
            lim = _finite_number("integral_limit", integral_limit)
            if lim < 0.0:
                raise ValueError("Pid integral_limit must be >= 0, got %r" % (integral_limit,))
            self.integral_limit = lim
            i_lo = max(i_lo, -lim)
            i_hi = min(i_hi, lim)
        self._i_lo = i_lo
        self._i_hi = i_hi
        if error_wrap is None:
            self.error_wrap = None
        else:
            w = _finite_number("error_wrap", error_wrap)
            if w <= 0.0:
                raise ValueError("Pid error_wrap must be a positive period, got %r" % (error_wrap,))
            self.error_wrap = w
        self.reset()

    def reset(self, i_term=0.0):
        """Clear the state; ``i_term`` preloads the integral (bumpless transfer)."""
        self.i_term = _clamp(_finite_number("reset i_term", i_term), self._i_lo, self._i_hi)
        self.p_term = 0.0
        self.d_term = 0.0
        self.output = 0.0
        self.flags = 0
        self._last_measured = 0.0
        self._has_last = False

    def update(self, setpoint, measured, dt_s):
        """One step; returns the output (also ``.output``); see ``.flags``."""
        if not (is_finite(setpoint) and is_finite(measured)):
            self.flags = FLAG_NAN
            return self.output
        if not is_finite(dt_s) or dt_s <= 0.0:
            self.flags = FLAG_BAD_DT
            return self.output
        error = setpoint - measured
        wrap = self.error_wrap
        if wrap is not None:
            error = _wrap(error, wrap)
        p = self.kp * error
        d = 0.0
        if self._has_last:
            dm = measured - self._last_measured
            if wrap is not None:
                dm = _wrap(dm, wrap)
            d = -self.kd * dm / dt_s   # derivative on measurement: no kick on setpoint steps
        i = self.i_term
        di = self.ki * error * dt_s
        i_new = _clamp(i + di, self._i_lo, self._i_hi)
        out = p + i_new + d
        flags = 0
        # conditional integration: do not grow the integral further into a saturated output
        if (out > self.out_max and di > 0.0) or (out < self.out_min and di < 0.0):
            i_new = i
            out = p + i_new + d
        if out > self.out_max:
            out = self.out_max
            flags = FLAG_SATURATED
        elif out < self.out_min:
            out = self.out_min
            flags = FLAG_SATURATED
        self.p_term = p
        self.i_term = i_new
        self.d_term = d
        self.output = out
        self._last_measured = measured
        self._has_last = True
        self.flags = flags
        return out

    def __call__(self, setpoint, measured, dt_s):
        return self.update(setpoint, measured, dt_s)


class CascadePid:
    """Angle loop feeding a rate loop (fig. 3.4). ``rate_setpoint`` holds the inner setpoint."""

    def __init__(self, angle_pid, rate_pid):
        if not isinstance(angle_pid, Pid) or not isinstance(rate_pid, Pid):
            raise ValueError("CascadePid needs two Pid objects (angle_pid, rate_pid)")
        self.angle_pid = angle_pid
        self.rate_pid = rate_pid
        self.rate_setpoint = 0.0
        self.output = 0.0
        self.flags = 0

    def update(self, angle_setpoint, angle_measured, rate_measured, dt_s):
        """angle in rad, rate in rad/s -> rate-loop output. flags = angle flags | rate flags."""
        self.rate_setpoint = self.angle_pid.update(angle_setpoint, angle_measured, dt_s)
        self.output = self.rate_pid.update(self.rate_setpoint, rate_measured, dt_s)
        self.flags = self.angle_pid.flags | self.rate_pid.flags
        return self.output

    def reset(self):
        self.angle_pid.reset()
        self.rate_pid.reset()
        self.rate_setpoint = 0.0
        self.output = 0.0
        self.flags = 0


AXES = ("roll", "pitch", "yaw")


def make_cascade(settings, axis):
    """CascadePid for ``axis`` in ("roll", "pitch", "yaw") from PidSettings (None = defaults)."""
    s = settings if settings is not None else PidSettings()
    if not isinstance(s, PidSettings):
        raise ValueError("make_cascade needs a PidSettings, got %r" % (s,))
    if axis == "roll" or axis == "pitch":
        rate_max = s.rp_rate_max_dps * _DEG_TO_RAD
        angle = Pid(s.rp_angle_p, 0.0, 0.0, -rate_max, rate_max)
        rate = Pid(s.rp_rate_p, s.rp_rate_i, s.rp_rate_d, -s.rp_out_max, s.rp_out_max,
                   integral_limit=s.rp_rate_i_limit)
    elif axis == "yaw":
        rate_max = s.yaw_rate_max_dps * _DEG_TO_RAD
        angle = Pid(s.yaw_angle_p, 0.0, 0.0, -rate_max, rate_max, error_wrap=2.0 * math.pi)
        rate = Pid(s.yaw_rate_p, s.yaw_rate_i, s.yaw_rate_d, -s.yaw_out_max, s.yaw_out_max,
                   integral_limit=s.yaw_rate_i_limit)
    else:
        raise ValueError("make_cascade axis must be one of roll/pitch/yaw, got %r" % (axis,))
    return CascadePid(angle, rate)
