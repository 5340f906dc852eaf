"""The serial protocol between the host and any board (docs/protocol.md).

One framing for every link (pty, USB CDC, UART, simavr):

    offset  size  field
    0       1     SYNC1 = 0xA5
    1       1     SYNC2 = 0x5A
    2       1     version (PROTOCOL_VERSION)
    3       1     message type
    4       2     payload length, little-endian (exact per type, at most MAX_PAYLOAD)
    6       1     sequence number (per sender, +1 per frame, wraps at 256)
    7       n     payload (little-endian integers, fields below)
    7+n     2     CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over bytes 2 .. 6+n, little-endian

Every field is an integer in a named unit. The message tables below (``MESSAGES``) are the single
source of truth: the encoder/decoder here is built from them, docs/protocol.md and the C++ header
of the Arduino port are generated from them (tools/gen_protocol_cpp.py, codegen/protocol_cpp.py), and tests check both.

The ``Decoder`` is streaming: bytes go in with ``feed``, whole frames come out of ``poll``. Its
buffer is bounded. After garbage it resynchronises on the next SYNC1 SYNC2 pair; after a bad frame
it skips one byte and rescans, so a good frame hiding behind a false header is not lost. A good
frame's last byte, when it is SYNC1, is rescanned too: a frame cut short by that byte takes the
next frame's SYNC1 in its place, and when its own CRC byte was SYNC1 (1 in 256) it passes intact,
so the next frame must still be found. Every rejected frame is counted by reason. Sequence numbers
are counted into frames missing, frames repeated and frames that arrived late (``_count_seq``).
"""
import struct
from array import array

from shared_algos._compat import const

# mypy reads TYPE_CHECKING as true (make check-firmware-api); on a board the block never runs.
TYPE_CHECKING = False

SYNC1 = const(0xA5)
SYNC2 = const(0x5A)
PROTOCOL_VERSION = const(2)
HEADER_LEN = const(7)
CRC_LEN = const(2)
OVERHEAD = const(9)
# the decoder remembers which of the last SEQ_WINDOW sequence numbers it received (one bit each,
# a small int on every runtime): a frame up to SEQ_WINDOW - 1 numbers late fills its gap
SEQ_WINDOW = const(16)
SEQ_WINDOW_MASK = const(0xFFFF)

# Message types: host -> board
MSG_PING = const(0x01)
MSG_SENSOR = const(0x10)
MSG_REQUEST = const(0x30)
MSG_RESET = const(0x31)
MSG_FENCE = const(0x32)
MSG_GOAL = const(0x33)
# board -> host
MSG_HELLO = const(0x02)
MSG_COMMAND = const(0x20)
MSG_TIMING = const(0x21)
MSG_STATUS = const(0x22)
MSG_ERROR = const(0x23)
MSG_GRID = const(0x24)
MSG_FENCE_STATE = const(0x25)
MSG_GOAL_STATE = const(0x26)

# REQUEST.what
REQ_HELLO = const(1)
REQ_STATUS = const(2)
REQ_GRID = const(3)
REQ_TIMING = const(4)
REQ_FENCE = const(5)
REQ_GOAL = const(6)

# SENSOR.imu_flags bits
IMU_GYRO_FS_MASK = const(0x03)   # bits 0-1: MPU-9250 gyro full-scale code (250/500/1000/2000 dps)
IMU_ACCEL_FS_SHIFT = const(2)    # bits 2-3: accel full-scale code (2/4/8/16 g)
IMU_ACCEL_FS_MASK = const(0x0C)
IMU_VALID = const(0x10)          # gyro+accel sample present
IMU_MAG_VALID = const(0x20)      # magnetometer sample present

# SENSOR.gps_fix values
GPS_NO_FIX = const(0)
GPS_FIX_2D = const(2)
GPS_FIX_3D = const(3)

# SENSOR.rc_flags bits
RC_SIGNAL_LOST = const(0x01)

# COMMAND.mode: MODE_* (defined once in shared_algos.modes)
from shared_algos.modes import (MODE_PASSTHROUGH, MODE_STEER, MODE_HOVER, MODE_FAILSAFE,  # noqa: E402,F401
                                MODE_NAMES)

