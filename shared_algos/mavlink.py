"""A small MAVLink v2 encoder: HEARTBEAT, DISTANCE_SENSOR and OBSTACLE_DISTANCE (docs/mavlink.md).

It lets a board (MicroPython, or the Arduino port mirroring it) feed an autopilot's own avoidance
(ArduPilot proximity, PX4 collision prevention) from a second UART, with no MAVLink library.
Dependency-free and MicroPython-safe: struct, array and math only; one frame buffer made in the
constructor; each ``MavlinkEncoder`` method writes one frame into ``self.buf`` and returns its length.

MAVLink v2 frame (mavlink.io "Serialization"):

    offset  size  field
    0       1     STX = 0xFD
    1       1     payload length (after truncation)
    2       1     incompat_flags: 0, or IFLAG_SIGNED (1) when signing
    3       1     compat_flags = 0
    4       1     sequence (per sender, wraps at 256)
    5       1     system id
    6       1     component id
    7       3     message id, little-endian
    10      n     payload: fields sorted by type size (largest first), extensions last in XML order;
                  trailing zero bytes removed (at least one byte kept)
    10+n    2     CRC-16/MCRF4XX ("X.25") over bytes 1 .. 9+n, then over CRC_EXTRA, little-endian
    12+n    13    signed frames only: link id, timestamp, signature (shared_algos/mavlink_signing.py)

CRC_EXTRA is a per-message checksum of its field layout (common.xml); the constants below are
checked against pymavlink's generated module by tests/test_mavlink_encoder.py.

``MavlinkProximityStreamer`` is what the firmware calls: given the sonar ranges and a time it
returns the frames that are due (HEARTBEAT at 1 Hz, OBSTACLE_DISTANCE at ``rate_hz``, optionally a
DISTANCE_SENSOR per sonar).
"""
import struct

from shared_algos._compat import const

IFLAG_SIGNED = const(0x01)            # incompat_flags bit 0: the frame carries a signature block
SIGNATURE_BLOCK_LEN = const(13)       # link id 1 + timestamp 6 + signature 6 (mavlink_signing)

STX_V2 = const(0xFD)
HEADER_LEN = const(10)
CHECKSUM_LEN = const(2)
MAX_PAYLOAD = const(255)
MAX_FRAME = const(280)        # 10 + 255 + 2 + 13 (signature block)

# Message ids, CRC_EXTRA and untruncated payload lengths (common.xml, extensions included).
MSG_ID_HEARTBEAT = const(0)
MSG_ID_DISTANCE_SENSOR = const(132)
MSG_ID_OBSTACLE_DISTANCE = const(330)
CRC_EXTRA_HEARTBEAT = const(50)
CRC_EXTRA_DISTANCE_SENSOR = const(85)
CRC_EXTRA_OBSTACLE_DISTANCE = const(23)
LEN_HEARTBEAT = const(9)
LEN_DISTANCE_SENSOR = const(39)
LEN_OBSTACLE_DISTANCE = const(167)
CRC_EXTRA = {MSG_ID_HEARTBEAT: CRC_EXTRA_HEARTBEAT,
             MSG_ID_DISTANCE_SENSOR: CRC_EXTRA_DISTANCE_SENSOR,
             MSG_ID_OBSTACLE_DISTANCE: CRC_EXTRA_OBSTACLE_DISTANCE}

