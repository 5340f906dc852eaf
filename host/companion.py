"""Companion mode: the avoidance pipeline on a companion computer (e.g. a Raspberry Pi on the
Pixhawk's TELEM port), talking MAVLink to the autopilot through pymavlink.

    python -m host companion --mavlink udpin:0.0.0.0:14550 [--override]

Inputs (from the autopilot): ATTITUDE, GLOBAL_POSITION_INT (and GPS_RAW_INT when present),
RC_CHANNELS and DISTANCE_SENSOR (id = sonar index A0..A10). Each step (``--rate-hz``) they are
packed into the pipeline's SENSOR message: the autopilot's attitude and rates become ideal IMU
samples (specific force of a hovering vehicle, a model Earth field rotated by the yaw), so the
board code runs unchanged; ranges come from the DISTANCE_SENSORs received since the last step.

Outputs: HEARTBEAT (1 Hz, MAV_TYPE_ONBOARD_CONTROLLER), OBSTACLE_DISTANCE (``--od-rate-hz``, the
sonars as 72 x 5 deg bins, see shared_algos/obstacle_distance.py), and with ``--override``
RC_CHANNELS_OVERRIDE of the roll, pitch and yaw channels with the pipeline's steering (thesis
4.2), only while all of these hold: the avoidance switch (ch5) is on, the pipeline steers or
hovers, RC_CHANNELS is fresh and the link is fresh. Otherwise the channels are released (0) and
the pilot's sticks reach the autopilot directly. Throttle is never overridden.

Goal: the autopilot's current mission item (MISSION_CURRENT -> MISSION_REQUEST_INT -> MISSION_ITEM_INT
of a navigation command in a global frame; its acceptance radius, param2, or ``--goal-radius-m``)
or its position target (POSITION_TARGET_GLOBAL_INT, e.g. GUIDED) becomes the pipeline's goal
(shared_algos.planner.set_goal), the newest of the two winning; one the pipeline refuses is logged with the
reason. Before the first GPS fix the goal waits for it.

Link loss: no message from the vehicle for ``--link-timeout-s`` -> overrides stop (and a
release is sent in case the link is only one-way). Messages failing their CRC are dropped by
pymavlink and counted; the count is printed in the status lines and at exit.

Signing (``--signing-key FILE``, host/mavlink_signing.py): every frame sent is signed (MAVLink 2),
and only frames signed with the same key and newer than the last one of their stream are
believed; unsigned, forged and replayed frames are dropped and counted by reason. Without a key
the link is unauthenticated, and a warning says so. ``--new-key FILE`` makes a key file.

Exit codes (as host/cli.py): 0 ran, 2 bad input (malformed URL, bad option), 3 link failure
(endpoint unreachable, no heartbeat in time).
"""
import math
import sys
import time

from host.imu_gps_sim import speed_course
from host.mavlink_link import MavlinkLinkError, open_link, parse_url, mavlink2
from host.mavlink_signing import KeyFileError, LinkSigning, create_key, load_key
from shared_algos import imu as IMU
from shared_algos import protocol as P
from shared_algos.obstacle_distance import SonarBins
from shared_algos.rc import RcSettings

EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_LINK = 3

UINT16_MAX = 0xFFFF
SONARS = P.SONARS
GYRO_FS = 1      # +-500 deg/s
ACCEL_FS = 1     # +-4 g
FIELD_UT = 44.8  # Earth's field model (Taoyuan, WMM), declination 0: the autopilot's yaw is kept
INCLINATION_RAD = math.radians(36.5)
MODE_NAMES = P.MODE_NAMES
# MAV_CMD_NAV_* that lead to a place (waypoint, loiters, land, spline waypoint) and the global frames
NAV_PLACE_COMMANDS = (16, 17, 18, 19, 21, 31, 82)
GLOBAL_FRAMES = (0, 3, 5, 6, 10, 11)   # MAV_FRAME_GLOBAL(_RELATIVE_ALT, _INT, _RELATIVE_ALT_INT, _TERRAIN_ALT(_INT))