DIRECTION_NONE = const(0xFFFF)  # COMMAND.direction_cdeg when hovering / passing through
SECTOR_NONE = const(0xFF)

# COMMAND.flags (diagnostic bits)
FLAG_SENSOR_STALE = const(0x0001)    # watchdog: no fresh SENSOR frame -> hover
FLAG_AHRS_DEGENERATE = const(0x0002)  # AHRS rejected the sample (NaN, zero accel)
FLAG_MAG_REJECTED = const(0x0004)     # running 6-axis
FLAG_NO_IMU = const(0x0008)
FLAG_NO_GPS = const(0x0010)           # no fix: map held, position frozen
FLAG_GPS_REJECTED = const(0x0020)     # implausible jump
FLAG_SONAR_INVALID = const(0x0040)    # some range outside its sensor's limits this step
FLAG_SONAR_DEAD = const(0x0080)       # some sonar flagged dead (stuck / never echoes)
FLAG_RC_LOST = const(0x0100)
FLAG_RC_OUT_OF_CAL = const(0x0200)    # some pilot PWM outside calibration (clamped)
FLAG_AVOID_OFF = const(0x0400)        # avoidance switch off: pilot pass-through
FLAG_BLOCKED = const(0x0800)          # the way ahead is blocked (VFH)
FLAG_NO_DATA_AHEAD = const(0x1000)    # no sonar ahead fresh for sonar_stale_us: hover
FLAG_IMU_SATURATED = const(0x2000)    # a gyro or accel count at its int16 limit: attitude held
FLAG_CLOCK_FAULT = const(0x4000)      # a SENSOR t_us backwards or repeated: clock held, no step
FLAG_STEP_FAILED = const(0x8000)      # the pipeline step raised: hover (ERROR step_failed)
FLAG_NAMES = ("sensor_stale", "ahrs_degenerate", "mag_rejected", "no_imu", "no_gps",
              "gps_rejected", "sonar_invalid", "sonar_dead", "rc_lost", "rc_out_of_cal",
              "avoid_off", "blocked", "no_data_ahead", "imu_saturated", "clock_fault",
              "step_failed")

# TIMING.unit
TIMING_US = const(0)
TIMING_CYCLES = const(1)
TIMING_STAGES = ("ahrs", "local_grid", "global_grid", "vfh", "strategy", "full_step")

# ERROR.code
ERR_BAD_CRC = const(1)
ERR_BAD_VERSION = const(2)
ERR_UNKNOWN_TYPE = const(3)
ERR_BAD_LENGTH = const(4)
ERR_OVERFLOW = const(5)
ERR_BAD_PAYLOAD = const(6)   # well-formed frame whose contents make no sense (e.g. a bad REQUEST)
ERR_STEP_FAILED = const(7)   # the pipeline step raised on a SENSOR frame (detail: MSG_SENSOR)
ERR_GOAL_RANGE = const(8)     # a GOAL the board cannot represent (detail: MSG_GOAL): no goal then
ERR_GOAL_AT_VEHICLE = const(9)  # a GOAL whose circle holds the vehicle's own position: no goal then
ERR_GOAL_NO_HOME = const(10)  # a GOAL before the board's first GPS fix (no home to place it from)
ERR_NAMES = ("", "bad_crc", "bad_version", "unknown_type", "bad_length", "overflow", "bad_payload",
             "step_failed", "goal_out_of_range", "goal_at_vehicle", "goal_no_home")

# GOAL_STATE.status: what the planner makes of the goal (COMMAND's 16 flags are all taken, so the
# goal's state is its own message, sent on every change and on REQ_GOAL)
GOAL_NONE = const(0)          # no goal: the VFH's target is the pilot's intent
GOAL_ACTIVE = const(1)        # the planner's path leads the VFH's target
GOAL_UNREACHABLE = const(2)   # no path within the board's grid: the pilot's intent leads, flagged
GOAL_REACHED = const(3)       # the vehicle is inside the goal's circle: the pilot's intent leads
GOAL_RADIUS_MAX_CM = const(10000)   # GOAL.radius_cm at most (100 m)

