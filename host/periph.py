"""Peripheral models at the pins: what the board's sensors put on its wires, in microseconds.

Dependency-free (shared_algos only) and MicroPython-safe: the same file runs on the host and
inside the MicroPython VM, where ``host/pinboard.py`` wires these models to the ``machine`` shim
in virtual time (the ``micropython-flight`` target). Each model is either a pure function of its
inputs (times in us, integer results) or a register file driven by a write/read sequence, so a
twin in another language can be compared input for input.

| model | function / class | what it gives |
|---|---|---|
| HC-SR04 | ``hcsr04_echo(range_code, trig_fall_us)`` | the echo pulse (rise time, width) for a trigger |
| MB1240 | ``mb1240_pulse(range_code, rx_rise_us)`` | the PW pulse for a commanded reading |
| MPU-9250 | ``Mpu9250Regs`` | register reads after a write/read sequence (WHO_AM_I, full scale, data) |
| AK8963 | ``Ak8963Regs`` | the same (WIA, CNTL1 modes, ASA fuse ROM, DRDY/ST2, HOFL) |
| NEO-6M | ``neo6m_burst(fix, utc_ms)``, ``uart_arrival_us(k, t0_us, baud)`` | RMC + GGA bytes of a fix, and when each byte has arrived |
| PPM | ``ppm_frame(channels_us, t0_us)`` | one frame's edges (time, level) |
| servo | ``servo_width_us(freq_hz, duty_ns)``, ``PwmCapture`` | the widths the firmware sets, in us |

``range_code`` is the wire's sonar encoding (shared_algos.sonar_layout): a range in cm,
``RANGE_NO_ECHO`` (nothing within range) or ``RANGE_INVALID`` (the sensor does not answer: dead,
unplugged). Electrical faults are arguments of the same functions: ``dead``, a ``nack`` or
``stuck`` I2C chip, ``corrupt_bytes`` on a UART, ``drop`` / ``extra_us`` PPM pulses.

Datasheet figures and the assumptions made where a datasheet gives none are beside each constant.
"""
from shared_algos import imu as IMU
from shared_algos.sonar_layout import RANGE_INVALID, RANGE_NO_ECHO

# ------------------------------------------------------------------------------------- HC-SR04

HCSR04_US_PER_CM = 58          # datasheet: range_cm = echo high time / 58
HCSR04_TRIGGER_MIN_US = 10     # datasheet: a trigger pulse of at least 10 us
# The echo rises after the 8 x 40 kHz burst (200 us) and the module's set-up; the datasheet
# gives no figure, common modules measure 0.4-0.5 ms after the trigger's falling edge
HCSR04_ECHO_DELAY_US = 460
# Nothing within range: the echo line stays high until the module gives up, ~38 ms (the
# datasheet's "38 ms if no obstacle", common modules)
HCSR04_NO_ECHO_US = 38000


def hcsr04_echo(range_code, trig_fall_us, trig_width_us=HCSR04_TRIGGER_MIN_US):
    """The echo pulse of one HC-SR04 for a trigger pulse of ``trig_width_us`` that fell at
    ``trig_fall_us``: ``(rise_us, width_us)``, or None when there is no pulse at all (the sonar
    is dead: ``range_code`` RANGE_INVALID, or a trigger shorter than 10 us). A range gives
    58 us per cm; RANGE_NO_ECHO gives the long no-echo pulse."""
    if range_code == RANGE_INVALID or trig_width_us < HCSR04_TRIGGER_MIN_US:
        return None
    rise = trig_fall_us + HCSR04_ECHO_DELAY_US
    if range_code == RANGE_NO_ECHO:
        return rise, HCSR04_NO_ECHO_US
    return rise, range_code * HCSR04_US_PER_CM


# -------------------------------------------------------------------------------------- MB1240

# XL-MaxSonar-EZ (MB1200 series) datasheet: pin 2 (PW) "scale factor of 58 uS per cm". (147 us
# per inch is the LV-MaxSonar's scale, a different family; 58 us/cm = 147.3 us/inch.)
MB1240_US_PER_CM = 58
MB1240_MIN_CM = 20             # readings closer than 20 cm report 20
MB1240_MAX_CM = 765            # no target: the maximum range is reported
MB1240_RX_MIN_US = 20          # datasheet: RX held high > 20 us commands one reading
# The PW pulse of a commanded reading starts after the transmit burst and the ring-down; the
# datasheet's timing diagram places the range cycle at 99 ms and gives no start figure: assumed
MB1240_PW_DELAY_US = 1000