def add_arguments(p):
    """Options of ``python -m host companion`` (host/cli.py calls this)."""
    p.add_argument("--mavlink", metavar="URL",
                   help="autopilot link (required): udpin:0.0.0.0:14550, udpout:HOST:PORT, tcp:HOST:5760, "
                        "/dev/ttyAMA0,921600")
    p.add_argument("--override", action="store_true",
                   help="send RC_CHANNELS_OVERRIDE (roll, pitch, yaw) while the avoidance switch is on")
    p.add_argument("--sysid", type=int, default=255,
                   help="our MAVLink system id (default 255: ArduPilot accepts overrides only from SYSID_MYGCS)")
    p.add_argument("--compid", type=int, default=mavlink2.MAV_COMP_ID_OBSTACLE_AVOIDANCE,
                   help="our component id (default 196, MAV_COMP_ID_OBSTACLE_AVOIDANCE)")
    p.add_argument("--target-system", type=int, default=0,
                   help="vehicle system id (default 0: the first autopilot that heartbeats)")
    p.add_argument("--rcmap", default="1,2,3,4,5", metavar="T,R,P,Y,S",
                   help="autopilot RC channels of throttle, roll, pitch, yaw and the avoidance switch "
                        "(default 1,2,3,4,5: the thesis wiring; ArduPilot's default is 3,1,2,4,<switch>)")
    from host.cli_types import number
    p.add_argument("--rate-hz", type=number(1.0, 200.0, "Hz"), default=20.0,
                   help="pipeline steps per second, 1..200 Hz (default 20)")
    p.add_argument("--goal-radius-m", type=number(0.01, P.GOAL_RADIUS_MAX_CM / 100.0, "m"), default=2.0,
                   help="radius of a goal from the autopilot that gives none (a position target), m (default 2)")
    p.add_argument("--od-rate-hz", type=number(0.5, 50.0, "Hz"), default=10.0,
                   help="OBSTACLE_DISTANCE messages per second, 0.5..50 Hz (default 10)")
    p.add_argument("--heartbeat-timeout-s", type=number(0.0, None, "s", lo_open=True), default=10.0,
                   help="give up if the vehicle sends no HEARTBEAT within this time, s (default 10)")
    p.add_argument("--link-timeout-s", type=number(0.0, None, "s", lo_open=True), default=1.0,
                   help="no message for this long: the link is stale, overrides stop, s (default 1)")
    p.add_argument("--rc-timeout-s", type=number(0.0, None, "s", lo_open=True), default=0.5,
                   help="no RC_CHANNELS for this long: RC lost, overrides stop, s (default 0.5)")
    p.add_argument("--duration-s", type=number(0.0, None, "s"), default=0.0,
                   help="stop after this long, s (default 0: run until Ctrl-C)")
    p.add_argument("--status-interval-s", type=number(0.0, None, "s"), default=5.0,
                   help="status line period, s (default 5; 0 = none)")
    add_signing_arguments(p)


def add_signing_arguments(p):
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing: sign what is sent and accept only frames signed with this "
                        "32-byte key (mode 0600; the autopilot needs the same key, docs/mavlink.md; default none: unsigned)")
    p.add_argument("--new-key", metavar="FILE",
                   help="write a new random signing key to FILE (mode 0600) and exit (default none)")


def parse_rcmap(text):
    """'T,R,P,Y,S' -> tuple of five 1-based autopilot channels; ValueError with a sentence."""
    try:
        chans = tuple(int(x) for x in str(text).split(","))
    except ValueError:
        chans = ()
    if len(chans) != 5 or any(c < 1 or c > 8 for c in chans) or len(set(chans)) != 5:
        raise ValueError("--rcmap must be five different channels 1..8 as T,R,P,Y,S "
                         "(throttle, roll, pitch, yaw, switch), got %r" % (text,))
    return chans


class ImuFromAttitude:
    """ATTITUDE (rad, rad/s) -> ideal MPU-9250/AK8963 raw counts, through shared_algos.imu."""

    def __init__(self):
        self.field_ned = (FIELD_UT * math.cos(INCLINATION_RAD), 0.0, FIELD_UT * math.sin(INCLINATION_RAD))
        self.flags = GYRO_FS | (ACCEL_FS << P.IMU_ACCEL_FS_SHIFT) | P.IMU_VALID | P.IMU_MAG_VALID

    def sample(self, roll, pitch, yaw, p, q, r):
        cr, sr = math.cos(roll), math.sin(roll)
        cp, sp = math.cos(pitch), math.sin(pitch)
        cy, sy = math.cos(yaw), math.sin(yaw)
        # rows of R^T (NED -> FRD), ZYX Euler angles
        rt = ((cp * cy, cp * sy, -sp),
              (sr * sp * cy - cr * sy, sr * sp * sy + cr * cy, sr * cp),
              (cr * sp * cy + sr * sy, cr * sp * sy - sr * cy, cr * cp))
        f_ned = (0.0, 0.0, -1.0)     # hover: specific force is 1 g up
        acc = [sum(rt[i][k] * f_ned[k] for k in range(3)) for i in range(3)]
        mag = [sum(rt[i][k] * self.field_ned[k] for k in range(3)) for i in range(3)]
        return (IMU.frd_to_raw_gyro(p, q, r, GYRO_FS),
                IMU.frd_to_raw_accel(acc[0], acc[1], acc[2], ACCEL_FS),
                IMU.frd_to_raw_mag(mag[0], mag[1], mag[2]))