# HELLO.board_kind
BOARD_PYTHON = const(1)       # shared_algos endpoint on CPython (virtual board / in-process)
BOARD_MICROPYTHON = const(2)
BOARD_AVR = const(3)
BOARD_AVR_LITERAL = const(4)

GRID_SIZE_MAX = const(48)
SONARS = const(11)
RC_CHANNELS = const(8)
OUT_CHANNELS = const(4)

# Field tables: (name, struct code, count, unit and meaning). Order is wire order.
PING_FIELDS = (
    ("token", "I", 1, "echoed in HELLO"),
)
HELLO_FIELDS = (
    ("token", "I", 1, "echo of PING.token (0 if unsolicited)"),
    ("protocol_version", "B", 1, "PROTOCOL_VERSION of the board"),
    ("board_kind", "B", 1, "BOARD_* constant"),
    ("firmware_version", "H", 1, "major*256 + minor"),
    ("params_crc", "H", 1, "CRC-16 of the board's parameter table (shared_algos.params.table_crc)"),
    ("sonar_count", "B", 1, "sonars in the layout"),
    ("grid_size", "B", 1, "global grid cells per side"),
)
SENSOR_FIELDS = (
    ("t_us", "I", 1, "sample time, us (wraps at 2**32)"),
    ("range_cm", "H", SONARS, "A0..A10, cm; 0 = no echo, 65535 = no reading"),
    ("sonar_fresh", "H", 1, "bit i set: sonar i fired since the previous SENSOR frame"),
    ("gyro_raw", "h", 3, "MPU-9250 gyro, raw counts, chip frame"),
    ("accel_raw", "h", 3, "MPU-9250 accel, raw counts, chip frame"),
    ("mag_raw", "h", 3, "AK8963 mag, raw counts (sensitivity-adjusted), AK8963 frame"),
    ("imu_flags", "B", 1, "IMU_* bits: full-scale codes and validity"),
    ("lat_e7", "i", 1, "GPS latitude, 1e-7 deg"),
    ("lon_e7", "i", 1, "GPS longitude, 1e-7 deg"),
    ("gps_fix", "B", 1, "GPS_NO_FIX / GPS_FIX_2D / GPS_FIX_3D"),
    ("gps_sats", "B", 1, "satellites used"),
    ("gps_seq", "B", 1, "+1 for every new fix (wraps)"),
    ("gps_vel_valid", "B", 1, "1: gps_speed_cm_s and gps_course_cdeg hold this fix's velocity; 0: none"),
    ("gps_speed_cm_s", "H", 1, "GPS ground speed, cm/s (NMEA RMC speed, UBX NAV-VELNED, MAVLink GPS_RAW_INT.vel)"),
    ("gps_course_cdeg", "H", 1, "GPS course over ground, cdeg clockwise from true north, 0..35999"),
    ("rc_us", "H", RC_CHANNELS, "RC in ch1..ch8, us (0 = channel absent)"),
    ("rc_flags", "B", 1, "RC_* bits"),
)
COMMAND_FIELDS = (
    ("t_us", "I", 1, "t_us of the SENSOR frame this answers"),
    ("out_us", "H", OUT_CHANNELS, "PWM out ch1..ch4 (throttle, roll, pitch, yaw), us"),
    ("mode", "B", 1, "MODE_* constant"),
    ("direction_cdeg", "H", 1, "chosen direction, cdeg clockwise from north; 65535 = none"),
    ("sector", "B", 1, "chosen VFH sector; 255 = none"),
    ("flags", "H", 1, "FLAG_* diagnostic bits"),
    ("roll_cdeg", "h", 1, "AHRS roll, cdeg"),
    ("pitch_cdeg", "h", 1, "AHRS pitch, cdeg"),
    ("yaw_cdeg", "H", 1, "AHRS yaw, cdeg clockwise from north, 0..35999"),
    ("x_cm", "i", 1, "dead-reckoned north from home, cm"),
    ("y_cm", "i", 1, "dead-reckoned east from home, cm"),
    ("sonar_dead", "H", 1, "bit i set: sonar i flagged dead"),
)
TIMING_FIELDS = (
    ("loops", "I", 1, "pipeline steps since start"),
    ("unit", "B", 1, "TIMING_US or TIMING_CYCLES"),
    ("stage", "I", 6, "last step: ahrs, local_grid, global_grid, vfh, strategy, full_step"),
)
STATUS_FIELDS = (
    ("frames_ok", "I", 1, "good frames received"),
    ("bad_crc", "H", 1, "frames rejected: CRC mismatch"),
    ("bad_version", "H", 1, "frames rejected: wrong protocol version"),
    ("unknown_type", "H", 1, "frames rejected: unknown message type"),
    ("bad_length", "H", 1, "frames rejected: length not valid for the type"),
    ("overflow", "H", 1, "bytes dropped because the receive buffer was full"),
    ("garbage", "I", 1, "bytes skipped while hunting for SYNC"),
    ("seq_gaps", "H", 1, "frames missing by sequence number"),
    ("bad_payload", "H", 1, "well-formed frames with impossible contents"),
    ("watchdog_trips", "H", 1, "times the sensor watchdog forced a hover"),
    ("seq_duplicates", "H", 1, "frames whose sequence number was received already"),
    ("seq_reordered", "H", 1, "frames that came late and filled a gap"),
)
ERROR_FIELDS = (
    ("code", "B", 1, "ERR_* constant"),
    ("detail", "H", 1, "message type or byte concerned, when known"),
    ("count", "H", 1, "total errors of this code so far"),
)
GRID_FIELDS = (
    ("origin_n", "h", 1, "world cell index (north) of grid row 0"),
    ("origin_e", "h", 1, "world cell index (east) of grid col 0"),
    ("size", "B", 1, "cells per side"),
    ("cell_cm", "H", 1, "cell side, cm"),
    ("cert_nibbles", "B", GRID_SIZE_MAX * GRID_SIZE_MAX // 2,
     "certainty, 4 bits per cell, row-major, low nibble first (values above 15 saturate)"),
)
REQUEST_FIELDS = (
    ("what", "B", 1, "REQ_* constant"),
)
RESET_FIELDS = (
    ("what", "B", 1, "1 = clear the map and home, 2 = full restart of the pipeline"),
)
FENCE_FIELDS = (
    ("enabled", "B", 1, "1 = fence on, 0 = off (shared_algos.fence)"),
    ("margin_cm", "H", 1, "the painted wall stands this far inside the box, cm"),
    ("north_min_cm", "i", 1, "box south edge, north from home, cm"),
    ("north_max_cm", "i", 1, "box north edge, north from home, cm"),
    ("east_min_cm", "i", 1, "box west edge, east from home, cm"),
    ("east_max_cm", "i", 1, "box east edge, east from home, cm"),
)

