"""The pilot model and the RC PPM link it drives.

The pilot (Futaba T10J, mode 2) holds the forward stick to keep a cruise speed and yaws toward
the goal; with the roll stick it only damps sideways drift (as a pilot flying angle mode does),
it never steers sideways on purpose. It sees the vehicle (true state), as a pilot on the field does, and
never avoids anything: flying the pilot alone (the ``pilot`` target) is the no-avoidance baseline.

Sticks -> PWM by eq. 4.7 (``shared_algos.rc``). Conventions (docs/host.md): roll PWM above centre
= right, elevator PWM above centre = forward (nose down), rudder above centre = yaw right;
ch5 above rc.switch_on_us = avoidance on.

``PpmLink`` models the receiver -> PPM encoder -> board path: integer microseconds with a little
jitter, and the PPM pulse train (edge timestamps) for boards that decode PPM themselves.
"""
import math

import numpy as np

from shared_algos import rc

from host.draws import BlockDraws

DEG = math.pi / 180.0


class PilotSettings:
    def __init__(self, **kw):
        self.cruise_speed_mps = 1.5     # m/s: forward speed the pilot holds
        self.speed_gain_deg_per_mps = 8.0  # deg of forward tilt per m/s of speed error
        self.max_forward_tilt_deg = 30.0  # deg: most forward tilt the pilot asks for
        self.max_back_tilt_deg = 30.0     # deg: most backward tilt (braking) the pilot asks for
        self.lateral_gain_deg_per_mps = 5.0  # deg of roll per m/s of sideways drift (damped)
        self.max_lateral_roll_deg = 8.0  # deg of roll: the pilot's drift correction at most
        self.yaw_gain_per_s = 1.0       # rudder: yaw-rate setpoint (deg/s) per deg of heading error
        self.max_yaw_rate_deg_s = 45.0  # deg/s the pilot commands at most
        self.throttle_us = 1508         # us: hover throttle (altitude held by the autopilot)
        self.switch_us = 2000           # us: ch5, avoidance on
        self.slow_radius_m = 4.0        # m: the pilot slows down within this distance of the goal
        for k, v in kw.items():
            if not hasattr(self, k):
                raise ValueError("unknown pilot setting '%s'" % k)
            setattr(self, k, v)
        if not (0.0 < self.cruise_speed_mps <= 10.0):
            raise ValueError("pilot cruise speed must be in (0, 10] m/s, got %r" % self.cruise_speed_mps)


class Pilot:
    def __init__(self, goal_x_m, goal_y_m, vehicle_settings, settings=None, calibration=None):
        self.s = settings or PilotSettings()
        self.vs = vehicle_settings
        self.cal = calibration or rc.RcCalibration()
        self.goal = (goal_x_m, goal_y_m)
        self.rc_us = [0] * 8
        self.pitch_stick_deg = 0.0
        self.yaw_stick_deg = 0.0
        self.roll_stick_deg = 0.0

    def sticks(self, st):
        """True vehicle state -> rc_us (8 channels, us)."""
        s = self.s
        gx, gy = self.goal
        dist = math.hypot(gx - st.x_m, gy - st.y_m)
        bearing = math.atan2(gy - st.y_m, gx - st.x_m)
        err = (bearing - st.yaw_rad + math.pi) % (2.0 * math.pi) - math.pi
        rate_dps = max(-s.max_yaw_rate_deg_s, min(s.max_yaw_rate_deg_s, s.yaw_gain_per_s * err / DEG))
        # the autopilot turns rudder stick deg into max_yaw_rate/90 deg/s per deg
        self.yaw_stick_deg = rate_dps * rc.ANGLE_SPAN_DEG / self.vs.max_yaw_rate_deg_s
        v_cruise = s.cruise_speed_mps * min(1.0, max(0.3, dist / s.slow_radius_m))
        cy, sy = math.cos(st.yaw_rad), math.sin(st.yaw_rad)
        v_fwd = st.vn_mps * cy + st.ve_mps * sy
        tilt_ff_deg = self.vs.tilt_for_speed_rad(v_cruise) / DEG
        fwd_deg = tilt_ff_deg + s.speed_gain_deg_per_mps * (v_cruise - v_fwd)
        fwd_deg = max(-s.max_back_tilt_deg, min(s.max_forward_tilt_deg, fwd_deg))
        self.pitch_stick_deg = self.vs.tilt_to_stick_deg(fwd_deg)
        v_right = -st.vn_mps * sy + st.ve_mps * cy
        lim = s.max_lateral_roll_deg
        self.roll_stick_deg = self.vs.tilt_to_stick_deg(max(-lim, min(lim, -s.lateral_gain_deg_per_mps * v_right)))
        c = self.cal
        r = self.rc_us
        r[0] = int(s.throttle_us)
        r[1] = rc.angle_deg_to_pwm_us(self.roll_stick_deg, c)
        r[2] = rc.angle_deg_to_pwm_us(self.pitch_stick_deg, c)
        r[3] = rc.angle_deg_to_pwm_us(self.yaw_stick_deg, c)
        r[4] = int(s.switch_us)
        r[5] = 1500
        r[6] = 1500
        r[7] = 1500
        return r


class PpmLink:
    """Receiver + PPM encoder: channel pulse widths with +-jitter_us of integer jitter."""

    FRAME_US = 22500   # standard 8-channel PPM frame
    PULSE_US = 400     # separator pulse

    def __init__(self, jitter_us=1, rng=None):
        self.jitter_us = int(jitter_us)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self._jitter = None    # BlockDraws of the jitter, per frame width (one width per link)

    def transmit(self, rc_us):
        if self.jitter_us <= 0:
            return [int(v) for v in rc_us]
        n = len(rc_us)
        if self._jitter is None or self._jitter.width != n:
            # the draws of rng.integers(-jitter, jitter + 1, n), a block of frames at a time
            # (host/draws.py); a frame of another width starts a new block (the simulator's
            # frames are all RC_CHANNELS wide)
            lo, hi = -self.jitter_us, self.jitter_us + 1
            self._jitter = BlockDraws(lambda count: self.rng.integers(lo, hi, count), n)
        j = self._jitter.next()
        return [int(v) + d if v else 0 for v, d in zip(rc_us, j)]

    def edges_us(self, rc_us, t0_us=0):
        """One PPM frame as rising-edge timestamps (us): a pulse starts every channel width,
        then the sync gap fills the frame. What a board's PPM pin IRQ would timestamp."""
        edges = [t0_us]
        t = t0_us
        for v in rc_us:
            t += int(v)
            edges.append(t)
        edges.append(t0_us + max(self.FRAME_US, t - t0_us + 3000))
        return edges