class Companion:
    """The companion loop over an open pymavlink connection ``link``.

    ``pipeline``: an object with step(sensor_msg, now_us) -> mode and out_us/mode/flags/
    direction_cdeg (shared_algos.pipeline.Pipeline). ``clock``: seconds, monotonic (injected for
    tests). ``log``: one-line messages for the user. ``signing``: the link's attached
    host.mavlink_signing.LinkSigning, or None (unauthenticated). Counters: sent (per message name),
    overrides, releases, bad_data (frames pymavlink dropped: bad CRC, or refused by signing), steps.
    """

    def __init__(self, link, pipeline, target_system, target_component=1, override=False,
                 rcmap=(1, 2, 3, 4, 5), rate_hz=20.0, od_rate_hz=10.0, link_timeout_s=1.0,
                 rc_timeout_s=0.5, clock=time.monotonic, log=None, layout=None, switch_on_us=None,
                 signing=None, goal_radius_cm=200):
        for name, v, lo, hi in (("rate_hz", rate_hz, 1.0, 200.0), ("od_rate_hz", od_rate_hz, 0.5, 50.0),
                                ("link_timeout_s", link_timeout_s, 0.05, 60.0),
                                ("rc_timeout_s", rc_timeout_s, 0.05, 60.0)):
            if not (isinstance(v, (int, float)) and lo <= v <= hi):
                raise ValueError("companion %s=%r must be within %g..%g" % (name, v, lo, hi))
        self.link = link
        self.signing = signing
        self.pipeline = pipeline
        self.target_system = target_system
        self.target_component = target_component
        self.override = bool(override)
        self.rcmap = tuple(rcmap)
        self.step_period_s = 1.0 / rate_hz
        self.od_period_s = 1.0 / od_rate_hz
        self.link_timeout_s = link_timeout_s
        self.rc_timeout_s = rc_timeout_s
        self.clock = clock
        self.log = log or (lambda s: sys.stderr.write("companion: %s\n" % s))
        self.switch_on_us = switch_on_us if switch_on_us is not None else RcSettings().switch_on_us
        self.bins = SonarBins(layout)
        self.imu = ImuFromAttitude()
        self.sensor = P.Message(P.MSG_SENSOR)
        self.ranges_cm = [0xFFFF] * SONARS     # RANGE_INVALID until a DISTANCE_SENSOR arrives
        self.range_rx_s = [None] * SONARS
        self.fresh_mask = 0
        self.attitude = None
        self.position = None
        self.velocity = None
        self.gps_fix = None
        self.gps_seq = 0
        self.rc = None
        self.rc_rx_s = None
        self.last_rx_s = None
        self.link_ok = False
        self.overriding = False
        self.release_left = 0
        self.next_step_s = None
        self.next_od_s = None
        self.next_hb_s = None
        self.sent = {"HEARTBEAT": 0, "OBSTACLE_DISTANCE": 0, "RC_CHANNELS_OVERRIDE": 0}
        self.received = {}
        self.overrides = 0
        self.releases = 0
        self.bad_data = 0
        self.ignored_sensors = 0
        self.steps = 0
        self.goal_radius_cm = goal_radius_cm   # a goal's radius when the autopilot gives none
        self.mission_seq = -1          # the autopilot's current mission item (MISSION_CURRENT)
        self.goal = None               # (lat_e7, lon_e7, radius_cm) the pipeline holds or waits for
        self.goal_waiting = False      # held back until the pipeline has its home fix
        self.goal_refusals = 0
        self.t0_s = clock()

    # --- input ---------------------------------------------------------------------------------
    def handle(self, msg, now_s):
        """One message from the link."""
        t = msg.get_type()
        if t == "BAD_DATA":
            self.bad_data += 1
            return
        if self.signing is not None and not msg.get_signed():
            self.signing.judge_unchecked(msg)   # an unknown message id, which pymavlink passes on unchecked
            return
        if msg.get_srcSystem() != self.target_system:
            return
        self.received[t] = self.received.get(t, 0) + 1
        self.last_rx_s = now_s
        if t == "ATTITUDE":
            self.attitude = (msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed, msg.yawspeed)
        elif t == "GLOBAL_POSITION_INT":
            self.position = (msg.lat, msg.lon)
            self.velocity = (msg.vx, msg.vy)     # cm/s north, east (the autopilot's estimate)
            self.gps_seq = (self.gps_seq + 1) & 0xFF
        elif t == "GPS_RAW_INT":
            self.gps_fix = (min(msg.fix_type, P.GPS_FIX_3D), min(msg.satellites_visible, 255))
        elif t == "RC_CHANNELS":
            self.rc = [msg.chan1_raw, msg.chan2_raw, msg.chan3_raw, msg.chan4_raw,
                       msg.chan5_raw, msg.chan6_raw, msg.chan7_raw, msg.chan8_raw, msg.chancount]
            self.rc_rx_s = now_s
        elif t == "POSITION_TARGET_GLOBAL_INT":
            self.offer_goal(msg.lat_int, msg.lon_int, self.goal_radius_cm, "position target")
        elif t == "MISSION_CURRENT":
            if msg.seq != self.mission_seq:
                self.mission_seq = msg.seq
                self._send("MISSION_REQUEST_INT", self.link.mav.mission_request_int_encode(
                    self.target_system, self.target_component, msg.seq))
        elif t == "MISSION_ITEM_INT":
            if msg.seq == self.mission_seq and msg.command in NAV_PLACE_COMMANDS \
                    and msg.frame in GLOBAL_FRAMES and (msg.x or msg.y):
                r = int(round(msg.param2 * 100.0)) if msg.param2 > 0 else self.goal_radius_cm
                self.offer_goal(msg.x, msg.y, min(r, P.GOAL_RADIUS_MAX_CM), "mission item %d" % msg.seq)
        elif t == "DISTANCE_SENSOR":
            i = msg.id
            if i >= SONARS or msg.orientation in (24, 25):   # not a ring sonar (PITCH_90/270: up/down)
                self.ignored_sensors += 1
                return
            cur = msg.current_distance
            if getattr(msg, "signal_quality", 0) == 1:
                r = 0xFFFF                   # "invalid signal"
            elif cur > msg.max_distance:
                r = 0                        # nothing in range: no echo (free)
            else:
                r = cur
            self.ranges_cm[i] = r
            self.range_rx_s[i] = now_s
            self.fresh_mask |= 1 << i

    def drain(self, now_s):
        """Read every message waiting on the link (non-blocking)."""
        n = 0
        while True:
            m = self.link.recv_match(blocking=False)
            if m is None:
                return n
            self.handle(m, now_s)
            n += 1

    def offer_goal(self, lat_e7, lon_e7, radius_cm, what):
        """A goal from the autopilot: to the pipeline now, or once it has its home fix."""
        g = (int(lat_e7), int(lon_e7), int(radius_cm))
        if g == self.goal:
            return
        self.goal = g
        self.goal_waiting = True
        self.log("goal from the autopilot's %s: lat %.7f lon %.7f radius %.1f m"
                 % (what, g[0] * 1e-7, g[1] * 1e-7, g[2] / 100.0))
        self._apply_goal()

    def _apply_goal(self):
        if not self.goal_waiting:
            return
        from shared_algos.planner import set_goal
        code = set_goal(self.pipeline, *self.goal)
        if code == P.ERR_GOAL_NO_HOME:
            return                    # tried again after each step until the first fix
        self.goal_waiting = False
        if code:
            self.goal_refusals += 1
            self.log("goal refused by the pipeline: %s (flying on without a goal)" % P.ERR_NAMES[code])

    # --- state ---------------------------------------------------------------------------------
    def link_fresh(self, now_s):
        return self.last_rx_s is not None and now_s - self.last_rx_s <= self.link_timeout_s

    def rc_fresh(self, now_s):
        return self.rc_rx_s is not None and now_s - self.rc_rx_s <= self.rc_timeout_s

    def pilot_us(self, project_ch):
        """Pilot PWM of project channel index (0 throttle .. 4 switch) from RC_CHANNELS, 0 if absent."""
        if self.rc is None:
            return 0
        v = self.rc[self.rcmap[project_ch] - 1]
        return 0 if v == UINT16_MAX else v

    def switch_on(self):
        return self.pilot_us(4) >= self.switch_on_us

    def fill_sensor(self, now_s):
        m = self.sensor
        now_us = int(round((now_s - self.t0_s) * 1e6))
        m.t_us = now_us & 0xFFFFFFFF
        m.range_cm = list(self.ranges_cm)
        m.sonar_fresh = self.fresh_mask & 0xFFFF
        self.fresh_mask = 0
        if self.attitude is not None:
            g, a, mg = self.imu.sample(*self.attitude)
            m.gyro_raw, m.accel_raw, m.mag_raw = list(g), list(a), list(mg)
            m.imu_flags = self.imu.flags
        else:
            m.gyro_raw, m.accel_raw, m.mag_raw = [0, 0, 0], [0, 0, 0], [0, 0, 0]
            m.imu_flags = 0
        if self.position is not None:
            m.lat_e7, m.lon_e7 = self.position
            fix, sats = self.gps_fix if self.gps_fix is not None else (P.GPS_FIX_3D, 10)
            m.gps_fix, m.gps_sats, m.gps_seq = fix, sats, self.gps_seq
            if self.velocity is not None:
                vn, ve = self.velocity
                m.gps_vel_valid = 1
                m.gps_speed_cm_s, m.gps_course_cdeg = speed_course(vn / 100.0, ve / 100.0)
            else:
                m.gps_vel_valid = 0
        else:
            m.gps_vel_valid = 0
            m.lat_e7 = m.lon_e7 = 0
            m.gps_fix, m.gps_sats, m.gps_seq = P.GPS_NO_FIX, 0, self.gps_seq
        rc = [self.pilot_us(k) for k in range(5)] + [0, 0, 0]
        m.rc_us = [min(v, 0xFFFF) for v in rc]
        m.rc_flags = 0 if (self.rc_fresh(now_s) and self.rc is not None and self.rc[8] > 0) else P.RC_SIGNAL_LOST
        return now_us

    # --- output --------------------------------------------------------------------------------
    def _send(self, name, msg):
        try:
            self.link.mav.send(msg)
            self.sent[name] = self.sent.get(name, 0) + 1
        except OSError:
            pass

    def send_override(self, roll_us, pitch_us, yaw_us):
        ch = [UINT16_MAX] * 8          # UINT16_MAX: leave this channel alone
        ch[self.rcmap[1] - 1] = roll_us
        ch[self.rcmap[2] - 1] = pitch_us
        ch[self.rcmap[3] - 1] = yaw_us
        self._send("RC_CHANNELS_OVERRIDE", self.link.mav.rc_channels_override_encode(
            self.target_system, self.target_component, *ch))

    def send_release(self):
        self.send_override(0, 0, 0)    # 0: give the channel back to the RC radio
        self.releases += 1

    def tick(self, now_s):
        """Run whatever is due: heartbeat, pipeline step + override decision, OBSTACLE_DISTANCE."""
        mv = mavlink2
        if self.next_hb_s is None or now_s >= self.next_hb_s:
            self.next_hb_s = now_s + 1.0
            self._send("HEARTBEAT", self.link.mav.heartbeat_encode(
                mv.MAV_TYPE_ONBOARD_CONTROLLER, mv.MAV_AUTOPILOT_INVALID, 0, 0, mv.MAV_STATE_ACTIVE))
        fresh = self.link_fresh(now_s)
        if fresh != self.link_ok:
            self.link_ok = fresh
            if fresh:
                self.log("link to system %d is up" % self.target_system)
            else:
                self.log("link to system %d is stale (nothing for %.1f s): overrides stopped"
                         % (self.target_system, self.link_timeout_s))
        if self.next_step_s is None or now_s >= self.next_step_s:
            self.next_step_s = now_s + self.step_period_s if self.next_step_s is None or \
                now_s - self.next_step_s > self.step_period_s else self.next_step_s + self.step_period_s
            now_us = self.fill_sensor(now_s)
            self.pipeline.step(self.sensor, now_us)
            self.steps += 1
            self._apply_goal()
            want = (self.override and fresh and self.rc_fresh(now_s) and self.switch_on()
                    and self.pipeline.mode in (P.MODE_STEER, P.MODE_HOVER))
            if want:
                o = self.pipeline.out_us
                self.send_override(o[1], o[2], o[3])
                self.overrides += 1
                self.overriding = True
                self.release_left = 0
            elif self.overriding or self.release_left:
                if self.overriding:
                    self.overriding = False
                    self.release_left = 3      # a few times: one frame may be lost
                self.send_release()
                self.release_left -= 1
        if self.next_od_s is None or now_s >= self.next_od_s:
            self.next_od_s = now_s + self.od_period_s
            self.send_obstacle_distance(now_s)

    def send_obstacle_distance(self, now_s):
        rng = list(self.ranges_cm)
        for i in range(SONARS):   # a sonar silent for longer than PX4's 500 ms bin timeout: unknown
            if self.range_rx_s[i] is None or now_s - self.range_rx_s[i] > 0.5:
                rng[i] = 0xFFFF
        b = self.bins
        d = b.convert(rng)
        t_us = int(round((now_s - self.t0_s) * 1e6))
        self._send("OBSTACLE_DISTANCE", self.link.mav.obstacle_distance_encode(
            t_us, mavlink2.MAV_DISTANCE_SENSOR_ULTRASOUND, list(d), 5, b.min_distance_cm,
            b.max_distance_cm, 5.0, 0.0, mavlink2.MAV_FRAME_BODY_FRD))

    def crc_errors(self):
        """Frames pymavlink rejected (bad CRC, bad length...), as it counts them, less those the
        signing refused (counted by reason in ``signing``)."""
        n = getattr(self.link.mav, "total_receive_errors", 0)
        return n - self.signing.rejected() if self.signing is not None else n

    def status(self, now_s):
        mode = self.pipeline.mode
        return ("link %s, RC %s, switch %s, mode %s, overrides %d, releases %d, OBSTACLE_DISTANCE %d, "
                "bad frames dropped %d, %s"
                % ("ok" if self.link_fresh(now_s) else "STALE", "ok" if self.rc_fresh(now_s) else "lost",
                   "on" if self.switch_on() else "off",
                   MODE_NAMES[mode] if 0 <= mode < len(MODE_NAMES) else mode, self.overrides,
                   self.releases, self.sent["OBSTACLE_DISTANCE"], self.crc_errors(),
                   self.signing.summary() if self.signing is not None else "UNAUTHENTICATED (unsigned)"))

    def run(self, duration_s=0.0, status_interval_s=0.0, sleep=time.sleep):
        """Loop until ``duration_s`` has passed (0 = forever; Ctrl-C ends it)."""
        start = self.clock()
        next_status = start + status_interval_s if status_interval_s > 0 else None
        try:
            while True:
                now = self.clock()
                if duration_s > 0 and now - start >= duration_s:
                    break
                self.drain(now)
                self.tick(now)
                if next_status is not None and now >= next_status:
                    next_status = now + status_interval_s
                    self.log(self.status(now))
                wait = min(self.next_step_s, self.next_od_s, self.next_hb_s) - self.clock()
                if wait > 0:
                    sel = getattr(self.link, "select", None)
                    if sel is not None:
                        sel(min(wait, 0.05))
                    else:
                        sleep(min(wait, 0.05))
        except KeyboardInterrupt:
            pass
        if self.overriding:
            self.send_release()
            self.overriding = False