GOAL_FIELDS = (
    ("lat_e7", "i", 1, "goal latitude, 1e-7 deg"),
    ("lon_e7", "i", 1, "goal longitude, 1e-7 deg"),
    ("radius_cm", "H", 1, "goal radius, cm; 0 = clear"),
)
GOAL_STATE_FIELDS = (
    ("status", "B", 1, "GOAL_* constant"),
    ("lat_e7", "i", 1, "goal in force, 1e-7 deg"),
    ("lon_e7", "i", 1, "goal in force, 1e-7 deg"),
    ("radius_cm", "H", 1, "its radius, cm"),
    ("north_cm", "i", 1, "goal north of home, cm"),
    ("east_cm", "i", 1, "goal east of home, cm"),
)

# type -> (name, fields, direction)
MESSAGES = {
    MSG_PING: ("PING", PING_FIELDS, "host->board"),
    MSG_HELLO: ("HELLO", HELLO_FIELDS, "board->host"),
    MSG_SENSOR: ("SENSOR", SENSOR_FIELDS, "host->board"),
    MSG_COMMAND: ("COMMAND", COMMAND_FIELDS, "board->host"),
    MSG_TIMING: ("TIMING", TIMING_FIELDS, "board->host"),
    MSG_STATUS: ("STATUS", STATUS_FIELDS, "board->host"),
    MSG_ERROR: ("ERROR", ERROR_FIELDS, "board->host"),
    MSG_GRID: ("GRID", GRID_FIELDS, "board->host"),
    MSG_REQUEST: ("REQUEST", REQUEST_FIELDS, "host->board"),
    MSG_RESET: ("RESET", RESET_FIELDS, "host->board"),
    MSG_FENCE: ("FENCE", FENCE_FIELDS, "host->board"),
    MSG_FENCE_STATE: ("FENCE_STATE", FENCE_FIELDS, "board->host"),
    MSG_GOAL: ("GOAL", GOAL_FIELDS, "host->board"),
    MSG_GOAL_STATE: ("GOAL_STATE", GOAL_STATE_FIELDS, "board->host"),
}