def mb1240_pulse(range_code, rx_rise_us, rx_width_us=MB1240_RX_MIN_US + 10):
    """The PW pulse answering an RX command that rose at ``rx_rise_us`` and lasted
    ``rx_width_us``: ``(rise_us, width_us)``, or None (dead, or an RX pulse of 20 us or less).
    RANGE_NO_ECHO reports the maximum range, 765 cm."""
    if range_code == RANGE_INVALID or rx_width_us <= MB1240_RX_MIN_US:
        return None
    cm = MB1240_MAX_CM if range_code == RANGE_NO_ECHO else range_code
    if cm < MB1240_MIN_CM:
        cm = MB1240_MIN_CM
    if cm > MB1240_MAX_CM:
        cm = MB1240_MAX_CM
    return rx_rise_us + MB1240_PW_DELAY_US, cm * MB1240_US_PER_CM


# ------------------------------------------------------------------------- MPU-9250 + AK8963

MPU_ADDR = 0x68
AK_ADDR = 0x0C
WHO_AM_I_MPU9250 = 0x71
AK_WIA = 0x48
ENODEV = 19        # errno: no chip acknowledged the address (NACK)
ETIMEDOUT = 110    # errno: the bus is held low until the transfer's timeout

_GYRO_CONFIG = 0x1B
_ACCEL_CONFIG = 0x1C
_INT_PIN_CFG = 0x37
_ACCEL_XOUT_H = 0x3B
_PWR_MGMT_1 = 0x6B
_WHO_AM_I = 0x75
_BYPASS_EN = 0x02

_AK_ST1 = 0x02
_AK_HXL = 0x03
_AK_ST2 = 0x09
_AK_CNTL1 = 0x0A
_AK_ASAX = 0x10
_AK_FUSE_ROM = 0x0F
_AK_CONT1 = 0x12   # continuous 8 Hz, 16-bit
_AK_CONT2 = 0x16   # continuous 100 Hz, 16-bit
_AK_HOFL = 0x08
_AK_BIT16 = 0x10


def _s16(v):
    if v > 32767:
        return 32767
    if v < -32768:
        return -32768
    return v


def rescale_counts(counts, lsb_from, lsb_to):
    """Raw counts at one sensitivity (LSB per unit) -> the same quantity at another, rounded
    half away from zero and saturated to int16 (a chip at a smaller full scale clips)."""
    out = []
    for c in counts:
        v = c * lsb_to / lsb_from
        out.append(_s16(int(v + 0.5) if v >= 0 else -int(-v + 0.5)))
    return out


class _Chip:
    """Bus faults common to both chips: ``nack`` (no acknowledge: OSError(ENODEV)) and
    ``stuck`` (SDA held low: OSError(ETIMEDOUT) once the transfer times out)."""

    def __init__(self):
        self.nack = False
        self.stuck = False
        self.transfers = 0

    def _bus(self):
        if self.stuck:
            raise OSError(ETIMEDOUT)
        if self.nack:
            raise OSError(ENODEV)
        self.transfers += 1