# Enums used here (common.xml / minimal.xml)
MAVLINK_VERSION = const(3)                 # HEARTBEAT.mavlink_version
MAV_TYPE_GENERIC = const(0)
MAV_TYPE_QUADROTOR = const(2)
MAV_TYPE_HEXAROTOR = const(13)
MAV_TYPE_ONBOARD_CONTROLLER = const(18)
MAV_AUTOPILOT_GENERIC = const(0)
MAV_AUTOPILOT_INVALID = const(8)           # "not a flight controller"
MAV_STATE_STANDBY = const(3)
MAV_STATE_ACTIVE = const(4)
MAV_STATE_CRITICAL = const(5)
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = const(1)
MAV_MODE_FLAG_SAFETY_ARMED = const(128)
MAV_COMP_ID_AUTOPILOT1 = const(1)
MAV_COMP_ID_OBSTACLE_AVOIDANCE = const(196)
MAV_DISTANCE_SENSOR_ULTRASOUND = const(1)
MAV_SENSOR_ROTATION_NONE = const(0)        # forward; YAW_45 = 1 ... YAW_315 = 7 (45 deg steps, clockwise)
MAV_SENSOR_ROTATION_YAW_315 = const(7)
MAV_SENSOR_ROTATION_CUSTOM = const(100)    # orientation given by DISTANCE_SENSOR.quaternion
MAV_FRAME_GLOBAL = const(0)                # OBSTACLE_DISTANCE default: north aligned
MAV_FRAME_BODY_FRD = const(12)             # vehicle front aligned
UINT16_MAX = const(0xFFFF)
OBSTACLE_BINS = const(72)
COVARIANCE_UNKNOWN = const(255)
OBSTACLE_INCREMENT_DEG = const(5)         # 72 x 5 deg bins; bin i centred i*5 deg right of the nose
_INCREMENT_F_DEG = 5.0                     # sent too: both autopilots prefer it when non-zero
_ANGLE_OFFSET_DEG = 0.0                    # element 0 centred on the nose

_F32 = "<f"

# The boards' TELEM link (docs/mavlink.md section 3): rates and baud of the proximity stream both
# firmware ports send on their second UART; the C++ port's are generated (codegen/mavlink_cpp.py).
TELEM_BAUD = const(115200)        # HEARTBEAT + OBSTACLE_DISTANCE + 11 DISTANCE_SENSOR at 10 Hz: ~6.8 kB/s
TELEM_RATE_HZ = const(10)         # OBSTACLE_DISTANCE and the DISTANCE_SENSORs
TELEM_HEARTBEAT_HZ = const(1)
TELEM_SYSID = const(1)
TELEM_COMPID = const(196)         # MAV_COMP_ID_OBSTACLE_AVOIDANCE


def x25_crc(data, start=0, end=-1, crc=0xFFFF):
    """CRC-16/MCRF4XX (MAVLink's "X.25") of data[start:end]; check value of b'123456789' is 0x6F91."""
    if end < 0:
        end = len(data)
    for i in range(start, end):
        tmp = (data[i] ^ crc) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


def crc_accumulate(byte, crc):
    """One byte into the running X.25 CRC."""
    tmp = (byte ^ crc) & 0xFF
    tmp = (tmp ^ (tmp << 4)) & 0xFF
    return ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF


def _bad(name, v, lo, hi):
    raise ValueError("MAVLink field %s=%r is outside [%d, %d]" % (name, v, lo, hi))


def _uint(name, v, hi):
    if isinstance(v, bool) or not isinstance(v, int) or v < 0 or v > hi:
        _bad(name, v, 0, hi)
    return v


def _put8(buf, o, v):
    buf[o] = v


def _put16(buf, o, v):
    buf[o] = v & 0xFF
    buf[o + 1] = (v >> 8) & 0xFF


def _put32(buf, o, v):
    buf[o] = v & 0xFF
    buf[o + 1] = (v >> 8) & 0xFF
    buf[o + 2] = (v >> 16) & 0xFF
    buf[o + 3] = (v >> 24) & 0xFF


def _putf(buf, o, x, name):
    try:
        struct.pack_into(_F32, buf, o, x)
    except (OverflowError, TypeError, ValueError):
        raise ValueError("MAVLink field %s=%r is not a float32" % (name, x))