def wait_heartbeat(link, timeout_s, target_system=0, clock=time.monotonic):
    """First autopilot HEARTBEAT (from ``target_system`` if non-zero) within timeout_s, or None.
    Heartbeats of ground stations and other companions (MAV_AUTOPILOT_INVALID) are skipped."""
    end = clock() + timeout_s
    while True:
        left = end - clock()
        if left <= 0:
            return None
        m = link.recv_match(type="HEARTBEAT", blocking=True, timeout=min(left, 0.25))
        if m is None:
            continue
        if m.autopilot == mavlink2.MAV_AUTOPILOT_INVALID and not target_system:
            continue
        if target_system and m.get_srcSystem() != target_system:
            continue
        return m


def main(args, pipeline=None, log=None):
    """``python -m host companion``; returns the exit code. ``pipeline``: for tests."""
    say = log or (lambda s: sys.stderr.write("companion: %s\n" % s))

    def fail(msg, code):
        sys.stderr.write("error: %s\n" % msg)
        return code

    if getattr(args, "new_key", None):
        try:
            create_key(args.new_key)
        except KeyFileError as e:
            return fail(str(e), EXIT_BAD_INPUT)
        say("new signing key in %s (mode 0600); give the autopilot the same key (docs/mavlink.md)" % args.new_key)
        return EXIT_OK
    try:
        if not args.mavlink:
            raise ValueError("--mavlink URL is required (e.g. udpin:0.0.0.0:14550)")
        parse_url(args.mavlink)
        rcmap = parse_rcmap(args.rcmap)
        for name in ("sysid",):
            v = getattr(args, name)
            if not 1 <= v <= 255:
                raise ValueError("--sysid must be 1..255, got %d" % v)
        if not 0 <= args.compid <= 255:
            raise ValueError("--compid must be 0..255, got %d" % args.compid)
        for name in ("heartbeat_timeout_s", "link_timeout_s", "rc_timeout_s"):
            if not getattr(args, name) > 0:
                raise ValueError("--%s must be positive" % name.replace("_", "-"))
        key = load_key(args.signing_key) if getattr(args, "signing_key", None) else None
    except (MavlinkLinkError, ValueError) as e:   # KeyFileError too: nothing is opened or sent
        return fail(str(e), EXIT_BAD_INPUT)
    try:
        link = open_link(args.mavlink, args.sysid, args.compid)
    except MavlinkLinkError as e:
        return fail(str(e), EXIT_LINK)
    signing = LinkSigning(key).attach(link.mav) if key is not None else None
    if signing is None:
        say("WARNING: the link %s is unauthenticated: anyone who can send MAVLink on it can feed this "
            "companion and the autopilot; use --signing-key FILE (docs/mavlink.md)" % args.mavlink)
    try:
        say("waiting up to %.0f s for a HEARTBEAT on %s" % (args.heartbeat_timeout_s, args.mavlink))
        hb = wait_heartbeat(link, args.heartbeat_timeout_s, args.target_system)
        if hb is None:
            refused = ""
            if signing is not None and signing.rejected():
                refused = "; %s: does the autopilot sign with this key?" % signing.summary()
            return fail("no HEARTBEAT from a vehicle on %s within %.1f s: check the URL, that the autopilot "
                        "streams to this port, and the baud rate%s"
                        % (args.mavlink, args.heartbeat_timeout_s, refused), EXIT_LINK)
        target = hb.get_srcSystem()
        say("vehicle: system %d component %d (autopilot type %d)" % (target, hb.get_srcComponent(), hb.autopilot))
        # ask for the inputs at useful rates (ArduPilot honours it; PX4 streams them anyway)
        for msg_id, hz in ((mavlink2.MAVLINK_MSG_ID_ATTITUDE, 20), (mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 5),
                           (mavlink2.MAVLINK_MSG_ID_RC_CHANNELS, 10), (mavlink2.MAVLINK_MSG_ID_DISTANCE_SENSOR, 10)):
            link.mav.command_long_send(target, hb.get_srcComponent(), mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                       msg_id, 1e6 / hz, 0, 0, 0, 0, 0)
        if pipeline is None:
            try:
                from shared_algos.params import Config
                from shared_algos.pipeline import Pipeline
                pipeline = Pipeline(Config())
            except Exception as e:
                return fail("the avoidance pipeline cannot start: %s" % e, EXIT_BAD_INPUT)
        try:
            comp = Companion(link, pipeline, target, hb.get_srcComponent(), override=args.override,
                             rcmap=rcmap, rate_hz=args.rate_hz, od_rate_hz=args.od_rate_hz,
                             link_timeout_s=args.link_timeout_s, rc_timeout_s=args.rc_timeout_s, log=say,
                             signing=signing, goal_radius_cm=int(round(getattr(args, "goal_radius_m", 2.0) * 100)))
        except ValueError as e:
            return fail(str(e), EXIT_BAD_INPUT)
        comp.last_rx_s = comp.clock()
        comp.run(args.duration_s, args.status_interval_s)
        say("stopped: " + comp.status(comp.clock()))
        return EXIT_OK
    finally:
        try:
            link.close()
        except OSError:
            pass


if __name__ == "__main__":
    import argparse
    _p = argparse.ArgumentParser(prog="python -m host.companion")
    add_arguments(_p)
    sys.exit(main(_p.parse_args()))