class Mpu9250Regs(_Chip):
    """MPU-9250 register file (128 bytes, the datasheet's reset values where the driver reads
    them). ``set_sample(gyro, accel, gyro_fs_code, accel_fs_code)`` loads one sample given in
    counts at the host's full scales; reads of ACCEL_XOUT_H.. return it at the full scales the
    firmware wrote to GYRO_CONFIG / ACCEL_CONFIG (big-endian, as the chip). Writing
    PWR_MGMT_1.H_RESET restores the reset values (+-250 dps, +-2 g, no bypass)."""

    def __init__(self, who_am_i=WHO_AM_I_MPU9250):
        _Chip.__init__(self)
        self.who_am_i = who_am_i
        self.regs = bytearray(128)
        self._gyro = (0, 0, 0)
        self._accel = (0, 0, 0)
        self._host_fs = (3, 2)
        self.reset()

    def reset(self):
        r = self.regs
        for i in range(128):
            r[i] = 0
        r[_WHO_AM_I] = self.who_am_i
        r[_PWR_MGMT_1] = 0x01
        self._load()

    @property
    def bypass(self):
        return bool(self.regs[_INT_PIN_CFG] & _BYPASS_EN)

    def fs_codes(self):
        """(gyro_fs_code, accel_fs_code) as configured by the firmware."""
        return (self.regs[_GYRO_CONFIG] >> 3) & 3, (self.regs[_ACCEL_CONFIG] >> 3) & 3

    def set_sample(self, gyro, accel, gyro_fs_code=3, accel_fs_code=2):
        self._gyro = tuple(gyro)
        self._accel = tuple(accel)
        self._host_fs = (gyro_fs_code, accel_fs_code)
        self._load()

    def _load(self):
        gfs, afs = self.fs_codes()
        g = rescale_counts(self._gyro, IMU.GYRO_LSB_PER_DPS[self._host_fs[0]], IMU.GYRO_LSB_PER_DPS[gfs])
        a = rescale_counts(self._accel, IMU.ACCEL_LSB_PER_G[self._host_fs[1]], IMU.ACCEL_LSB_PER_G[afs])
        vals = a + [0] + g      # ACCEL_X..Z, TEMP, GYRO_X..Z
        r = self.regs
        for i in range(7):
            v = vals[i] & 0xFFFF
            r[_ACCEL_XOUT_H + 2 * i] = v >> 8
            r[_ACCEL_XOUT_H + 2 * i + 1] = v & 0xFF

    def read(self, reg, n):
        self._bus()
        return bytes(self.regs[reg:reg + n])

    def write(self, reg, data):
        self._bus()
        for i in range(len(data)):
            a = reg + i
            b = data[i]
            if a == _PWR_MGMT_1 and b & 0x80:
                self.reset()          # H_RESET: every register to its reset value, the bit self-clears
                continue
            if a in (_WHO_AM_I,):
                continue              # read-only
            self.regs[a] = b
            if a in (_GYRO_CONFIG, _ACCEL_CONFIG):
                self._load()