class MavlinkEncoder:
    """Encodes MAVLink v2 frames from one (sysid, compid) with its own sequence counter.

    Each message method writes a whole frame into ``self.buf`` (a bytearray of MAX_FRAME bytes,
    made once) and returns its length n; send ``self.mv[:n]`` (or ``bytes(self.buf[:n])``).
    The frame is valid until the next call. Bad field values raise ValueError naming the field.
    ``signing``: a ``mavlink_signing.MavlinkSigning`` to sign every frame with, or None (unsigned).
    """

    def __init__(self, sysid=1, compid=MAV_COMP_ID_OBSTACLE_AVOIDANCE, signing=None):
        if isinstance(sysid, bool) or not isinstance(sysid, int) or sysid < 1 or sysid > 255:
            raise ValueError("MAVLink system id must be 1..255, got %r" % (sysid,))
        if isinstance(compid, bool) or not isinstance(compid, int) or compid < 0 or compid > 255:
            raise ValueError("MAVLink component id must be 0..255, got %r" % (compid,))
        self.sysid = sysid
        self.compid = compid
        self.signing = signing
        self.seq = 0
        self.buf = bytearray(MAX_FRAME)
        self.mv = memoryview(self.buf)
        self.frames = 0

    def _clear(self, n):
        b = self.buf
        for i in range(HEADER_LEN, HEADER_LEN + n):
            b[i] = 0

    def _finish(self, msgid, full_len, crc_extra):
        """Header, payload truncation and checksum for the payload at buf[10:10+full_len]."""
        b = self.buf
        n = full_len
        while n > 1 and b[HEADER_LEN + n - 1] == 0:   # v2: trailing zeros are not sent
            n -= 1
        b[0] = STX_V2
        b[1] = n
        b[2] = 0 if self.signing is None else IFLAG_SIGNED
        b[3] = 0
        b[4] = self.seq
        b[5] = self.sysid
        b[6] = self.compid
        b[7] = msgid & 0xFF
        b[8] = (msgid >> 8) & 0xFF
        b[9] = (msgid >> 16) & 0xFF
        crc = x25_crc(b, 1, HEADER_LEN + n)
        crc = crc_accumulate(crc_extra, crc)
        b[HEADER_LEN + n] = crc & 0xFF
        b[HEADER_LEN + n + 1] = crc >> 8
        self.seq = (self.seq + 1) & 0xFF
        self.frames += 1
        if self.signing is None:
            return HEADER_LEN + n + CHECKSUM_LEN
        return self.signing.sign(b, HEADER_LEN + n + CHECKSUM_LEN)

    def frame(self, n):
        """A copy of the last frame (bytes) of length n, for hosts and tests."""
        return bytes(self.buf[:n])

    def heartbeat(self, mav_type=MAV_TYPE_ONBOARD_CONTROLLER, autopilot=MAV_AUTOPILOT_INVALID,
                  base_mode=0, custom_mode=0, system_status=MAV_STATE_ACTIVE,
                  mavlink_version=MAVLINK_VERSION):
        """HEARTBEAT (#0). Wire order: custom_mode u32, type, autopilot, base_mode,
        system_status, mavlink_version (u8)."""
        b = self.buf
        o = HEADER_LEN
        _put32(b, o, _uint("custom_mode", custom_mode, 0xFFFFFFFF))
        _put8(b, o + 4, _uint("type", mav_type, 255))
        _put8(b, o + 5, _uint("autopilot", autopilot, 255))
        _put8(b, o + 6, _uint("base_mode", base_mode, 255))
        _put8(b, o + 7, _uint("system_status", system_status, 255))
        _put8(b, o + 8, _uint("mavlink_version", mavlink_version, 255))
        return self._finish(MSG_ID_HEARTBEAT, LEN_HEARTBEAT, CRC_EXTRA_HEARTBEAT)

    def distance_sensor(self, time_boot_ms, min_distance_cm, max_distance_cm, current_distance_cm,
                        sensor_type=MAV_DISTANCE_SENSOR_ULTRASOUND, sensor_id=0,
                        orientation=MAV_SENSOR_ROTATION_NONE, covariance=COVARIANCE_UNKNOWN,
                        horizontal_fov_rad=0.0, vertical_fov_rad=0.0, quaternion=None,
                        signal_quality=0):
        """DISTANCE_SENSOR (#132). Wire order: time_boot_ms u32; min, max, current u16 (cm);
        type, id, orientation, covariance u8; extensions: horizontal_fov, vertical_fov f32 (rad),
        quaternion f32[4] (w, x, y, z; for MAV_SENSOR_ROTATION_CUSTOM, else zeros), signal_quality u8."""
        b = self.buf
        o = HEADER_LEN
        _put32(b, o, _uint("time_boot_ms", time_boot_ms, 0xFFFFFFFF))
        _put16(b, o + 4, _uint("min_distance", min_distance_cm, 0xFFFF))
        _put16(b, o + 6, _uint("max_distance", max_distance_cm, 0xFFFF))
        _put16(b, o + 8, _uint("current_distance", current_distance_cm, 0xFFFF))
        _put8(b, o + 10, _uint("type", sensor_type, 255))
        _put8(b, o + 11, _uint("id", sensor_id, 255))
        _put8(b, o + 12, _uint("orientation", orientation, 255))
        _put8(b, o + 13, _uint("covariance", covariance, 255))
        _putf(b, o + 14, horizontal_fov_rad, "horizontal_fov")
        _putf(b, o + 18, vertical_fov_rad, "vertical_fov")
        if quaternion is None:
            for i in range(16):
                b[o + 22 + i] = 0
        else:
            if len(quaternion) != 4:
                raise ValueError("MAVLink field quaternion needs 4 values (w, x, y, z), got %d" % len(quaternion))
            for i in range(4):
                _putf(b, o + 22 + 4 * i, quaternion[i], "quaternion")
        _put8(b, o + 38, _uint("signal_quality", signal_quality, 255))
        return self._finish(MSG_ID_DISTANCE_SENSOR, LEN_DISTANCE_SENSOR, CRC_EXTRA_DISTANCE_SENSOR)

    def obstacle_distance(self, time_usec, distances_cm, min_distance_cm, max_distance_cm,
                          sensor_type=MAV_DISTANCE_SENSOR_ULTRASOUND, increment_deg=5,
                          increment_f_deg=0.0, angle_offset_deg=0.0, frame=MAV_FRAME_BODY_FRD):
        """OBSTACLE_DISTANCE (#330). Wire order: time_usec u64; distances u16[72] (cm);
        min_distance, max_distance u16 (cm); sensor_type, increment u8 (deg); extensions:
        increment_f f32 (deg, used instead of increment when non-zero), angle_offset f32 (deg,
        clockwise, of element 0's centre), frame u8 (MAV_FRAME_*).
        ``distances_cm``: 72 values (any sequence); UINT16_MAX unknown, max_distance+1 free."""
        b = self.buf
        o = HEADER_LEN
        if isinstance(time_usec, bool) or not isinstance(time_usec, int) or time_usec < 0 \
                or (time_usec >> 32) > 0xFFFFFFFF:
            raise ValueError("MAVLink field time_usec=%r is outside [0, 2**64-1]" % (time_usec,))
        _put32(b, o, time_usec & 0xFFFFFFFF)
        _put32(b, o + 4, time_usec >> 32)
        if len(distances_cm) != OBSTACLE_BINS:
            raise ValueError("MAVLink field distances needs %d values, got %d" % (OBSTACLE_BINS, len(distances_cm)))
        p = o + 8
        for i in range(OBSTACLE_BINS):
            d = distances_cm[i]
            if isinstance(d, bool) or not isinstance(d, int) or d < 0 or d > 0xFFFF:
                _bad("distances[%d]" % i, d, 0, 0xFFFF)
            b[p] = d & 0xFF
            b[p + 1] = d >> 8
            p += 2
        _put16(b, o + 152, _uint("min_distance", min_distance_cm, 0xFFFF))
        _put16(b, o + 154, _uint("max_distance", max_distance_cm, 0xFFFF))
        _put8(b, o + 156, _uint("sensor_type", sensor_type, 255))
        _put8(b, o + 157, _uint("increment", increment_deg, 255))
        _putf(b, o + 158, increment_f_deg, "increment_f")
        _putf(b, o + 162, angle_offset_deg, "angle_offset")
        _put8(b, o + 166, _uint("frame", frame, 255))
        return self._finish(MSG_ID_OBSTACLE_DISTANCE, LEN_OBSTACLE_DISTANCE, CRC_EXTRA_OBSTACLE_DISTANCE)


