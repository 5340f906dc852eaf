"""Faults injected into a simulated flight: ``sim --fault KIND[:ARGS]@START_S[+DURATION_S]``.

    faults = [parse_fault("sonar-dead:5@4"), parse_fault("rc-loss@10+3")]
    injector = FaultInjector(faults, n_sonars, gps_origin)
    injector.apply_sensors(msg, t_s)          # after the sensor models, before the frame is encoded
    injector.link_action(t_s, rng)            # 'send', 'hold' (a hung board: nothing sent), 'duplicate', 'reorder'
    injector.observe(t_s, cmd_flags, status)  # records when the board first flagged each fault

Each fault acts from START_S for DURATION_S seconds (to the end of the flight without one). They
act at the board's inputs, as the hardware would present them:

| kind | what the board receives |
|---|---|
| ``sonar-dead:I[,J..]`` | sonar I never answers: its reading is RANGE_INVALID (no echo pulse at all) |
| ``sonar-blind:I[,J..]`` | sonar I fires and never hears an echo: RANGE_NO_ECHO (covered, absorbed) |
| ``sonar-stuck:I:CM`` | sonar I reads CM centimetres whatever is there |
| ``sonar-silent`` | no sonar reports: no fresh bit, the readings stay as they were |
| ``gps-loss`` | no fix (and no velocity) |
| ``gps-jump:M`` | every fix M metres north of the truth |
| ``gps-far:KM`` | every fix KM kilometres north-east of the truth (a first fix far from home when START_S is 0) |
| ``imu-nan`` | the IMU model's sample is NaN: at the SENSOR interface its counts are 0 (a zero-norm accelerometer) |
| ``imu-saturate`` | every axis of gyro, accel and mag at +32767 / -32768 (alternating sign) |
| ``imu-invalid`` | the IMU-valid and mag-valid bits cleared |
| ``rc-loss`` | the receiver's signal-lost bit set, the sticks frozen |
| ``frames-reorder:RATE`` | a frame is held back with probability RATE and sent after the next one |
| ``frames-duplicate:RATE`` | a frame is sent twice with probability RATE |
| ``board-hang`` | the board receives nothing and sends nothing: its servo pulses stop, and the autopilot sees no RC (its own RC failsafe) |

Electrical faults act at the pins, so only a target whose sensors are modelled there takes them
(``Target.pin_faults``: ``micropython-flight``, host/periph.py; ``avr-flight``, avrsim/flight_harness.c):

| kind | what the board's pins see |
|---|---|
| ``i2c-nack`` | the MPU-9250 does not acknowledge its address: every transfer OSError(ENODEV) |
| ``i2c-stuck`` | SDA held low: every transfer runs to its timeout, OSError(ETIMEDOUT) |
| ``mag-nack`` | the AK8963 does not acknowledge |
| ``gps-noise:PM`` | each byte on the GPS UART gets a bit flipped with probability PM per mille |
| ``ppm-drop`` / ``ppm-extra`` | one PPM frame in four misses a pulse / carries a noise spike 700 us in |

Detection: each kind names the board's diagnostic bits (``protocol.FLAG_*``) or STATUS counters
that show it; the flight's first step showing one of them after START_S is when the board flagged
it. ``board-hang`` is detected by the autopilot's RC failsafe (host.vehicle), not by the board.
"""
from shared_algos import protocol as P
from shared_algos.sonar_layout import RANGE_INVALID, RANGE_NO_ECHO

INT16_MAX = 32767


class FaultError(ValueError):
    """A malformed --fault argument."""


def _flag(name):
    """A protocol flag bit by name, 0 when this protocol version has no such bit."""
    return getattr(P, "FLAG_" + name.upper(), 0)