class Ak8963Regs(_Chip):
    """AK8963 register file, reached through the MPU's bypass (``mpu``: without BYPASS_EN it is
    not on the bus: OSError(ENODEV)). CNTL1 modes: power-down, fuse ROM (ASAX..ASAZ readable,
    ``asa``), continuous 1 (8 Hz) and 2 (100 Hz). In a continuous mode a new sample is ready
    (ST1.DRDY) each period of ``now_us()`` time after the previous one was read; reading ST2
    ends the sample. ``set_field(counts)`` takes the field as the driver outputs it (adjusted
    counts, chip frame) and stores the raw counts the chip would measure, the inverse of the
    ASA adjustment H_adj = H * (ASA + 128) / 256; ``overflow`` sets ST2.HOFL."""

    def __init__(self, mpu=None, asa=(176, 177, 165), now_us=None):
        _Chip.__init__(self)
        self.mpu = mpu
        self.asa = tuple(asa)
        self.now_us = now_us if now_us is not None else (lambda: 0)
        self.regs = bytearray(32)
        self.regs[0] = AK_WIA
        self.mode = 0
        self.overflow = False
        self._raw = (0, 0, 0)
        self._taken_us = None      # when the last sample was read (None: none read yet)

    def set_field(self, counts, overflow=False):
        raw = []
        for i in range(3):
            adj = self.asa[i] + 128
            v = counts[i] * 256
            raw.append(_s16((v + adj // 2) // adj if v >= 0 else -((-v + adj // 2) // adj)))
        self._raw = tuple(raw)
        self.overflow = overflow

    def period_us(self):
        if self.mode & 0x0F == _AK_CONT2 & 0x0F:
            return 10000
        if self.mode & 0x0F == _AK_CONT1 & 0x0F:
            return 125000
        return 0

    def _ready(self):
        p = self.period_us()
        if not p:
            return False
        return self._taken_us is None or self.now_us() - self._taken_us >= p

    def _visible(self):
        if self.mpu is not None and not self.mpu.bypass:
            raise OSError(ENODEV)

    def read(self, reg, n):
        self._visible()
        self._bus()
        out = bytearray(n)
        ready = self._ready()
        for i in range(n):
            a = reg + i
            if _AK_ASAX <= a <= _AK_ASAX + 2:
                out[i] = self.asa[a - _AK_ASAX] if self.mode == _AK_FUSE_ROM else 0
            elif a == _AK_ST1:
                out[i] = 1 if ready else 0
            elif _AK_HXL <= a < _AK_HXL + 6:
                v = self._raw[(a - _AK_HXL) >> 1] & 0xFFFF
                out[i] = v & 0xFF if not (a - _AK_HXL) & 1 else v >> 8
            elif a == _AK_ST2:
                out[i] = (self.mode & _AK_BIT16) | (_AK_HOFL if self.overflow else 0)
                if ready:
                    self._taken_us = self.now_us()    # reading ST2 ends the sample
            else:
                out[i] = self.regs[a]
        return bytes(out)

    def write(self, reg, data):
        self._visible()
        self._bus()
        for i in range(len(data)):
            a = reg + i
            if a == _AK_CNTL1:
                self.mode = data[i]
                self._taken_us = None
            self.regs[a] = data[i]


# ------------------------------------------------------------------------------------- NEO-6M

NEO6M_BAUD = 9600              # NEO-6M default
NEO6M_RATE_HZ = 5              # the fastest NEO-6M navigation rate
UART_BITS_PER_BYTE = 10        # 8N1: start, 8 data, stop


def nmea(body):
    """``$body*CS\\r\\n`` with the XOR checksum."""
    c = 0
    for b in body:
        c ^= b
    return b"$" + body + b"*" + ("%02X" % c).encode() + b"\r\n"


def _coord(e7, deg_digits, pos, neg):
    """1e-7 degrees -> NMEA (d)ddmm.mmmmm and hemisphere (minutes to 1e-5, rounded)."""
    h = pos if e7 >= 0 else neg
    e7 = -e7 if e7 < 0 else e7
    deg = e7 // 10000000
    min_e5 = ((e7 - deg * 10000000) * 6 + 5) // 10     # minutes * 1e5 = rem * 60 / 100
    if min_e5 >= 6000000:
        deg += 1
        min_e5 -= 6000000
    fmt = "%02d%02d.%05d" if deg_digits == 2 else "%03d%02d.%05d"
    return fmt % (deg, min_e5 // 100000, min_e5 % 100000), h


def _hhmmss(utc_ms):
    s = utc_ms // 1000
    return "%02d%02d%02d.%02d" % ((s // 3600) % 24, (s // 60) % 60, s % 60, (utc_ms % 1000) // 10)


class GpsFix:
    """One receiver solution: lat/lon in 1e-7 deg, fix (shared_algos.protocol GPS_*: 0 none),
    satellites, ground speed (cm/s) and course (0.01 deg), as the host's GPS model gives them."""

    def __init__(self, lat_e7=0, lon_e7=0, fix=0, sats=0, speed_cm_s=0, course_cdeg=0):
        self.lat_e7 = lat_e7
        self.lon_e7 = lon_e7
        self.fix = fix
        self.sats = sats
        self.speed_cm_s = speed_cm_s
        self.course_cdeg = course_cdeg


def neo6m_rmc(fix, utc_ms):
    t = _hhmmss(utc_ms)
    if not fix.fix:
        return nmea(("GPRMC,%s,V,,,,,,,131226,,,N" % t).encode())
    lat, ns = _coord(fix.lat_e7, 2, "N", "S")
    lon, ew = _coord(fix.lon_e7, 3, "E", "W")
    kn_x100 = (fix.speed_cm_s * 10000 + 2572) // 5144      # cm/s -> knots * 100
    c = fix.course_cdeg % 36000
    return nmea(("GPRMC,%s,A,%s,%s,%s,%s,%d.%02d,%d.%02d,131226,,,A"
                 % (t, lat, ns, lon, ew, kn_x100 // 100, kn_x100 % 100, c // 100, c % 100)).encode())


def neo6m_gga(fix, utc_ms):
    t = _hhmmss(utc_ms)
    if not fix.fix:
        return nmea(("GPGGA,%s,,,,,0,%02d,99.99,,,,,," % (t, fix.sats)).encode())
    lat, ns = _coord(fix.lat_e7, 2, "N", "S")
    lon, ew = _coord(fix.lon_e7, 3, "E", "W")
    return nmea(("GPGGA,%s,%s,%s,%s,%s,1,%02d,1.00,100.0,M,15.0,M,," % (t, lat, ns, lon, ew, fix.sats)).encode())


def neo6m_burst(fix, utc_ms):
    """The bytes of one navigation epoch: RMC then GGA (the NEO-6M's order; the firmware takes
    the fix from GGA once RMC said the solution is valid)."""
    return neo6m_rmc(fix, utc_ms) + neo6m_gga(fix, utc_ms)


def uart_arrival_us(k, t0_us, baud):
    """When byte k (0-based) of a back-to-back burst whose first start bit begins at t0_us has
    been received (its stop bit ends), at ``baud`` 8N1."""
    return t0_us + ((k + 1) * UART_BITS_PER_BYTE * 1000000 + baud - 1) // baud


class Xorshift32:
    """A small deterministic generator (same sequence in every runtime and in C)."""

    def __init__(self, seed=1):
        self.state = (seed & 0xFFFFFFFF) or 1

    def next(self):
        x = self.state
        x ^= (x << 13) & 0xFFFFFFFF
        x ^= x >> 17
        x ^= (x << 5) & 0xFFFFFFFF
        self.state = x
        return x


def corrupt_bytes(data, rate_per_mille, rng):
    """Line noise: each byte, with probability rate_per_mille / 1000, gets one bit flipped
    (``rng``: Xorshift32). Returns (bytes, how many were hit)."""
    out = bytearray(data)
    hit = 0
    for i in range(len(out)):
        if rng.next() % 1000 < rate_per_mille:
            out[i] ^= 1 << (rng.next() & 7)
            hit += 1
    return bytes(out), hit


# ----------------------------------------------------------------------------------------- PPM

PPM_FRAME_US = 22500           # the standard 8-channel frame
PPM_CHANNELS = 8
PPM_PULSE_US = 400             # separator pulse (high); a channel = rising edge to rising edge
PPM_SPIKE_US = 20              # a noise spike: a short pulse, or a short dip inside a separator pulse


def ppm_frame(channels_us, t0_us, drop=-1, extra_us=0):
    """One PPM frame from ``t0_us``: [(t_us, level)], a high separator pulse of PPM_PULSE_US at
    every channel boundary (channel i = rising edge i to rising edge i+1) and the sync gap to
    PPM_FRAME_US. Glitches: ``drop`` = index of a rising edge (0..len) that is missing, and
    ``extra_us`` > 0 adds a noise spike of PPM_SPIKE_US that far into the frame: a short pulse
    (one rising edge too many), or, inside a separator pulse, a short dip (a rising edge
    PPM_SPIKE_US after the dip). Returns (edges, frame length in us)."""
    rises = [t0_us]
    t = t0_us
    for w in channels_us:
        t += w
        rises.append(t)
    if 0 <= drop < len(rises):
        rises.pop(drop)
    edges = []
    for r in rises:
        edges.append((r, 1))
        edges.append((r + PPM_PULSE_US, 0))
    if extra_us > 0:
        ts = t0_us + extra_us
        inside = False
        for r in rises:
            if r <= ts < r + PPM_PULSE_US:
                inside = True
        edges.append((ts, 0 if inside else 1))
        edges.append((ts + PPM_SPIKE_US, 1 if inside else 0))
        edges.sort()
    length = PPM_FRAME_US
    if t - t0_us + 3000 > length:
        length = t - t0_us + 3000
    return edges, length


# --------------------------------------------------------------------------------------- servo

def servo_width_us(freq_hz, duty_ns):
    """The pulse a PWM output carries, in us (0: no pulses: the line is low). A duty longer
    than the period is a steady high line, reported as the period."""
    if not freq_hz or duty_ns <= 0:
        return 0
    period_ns = 1000000000 // freq_hz
    if duty_ns > period_ns:
        duty_ns = period_ns
    return (duty_ns + 500) // 1000


class PwmCapture:
    """The servo outputs as a flight controller's inputs see them: per channel, the width of
    the current pulse in us and the times it changed. ``set(ch, t_us, freq_hz, duty_ns)`` on
    every duty change; ``width_us[ch]`` is what the FC reads; ``changes`` counts them."""

    def __init__(self, channels=4):
        self.width_us = [0] * channels
        self.changed_us = [0] * channels
        self.freq_hz = [0] * channels
        self.changes = 0

    def set(self, ch, t_us, freq_hz, duty_ns):
        w = servo_width_us(freq_hz, duty_ns)
        self.freq_hz[ch] = freq_hz
        if w != self.width_us[ch]:
            self.width_us[ch] = w
            self.changed_us[ch] = t_us
            self.changes += 1