def check_frame(frame_bytes):
    """Verify a MAVLink v2 frame of one of this module's messages: returns (msgid, seq, sysid,
    compid, payload bytes) or raises ValueError naming what is wrong. For tests and tools.
    A signed frame's length includes its signature block; the signature itself is checked by
    ``mavlink_signing.SignatureChecker``, not here."""
    n = len(frame_bytes)
    if n < HEADER_LEN + 1 + CHECKSUM_LEN or frame_bytes[0] != STX_V2:
        raise ValueError("not a MAVLink v2 frame")
    plen = frame_bytes[1]
    sig = SIGNATURE_BLOCK_LEN if frame_bytes[2] & IFLAG_SIGNED else 0
    if n != HEADER_LEN + plen + CHECKSUM_LEN + sig:
        raise ValueError("MAVLink frame length %d does not match its payload length %d" % (n, plen))
    msgid = frame_bytes[7] | (frame_bytes[8] << 8) | (frame_bytes[9] << 16)
    if msgid not in CRC_EXTRA:
        raise ValueError("MAVLink message id %d is not one this encoder knows" % msgid)
    crc = crc_accumulate(CRC_EXTRA[msgid], x25_crc(frame_bytes, 1, HEADER_LEN + plen))
    got = frame_bytes[HEADER_LEN + plen] | (frame_bytes[HEADER_LEN + plen + 1] << 8)
    if crc != got:
        raise ValueError("MAVLink CRC mismatch: computed 0x%04x, frame has 0x%04x" % (crc, got))
    return (msgid, frame_bytes[4], frame_bytes[5], frame_bytes[6],
            bytes(frame_bytes[HEADER_LEN:HEADER_LEN + plen]))