# kind -> (argument names, the FLAG_* names that show it, STATUS counters that show it, help)
KINDS = {
    "sonar-dead": (("sonars",), ("sonar_dead",), (), "sonar I never answers (RANGE_INVALID)"),
    "sonar-blind": (("sonars",), ("sonar_dead", "sonar_blind"), (), "sonar I never hears an echo (RANGE_NO_ECHO)"),
    "sonar-stuck": (("sonar", "cm"), ("sonar_dead", "sonar_stuck"), (), "sonar I reads CM cm"),
    "sonar-silent": ((), ("sonar_dead", "no_data_ahead"), (), "no sonar reports"),
    "gps-loss": ((), ("no_gps",), (), "no GPS fix"),
    "gps-jump": (("m",), ("gps_rejected",), (), "every fix M metres north"),
    "gps-far": (("km",), ("gps_rejected", "no_gps"), (), "every fix KM km north-east"),
    "imu-nan": ((), ("ahrs_degenerate", "no_imu", "imu_saturated"), (), "IMU counts 0 (a NaN sample)"),
    "imu-saturate": ((), ("imu_saturated", "ahrs_degenerate", "no_imu"), (), "every IMU axis saturated"),
    "imu-invalid": ((), ("no_imu",), (), "IMU-valid bits cleared"),
    "rc-loss": ((), ("rc_lost",), (), "receiver signal lost"),
    "frames-reorder": (("rate",), ("clock_fault",), ("seq_reordered",), "frames swapped with probability RATE"),
    "frames-duplicate": (("rate",), ("clock_fault",), ("seq_duplicates",), "frames sent twice with probability RATE"),
    "board-hang": ((), (), (), "the board receives and sends nothing"),
    "i2c-nack": ((), ("no_imu",), (), "the MPU-9250 does not acknowledge (pins)"),
    "i2c-stuck": ((), ("no_imu",), (), "the I2C bus held low (pins)"),
    "mag-nack": ((), ("mag_rejected",), (), "the AK8963 does not acknowledge (pins)"),
    "gps-noise": (("pm",), ("no_gps",), (), "GPS UART bytes hit with probability PM/1000 (pins)"),
    "ppm-drop": ((), (), (), "one PPM frame in four misses a pulse (pins)"),
    "ppm-extra": ((), (), (), "one PPM frame in four has a noise spike (pins)"),
}
# the kinds that act at the pins (Target.pin_faults), and what host/pinboard.py's "elec" makes of each
PIN_KINDS = {"i2c-nack": ("i2c", "nack"), "i2c-stuck": ("i2c", "stuck"), "mag-nack": ("i2c", "mag-nack"),
             "gps-noise": ("gps_noise_pm", None), "ppm-drop": ("ppm", "drop"), "ppm-extra": ("ppm", "extra")}

# what `bench --faults all` flies: each kind with these arguments, from 5 s for the rest of the
# flight, except the RC loss (3 s) and the hung board (2 s), which end
DEFAULT_FAULTS = ("sonar-dead:5@5", "sonar-blind:4,5,6@5", "sonar-blind:5@5", "sonar-stuck:5:300@5",
                  "sonar-silent@5", "gps-loss@5", "gps-jump:20@5", "gps-far:300@5", "imu-nan@5", "imu-saturate@5",
                  "imu-invalid@5", "rc-loss@5+3", "frames-reorder:0.05@5", "frames-duplicate:0.05@5",
                  "board-hang@5+2")


# the electrical kinds with their bench timing (bench --faults i2c-nack,... on a pin target; not in 'all',
# which every target flies)
DEFAULT_PIN_FAULTS = ("i2c-nack@5", "i2c-stuck@5", "mag-nack@5", "gps-noise:300@5", "ppm-drop@5", "ppm-extra@5")


def kinds_text():
    return ", ".join("%s%s" % (k, "".join(":" + a.upper() for a in v[0])) for k, v in KINDS.items())