def _fmt(fields):
    f = "<"
    for _name, code, count, _doc in fields:
        f += (str(count) if count > 1 else "") + code
    return f


FORMATS = {}
PAYLOAD_LEN = {}
for _t in MESSAGES:
    FORMATS[_t] = _fmt(MESSAGES[_t][1])
    PAYLOAD_LEN[_t] = struct.calcsize(FORMATS[_t])
MAX_PAYLOAD = max([PAYLOAD_LEN[_t] for _t in PAYLOAD_LEN])
MAX_FRAME = MAX_PAYLOAD + OVERHEAD


def _make_crc_table():
    # an array, not a list: 512 bytes of heap instead of 256 object slots (a board's FLIGHT heap)
    t = array("H", bytes(512))
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x1021) if c & 0x8000 else (c << 1)
        t[i] = c & 0xFFFF
    return t


CRC_TABLE = _make_crc_table()


def crc16(data, start=0, end=None, crc=0xFFFF):
    """CRC-16/CCITT-FALSE of data[start:end] (check value of b'123456789' is 0x29B1)."""
    if end is None:
        end = len(data)
    tab = CRC_TABLE
    for i in range(start, end):
        crc = ((crc << 8) & 0xFFFF) ^ tab[((crc >> 8) ^ data[i]) & 0xFF]
    return crc


# The CRC that frame() and Decoder compute: crc16 on the boards. A host may install a faster
# implementation of the same function (host/fast_crc.py: the C CRC of CPython's binascii).
_frame_crc16 = crc16


def use_frame_crc16(fn):
    """Make ``fn`` (crc16's signature, on bytes and bytearrays) the CRC of frame() and Decoder;
    None restores crc16. ValueError, with nothing changed, if it disagrees with crc16 (checked in
    shared_algos.frame_decoder, a host's business: a board never swaps its CRC)."""
    global _frame_crc16
    from shared_algos.frame_decoder import checked_crc16
    _frame_crc16 = checked_crc16(_this(), fn)


class Message:
    """A decoded message: one attribute per field (lists for arrays), plus ``msg_type`` and ``seq``."""

    if TYPE_CHECKING:
        def __getattr__(self, name):
            """One attribute per field of MESSAGES, set in __init__: the type checker cannot list them."""

        def __setattr__(self, name, value):
            pass

    def __init__(self, msg_type, **values):
        if msg_type not in MESSAGES:
            raise ValueError("unknown message type 0x%02x" % msg_type)
        self.msg_type = msg_type
        self.seq = 0
        for name, _code, count, _doc in MESSAGES[msg_type][1]:
            setattr(self, name, [0] * count if count > 1 else 0)
        for k in values:
            self.set(k, values[k])

    def set(self, name, value):
        for fname, _code, count, _doc in MESSAGES[self.msg_type][1]:
            if fname == name:
                setattr(self, name, value)
                return
        raise ValueError("message %s has no field '%s'" % (MESSAGES[self.msg_type][0], name))

    @property
    def name(self):
        return MESSAGES[self.msg_type][0]

    def as_dict(self):
        d = {"type": self.name, "seq": self.seq}
        for fname, _code, count, _doc in MESSAGES[self.msg_type][1]:
            v = getattr(self, fname)
            d[fname] = list(v) if count > 1 else v
        return d

    def __repr__(self):
        return "Message(%r)" % (self.as_dict(),)