class MavlinkProximityStreamer:
    """The firmware's second-UART option: sonar ranges in, the MAVLink bytes that are due out.

        s = MavlinkProximityStreamer(sysid=1, compid=196, rate_hz=10)
        data = s.poll(ranges_cm, now_us)      # each loop
        if data: uart2.write(data)

    ``poll`` returns a memoryview into one buffer made here (valid until the next call), or an
    empty one when nothing is due. It holds HEARTBEAT when 1 s has passed since the last one
    (type MAV_TYPE_ONBOARD_CONTROLLER, autopilot MAV_AUTOPILOT_INVALID) and OBSTACLE_DISTANCE when
    1/rate_hz has passed (72 x 5 deg, MAV_FRAME_BODY_FRD, angle_offset 0: see obstacle_distance.py).
    With ``distance_sensors=True`` each OBSTACLE_DISTANCE is followed by one DISTANCE_SENSOR per
    sonar with a reading (id = sonar index, orientation from ``obstacle_distance.sensor_orientation``).

    ``now_us``: the board's microsecond clock. A backwards step (a ticks_us wrap) sends at once
    and restarts the schedule. ``rate_hz``: 1..50 (ArduPilot drops a face after 500 ms without
    MAVLink data, PX4 a bin after 500 ms, so keep it at 3 Hz or more).

    ``signing``: a ``mavlink_signing.MavlinkSigning`` (its timestamp = the time of the first poll)
    to sign every frame; its timestamp then follows ``now_us`` (and +1 per frame), never going back.
    """

    def __init__(self, sysid=1, compid=MAV_COMP_ID_OBSTACLE_AVOIDANCE, rate_hz=10, converter=None,
                 distance_sensors=False, heartbeat_hz=1, signing=None):
        if isinstance(rate_hz, bool) or not isinstance(rate_hz, (int, float)) or not (1 <= rate_hz <= 50):
            raise ValueError("MAVLink proximity rate_hz must be within 1..50 Hz, got %r" % (rate_hz,))
        if isinstance(heartbeat_hz, bool) or not isinstance(heartbeat_hz, (int, float)) \
                or not (0 < heartbeat_hz <= 10):
            raise ValueError("MAVLink heartbeat_hz must be within (0, 10] Hz, got %r" % (heartbeat_hz,))
        if converter is None:
            from shared_algos.obstacle_distance import SonarBins
            converter = SonarBins()
        self.enc = MavlinkEncoder(sysid, compid, signing)
        self.signing = signing
        self._sign_clock = signing.timestamp if signing is not None else 0   # 10 us units
        self._sign_rem_us = 0
        self.conv = converter
        self.period_us = int(1000000 // rate_hz)
        self.hb_period_us = int(1000000 // heartbeat_hz)
        self.distance_sensors = bool(distance_sensors)
        count = 1 + (converter.count if self.distance_sensors else 0)
        sig = SIGNATURE_BLOCK_LEN if signing is not None else 0
        self.out = bytearray(HEADER_LEN + LEN_HEARTBEAT + CHECKSUM_LEN + sig
                             + count * (HEADER_LEN + LEN_OBSTACLE_DISTANCE + CHECKSUM_LEN + sig))
        self.out_mv = memoryview(self.out)
        self._next_us = 0
        self._next_hb_us = 0
        self._started = False
        self._last_us = 0
        self.sent_obstacle = 0
        self.sent_heartbeat = 0
        self.sent_distance = 0

    def _append(self, n, at):
        self.out[at:at + n] = self.enc.mv[:n]
        return at + n

    def _advance_signing(self, now_us):
        """The signing clock follows now_us (a backwards step adds nothing)."""
        if self._started and now_us > self._last_us:
            us = now_us - self._last_us + self._sign_rem_us
            self._sign_clock += us // 10
            self._sign_rem_us = us % 10
            self.signing.advance_to(self._sign_clock)

    def poll(self, ranges_cm, now_us):
        """The bytes due at ``now_us`` (memoryview, possibly empty)."""
        if self.signing is not None:
            self._advance_signing(now_us)
        if not self._started or now_us < self._last_us:
            self._started = True
            self._next_us = now_us
            self._next_hb_us = now_us
        self._last_us = now_us
        at = 0
        enc = self.enc
        if now_us >= self._next_hb_us:
            self._next_hb_us += self.hb_period_us
            if now_us >= self._next_hb_us:
                self._next_hb_us = now_us + self.hb_period_us
            at = self._append(enc.heartbeat(), at)
            self.sent_heartbeat += 1
        if now_us >= self._next_us:
            self._next_us += self.period_us
            if now_us >= self._next_us:
                self._next_us = now_us + self.period_us
            conv = self.conv
            d = conv.convert(ranges_cm)
            at = self._append(enc.obstacle_distance(
                now_us, d, conv.min_distance_cm, conv.max_distance_cm, MAV_DISTANCE_SENSOR_ULTRASOUND,
                OBSTACLE_INCREMENT_DEG, _INCREMENT_F_DEG, _ANGLE_OFFSET_DEG, MAV_FRAME_BODY_FRD), at)
            self.sent_obstacle += 1
            if self.distance_sensors:
                ms = (now_us // 1000) & 0xFFFFFFFF
                for i in range(conv.count):
                    cur = conv.distance_sensor_cm(i, ranges_cm[i])
                    if cur < 0:
                        continue   # no reading: say nothing, the autopilot times the sonar out
                    at = self._append(enc.distance_sensor(
                        ms, conv.min_cm[i], conv.max_cm[i], cur, MAV_DISTANCE_SENSOR_ULTRASOUND, i,
                        conv.orientation[i], COVARIANCE_UNKNOWN, conv.hfov_rad[i], conv.hfov_rad[i],
                        conv.quaternion[i] if conv.orientation[i] == MAV_SENSOR_ROTATION_CUSTOM else None,
                        0), at)
                    self.sent_distance += 1
        return self.out_mv[:at]