class Fault:
    def __init__(self, text, kind, args, start_s, duration_s):
        self.text = text
        self.kind = kind
        self.args = args
        self.start_s = start_s
        self.duration_s = duration_s      # None: to the end of the flight
        _a, flags, counters, _h = KINDS[kind]
        self.flag_mask = 0
        for f in flags:
            self.flag_mask |= _flag(f)
        self.counters = counters
        self.detected_s = None            # flight time of the first step that showed it

    def active(self, t_s):
        if t_s < self.start_s:
            return False
        return self.duration_s is None or t_s < self.start_s + self.duration_s

    def detectable(self):
        return bool(self.flag_mask or self.counters or self.kind == "board-hang")

    def as_dict(self):
        return {"fault": self.text, "kind": self.kind, "start_s": self.start_s, "duration_s": self.duration_s,
                "detected_s": self.detected_s,
                "detect_delay_s": None if self.detected_s is None else round(self.detected_s - self.start_s, 3)}


def _number(text, what, fault, lo, hi, integer=False):
    try:
        v = int(text) if integer else float(text)
    except ValueError:
        raise FaultError("--fault %s: %s must be %s, got %r" % (fault, what, "an integer" if integer else "a number", text))
    if not (lo <= v <= hi):
        raise FaultError("--fault %s: %s must be in %s..%s, got %s" % (fault, what, lo, hi, text))
    return v


def parse_fault(text, n_sonars=11):
    """'KIND[:ARGS]@START_S[+DURATION_S]' -> Fault; FaultError (one line, with the list of kinds)."""
    if not isinstance(text, str) or "@" not in text:
        raise FaultError("--fault %r: needs KIND[:ARGS]@START_S[+DURATION_S] (kinds: %s)" % (text, kinds_text()))
    spec, when = text.rsplit("@", 1)
    parts = spec.split(":")
    kind, raw = parts[0], parts[1:]
    if kind not in KINDS:
        raise FaultError("--fault %s: unknown kind %r (kinds: %s)" % (text, kind, kinds_text()))
    names = KINDS[kind][0]
    if len(raw) != len(names):
        raise FaultError("--fault %s: %s takes %s (kinds: %s)" % (
            text, kind, ":".join(a.upper() for a in names) or "no arguments", kinds_text()))
    args = {}
    for name, v in zip(names, raw):
        if name == "sonars":
            args[name] = sorted({_number(x, "sonar index", text, 0, n_sonars - 1, True) for x in v.split(",")})
        elif name == "sonar":
            args[name] = _number(v, "sonar index", text, 0, n_sonars - 1, True)
        elif name == "cm":
            args[name] = _number(v, "range", text, 0, 65534, True)
        elif name == "rate":
            args[name] = _number(v, "rate", text, 0.0, 1.0)
        elif name == "m":
            args[name] = _number(v, "jump", text, -100000.0, 100000.0)
        elif name == "km":
            args[name] = _number(v, "distance", text, 0.0, 20000.0)
        elif name == "pm":
            args[name] = _number(v, "rate per mille", text, 0, 1000, True)
    start, dur = when, None
    if "+" in when:
        start, dur = when.split("+", 1)
        dur = _number(dur, "duration", text, 0.0, 1e6)
        if dur <= 0:
            raise FaultError("--fault %s: the duration must be positive" % text)
    start = _number(start, "start time", text, 0.0, 1e6)
    return Fault(text, kind, args, start, dur)


def parse_faults(items, n_sonars=11):
    return [parse_fault(t, n_sonars) for t in items or ()]