def pack_payload(msg):
    """Message -> payload bytes. Raises ValueError naming the field when a value does not fit."""
    args = []
    for name, code, count, _doc in MESSAGES[msg.msg_type][1]:
        v = getattr(msg, name)
        if count > 1:
            if len(v) != count:
                raise ValueError("%s.%s needs %d values, got %d" % (msg.name, name, count, len(v)))
            for x in v:
                args.append(x)
        else:
            args.append(v)
    try:
        return struct.pack(FORMATS[msg.msg_type], *args)
    except (struct.error, OverflowError, TypeError) as e:
        raise ValueError("%s: a field is out of range for its wire type (%s)" % (msg.name, e))


def unpack_payload(msg_type, payload, into=None):
    """payload bytes -> Message (reusing ``into`` when given). Length must be exact."""
    if msg_type not in MESSAGES:
        raise ValueError("unknown message type 0x%02x" % msg_type)
    if len(payload) != PAYLOAD_LEN[msg_type]:
        raise ValueError("%s payload must be %d bytes, got %d"
                         % (MESSAGES[msg_type][0], PAYLOAD_LEN[msg_type], len(payload)))
    vals = struct.unpack(FORMATS[msg_type], payload)
    m = into if into is not None else Message(msg_type)
    i = 0
    for name, _code, count, _doc in MESSAGES[msg_type][1]:
        if count > 1:
            setattr(m, name, list(vals[i:i + count]))
            i += count
        else:
            setattr(m, name, vals[i])
            i += 1
    return m


def frame(msg_type, seq, payload):
    """Wrap a payload into a frame (bytes)."""
    n = len(payload)
    if n > MAX_PAYLOAD:
        raise ValueError("payload of %d bytes exceeds MAX_PAYLOAD=%d" % (n, MAX_PAYLOAD))
    buf = bytearray(HEADER_LEN + n + CRC_LEN)
    buf[0] = SYNC1
    buf[1] = SYNC2
    buf[2] = PROTOCOL_VERSION
    buf[3] = msg_type
    buf[4] = n & 0xFF
    buf[5] = n >> 8
    buf[6] = seq & 0xFF
    buf[HEADER_LEN:HEADER_LEN + n] = payload
    c = _frame_crc16(buf, 2, HEADER_LEN + n)
    buf[HEADER_LEN + n] = c & 0xFF
    buf[HEADER_LEN + n + 1] = c >> 8
    return bytes(buf)


class Encoder:
    """Numbers frames with a per-sender sequence counter."""

    def __init__(self):
        self.seq = 0

    def encode(self, msg):
        out = frame(msg.msg_type, self.seq, pack_payload(msg))
        self.seq = (self.seq + 1) & 0xFF
        return out

    def encode_payload(self, msg_type, payload):
        out = frame(msg_type, self.seq, payload)
        self.seq = (self.seq + 1) & 0xFF
        return out


def Decoder(accept=None, buffer_len=0):  # noqa: N802 - a class's name: it makes one
    """The streaming frame decoder (shared_algos.frame_decoder.Decoder: bounded buffer, per-reason
    reject counters), loaded on first use, so a board that only sends frames (FLIGHT) keeps its
    code out of the heap."""
    from shared_algos.frame_decoder import Decoder as _Decoder
    return _Decoder(_this(), accept, buffer_len)


def decode_all(data, accept=None):
    """Decode every good frame in ``data`` (a convenience for tests and tools): list of Messages."""
    from shared_algos.frame_decoder import decode_all as _decode_all
    return _decode_all(_this(), data, accept)


def _this():
    import sys
    return sys.modules[__name__]


def pack_grid_nibbles(cert, size, out):
    """Pack certainties (values 0..255, saturated at 15) into ``out`` (len >= size*size/2)."""
    n = size * size
    for i in range(0, n, 2):
        a = cert[i]
        b = cert[i + 1] if i + 1 < n else 0
        if a > 15:
            a = 15
        if b > 15:
            b = 15
        out[i >> 1] = a | (b << 4)
    for j in range((n + 1) >> 1, len(out)):
        out[j] = 0


def unpack_grid_nibbles(nibbles, size):
    """Inverse of pack_grid_nibbles: list of size*size certainties."""
    out = []
    for i in range(size * size):
        b = nibbles[i >> 1]
        out.append((b >> 4) if i & 1 else (b & 0x0F))
    return out