class FaultInjector:
    """Applies a flight's faults at the board's inputs and records when the board flagged each.
    ``fix_offset_e7(north_m, east_m)`` converts a GPS offset into (dlat_e7, dlon_e7)."""

    def __init__(self, faults, fix_offset_e7):
        self.faults = list(faults)
        self._offset = fix_offset_e7
        self._last_rc = None          # the sticks before an RC loss: what a receiver's hold shows
        self._frozen_ranges = None    # the readings when every sonar fell silent

    def any_active(self, kinds, t_s):
        return any(f.kind in kinds and f.active(t_s) for f in self.faults)

    def has_pin_faults(self):
        return any(f.kind in PIN_KINDS for f in self.faults)

    def electrical(self, t_s):
        """The active electrical faults as host/pinboard.py's ``elec`` dict (empty: none)."""
        out = {}
        for f in self.faults:
            if f.kind in PIN_KINDS and f.active(t_s):
                key, value = PIN_KINDS[f.kind]
                out[key] = f.args["pm"] if value is None else value
        return out

    def apply_sensors(self, m, t_s):
        """Rewrite the SENSOR message m (host.sim's, already filled) for the active faults."""
        for f in self.faults:
            if f.active(t_s):
                getattr(self, "_" + f.kind.replace("-", "_"), _nothing)(f, m)
        if m.rc_flags & P.RC_SIGNAL_LOST == 0:
            self._last_rc = list(m.rc_us)

    def _sonar_dead(self, f, m):
        self._set_ranges(m, f.args["sonars"], RANGE_INVALID)

    def _sonar_blind(self, f, m):
        self._set_ranges(m, f.args["sonars"], RANGE_NO_ECHO)

    def _sonar_stuck(self, f, m):
        self._set_ranges(m, [f.args["sonar"]], f.args["cm"])

    @staticmethod
    def _set_ranges(m, idx, value):
        r = list(m.range_cm)
        for i in idx:
            if m.sonar_fresh >> i & 1:     # it fired this step: the fault shows in its reading
                r[i] = value
        m.range_cm = r

    def _sonar_silent(self, f, m):
        if self._frozen_ranges is None:
            self._frozen_ranges = list(m.range_cm)
        m.sonar_fresh = 0
        m.range_cm = list(self._frozen_ranges)

    def _gps_loss(self, f, m):
        m.gps_fix = P.GPS_NO_FIX
        m.gps_sats = 0
        m.gps_vel_valid = 0

    def _gps_jump(self, f, m):
        dlat, dlon = self._offset(f.args["m"], 0.0)
        m.lat_e7 += dlat
        m.lon_e7 += dlon

    def _gps_far(self, f, m):
        d = f.args["km"] * 1000.0 / 2 ** 0.5
        dlat, dlon = self._offset(d, d)
        m.lat_e7 = max(-900000000, min(900000000, m.lat_e7 + dlat))
        m.lon_e7 = (m.lon_e7 + dlon + 1800000000) % 3600000000 - 1800000000

    def _imu_nan(self, f, m):
        m.gyro_raw = [0, 0, 0]
        m.accel_raw = [0, 0, 0]
        m.mag_raw = [0, 0, 0]

    def _imu_saturate(self, f, m):
        sat = [INT16_MAX, -INT16_MAX - 1, INT16_MAX]
        m.gyro_raw = list(sat)
        m.accel_raw = list(sat)
        m.mag_raw = list(sat)

    def _imu_invalid(self, f, m):
        m.imu_flags &= ~(P.IMU_VALID | P.IMU_MAG_VALID)

    def _rc_loss(self, f, m):
        m.rc_flags |= P.RC_SIGNAL_LOST
        if self._last_rc is not None:
            m.rc_us = list(self._last_rc)

    def link_action(self, t_s, rng):
        """'hang' (nothing sent, nothing received), 'duplicate', 'reorder' or 'send'."""
        for f in self.faults:
            if not f.active(t_s):
                continue
            if f.kind == "board-hang":
                return "hang"
            if f.kind == "frames-duplicate" and rng.random() < f.args["rate"]:
                return "duplicate"
            if f.kind == "frames-reorder" and rng.random() < f.args["rate"]:
                return "reorder"
        return "send"

    def observe(self, t_s, flags, status=None, autopilot_failsafe=False):
        """Record, for each active fault not yet flagged, whether this step shows it."""
        for f in self.faults:
            if f.detected_s is not None or t_s < f.start_s:
                continue
            if f.kind == "board-hang":
                hit = autopilot_failsafe and f.active(t_s)
            else:
                hit = bool(flags & f.flag_mask) or (
                    status is not None and any(getattr(status, c, 0) for c in f.counters))
            if hit:
                f.detected_s = t_s

    def active_texts(self, t_s):
        return [f.text for f in self.faults if f.active(t_s)]

    def flagged_at(self, t_s):
        return [f.text for f in self.faults if f.detected_s == t_s]

    def summary(self):
        return [f.as_dict() for f in self.faults]


def _nothing(f, m):
    pass
