"""Sonar ranges and polar histograms -> MAVLink OBSTACLE_DISTANCE's 72 x 5 deg bins (docs/mavlink.md).

Layout sent (the one PX4 collision prevention and ArduPilot AP_Proximity_MAV both read as is):

- 72 bins, increment 5 deg (``increment`` = 5 and ``increment_f`` = 5.0), angle_offset 0.
- Bin i is centred on i * 5 deg clockwise from the nose and covers [i*5 - 2.5, i*5 + 2.5) deg:
  both autopilots place element j at angle_offset + j * increment (ArduPilot's "mid_angle", PX4's
  internal map, whose bins are centred the same way).
- frame = MAV_FRAME_BODY_FRD (12). PX4 needs it: with the default MAV_FRAME_GLOBAL (0) it would
  rotate the bins by the vehicle's yaw as if they were north-aligned. ArduPilot ignores the field
  and always reads the message in the body frame (its PRXn_YAW_CORR is added on top: leave it 0).
- Values in cm: UINT16_MAX = unknown (no sensor covers the bin, or none gave a usable reading);
  max_distance + 1 = free (nothing seen out to max range); otherwise the nearest echo. Where beams
  overlap, the shortest distance wins (PX4's rule), so echo < free < unknown is a plain minimum.

Readings (docs/architecture.md): RANGE_NO_ECHO (0) = free out to the sonar's max range;
RANGE_INVALID (0xFFFF) and values outside the sonar's [min_cm, max_cm] = unknown.

Bin mapping of a field of view (``fov_bins_*``) follows PX4's ``_addDistanceSensorData``:
lower = round((centre - fov/2) / 5), upper = round((centre + fov/2) / 5), round half away from
zero, every bin from lower to upper wrapped into 0..71. So an angle of 359.9 deg lands in bin 0,
a field of view narrower than a bin still fills the one bin its centre is in, one wider than
360 deg fills all 72 bins once, and a NaN centre or field of view fills none. The maths is done on
integer centidegrees, so CPython, MicroPython and the C++ port give the same bins.
"""
import math
from array import array

from shared_algos._compat import const, is_finite
from shared_algos.obstacle_distance_settings import (ORIENTATION_MODES, PARAMS,  # noqa: F401
                                                      ObstacleDistanceSettings)
from shared_algos.sonar_layout import RANGE_NO_ECHO, RANGE_INVALID

BIN_COUNT = const(72)
BIN_WIDTH_CDEG = const(500)
BIN_WIDTH_DEG = const(5)
UNKNOWN_CM = const(0xFFFF)       # UINT16_MAX: no data for the bin
MAV_FRAME_BODY_FRD = const(12)
MAV_SENSOR_ROTATION_CUSTOM = const(100)
_FULL_CDEG = const(36000)

def _round_div(num, den):
    """num / den rounded half away from zero (C's round()), integers, den > 0."""
    if num >= 0:
        return (num + den // 2) // den
    return -((-num + den // 2) // den)


def deg_to_cdeg(angle_deg):
    """Degrees (float or int) -> nearest centidegree, half away from zero; ValueError if not finite."""
    if not is_finite(angle_deg):
        raise ValueError("angle must be a finite number of degrees, got %r" % (angle_deg,))
    c = angle_deg * 100
    return int(c + 0.5) if c >= 0 else -int(-c + 0.5)


def bin_at_angle_cdeg(angle_cdeg):
    """Bin whose centre is nearest the angle (cdeg clockwise from the nose, any value)."""
    return _round_div(angle_cdeg % _FULL_CDEG, BIN_WIDTH_CDEG) % BIN_COUNT


def bin_at_angle_deg(angle_deg):
    """As bin_at_angle_cdeg for degrees; -1 for NaN or infinity."""
    if not is_finite(angle_deg):
        return -1
    return bin_at_angle_cdeg(deg_to_cdeg(angle_deg))


def fov_bins_cdeg(centre_cdeg, fov_cdeg):
    """(first_bin, count) covered by a field of view ``fov_cdeg`` wide centred on ``centre_cdeg``
    (PX4's rule, see the module doc). Bins are first, first+1, ... wrapped modulo 72. A negative
    field of view covers nothing; one of 360 deg or more covers all 72 bins."""
    if fov_cdeg < 0:
        return (0, 0)
    lo = _round_div(2 * centre_cdeg - fov_cdeg, 2 * BIN_WIDTH_CDEG)
    hi = _round_div(2 * centre_cdeg + fov_cdeg, 2 * BIN_WIDTH_CDEG)
    count = hi - lo + 1
    if count >= BIN_COUNT:
        return (0, BIN_COUNT)
    return (lo % BIN_COUNT, count)


def fov_bins_deg(centre_deg, fov_deg):
    """fov_bins_cdeg for degrees; a NaN or infinite centre or field of view covers no bin."""
    if not is_finite(centre_deg) or not is_finite(fov_deg):
        return (0, 0)
    return fov_bins_cdeg(deg_to_cdeg(centre_deg), deg_to_cdeg(fov_deg))


def bins_of_fov_deg(centre_deg, fov_deg):
    """The covered bins as a list, in order from the left edge (a convenience for hosts and tests)."""
    first, count = fov_bins_deg(centre_deg, fov_deg)
    return [(first + k) % BIN_COUNT for k in range(count)]


def sensor_orientation(bearing_cdeg, mode="custom"):
    """MAV_SENSOR_ROTATION for a sonar at ``bearing_cdeg`` (clockwise from the nose) and its
    DISTANCE_SENSOR quaternion (w, x, y, z), which is None unless the rotation is CUSTOM.
    Multiples of 45 deg give YAW_0..YAW_315 (0..7) in either mode; between them 'custom' gives
    MAV_SENSOR_ROTATION_CUSTOM with the exact yaw, 'nearest45' the nearest 45 deg step."""
    if mode not in ORIENTATION_MODES:
        raise ValueError("orientation mode must be one of %s, got %r" % ("/".join(ORIENTATION_MODES), mode))
    b = bearing_cdeg % _FULL_CDEG
    if b % 4500 == 0 or mode == "nearest45":
        return (_round_div(b, 4500) % 8, None)
    if b > 18000:
        b -= _FULL_CDEG                # yaw in (-180, 180]: the quaternion's w stays >= 0
    half = b * (math.pi / 36000.0)    # yaw / 2 in radians
    return (MAV_SENSOR_ROTATION_CUSTOM, (math.cos(half), 0.0, 0.0, math.sin(half)))


class SonarBins:
    """Converts one set of sonar ranges into the 72 OBSTACLE_DISTANCE bins.

    Built once from a ``sonar_layout.SonarLayout`` (default: the thesis's 11 sonars); the bins of
    each beam, min/max distances and DISTANCE_SENSOR orientations are tables made here.
    ``convert(ranges_cm)`` refills and returns ``self.distances`` (array 'H' of 72) and
    allocates nothing. Attributes for the messages: min_distance_cm, max_distance_cm, free_cm
    (= max_distance_cm + 1); per sonar: min_cm, max_cm, first_bin, bin_count, orientation,
    quaternion, hfov_rad. After each convert: ``unknown`` = sonars whose reading was not usable.
    """

    def __init__(self, layout=None, settings=None):
        if layout is None:
            from shared_algos.sonar_layout import SonarLayout
            layout = SonarLayout()
        s = settings if settings is not None else ObstacleDistanceSettings()
        n = layout.count
        self.count = n
        self.min_cm = array("H", layout.min_cm)
        self.max_cm = array("H", layout.max_cm)
        self.first_bin = array("B", [0] * n)
        self.bin_count = array("B", [0] * n)
        self.orientation = array("B", [0] * n)
        self.quaternion = []
        self.hfov_rad = []
        for i in range(n):
            first, cnt = fov_bins_cdeg(layout.bearing_cdeg[i], layout.beam_cdeg[i])
            self.first_bin[i] = first
            self.bin_count[i] = cnt
            rot, q = sensor_orientation(layout.bearing_cdeg[i], s.orientation_mode)
            self.orientation[i] = rot
            self.quaternion.append(q)
            self.hfov_rad.append(layout.beam_cdeg[i] * (math.pi / 18000.0))
        self.min_distance_cm = s.min_distance_cm or min(self.min_cm)
        self.max_distance_cm = s.max_distance_cm or max(self.max_cm)
        if self.min_distance_cm >= self.max_distance_cm:
            raise ValueError("OBSTACLE_DISTANCE min_distance %d cm must be below max_distance %d cm"
                             % (self.min_distance_cm, self.max_distance_cm))
        self.free_cm = self.max_distance_cm + 1
        self.distances = array("H", [UNKNOWN_CM] * BIN_COUNT)
        self.unknown = 0

    def reading_cm(self, i, range_cm):
        """The value sonar i's reading contributes to its bins: an echo (clamped into
        [min_distance, max_distance]; beyond max_distance it is free), free_cm for no echo, or
        UNKNOWN_CM for an invalid or out-of-limits reading."""
        r = range_cm
        if isinstance(r, bool) or not isinstance(r, int) or r == RANGE_INVALID:
            return UNKNOWN_CM
        if r == RANGE_NO_ECHO:
            return self.free_cm
        if r < self.min_cm[i] or r > self.max_cm[i]:
            return UNKNOWN_CM
        if r < self.min_distance_cm:
            return self.min_distance_cm
        if r > self.max_distance_cm:
            return self.free_cm
        return r

    def convert(self, ranges_cm):
        """ranges_cm: one value per sonar (cm, RANGE_NO_ECHO / RANGE_INVALID). Returns self.distances."""
        if len(ranges_cm) != self.count:
            raise ValueError("OBSTACLE_DISTANCE conversion needs %d ranges, got %d" % (self.count, len(ranges_cm)))
        d = self.distances
        for b in range(BIN_COUNT):
            d[b] = UNKNOWN_CM
        unknown = 0
        for i in range(self.count):
            v = self.reading_cm(i, ranges_cm[i])
            if v == UNKNOWN_CM:
                unknown += 1
                continue
            b = self.first_bin[i]
            for _ in range(self.bin_count[i]):
                if v < d[b]:
                    d[b] = v          # shortest wins; echo < free < unknown
                b += 1
                if b == BIN_COUNT:
                    b = 0
        self.unknown = unknown
        return d

    def distance_sensor_cm(self, i, range_cm):
        """DISTANCE_SENSOR.current_distance for sonar i: the echo in cm, max_cm + 1 for no echo
        (both autopilots read a value above max_distance as "nothing in range"), or -1 when the
        reading is unusable (send nothing: the autopilot then times the sonar out)."""
        r = range_cm
        if isinstance(r, bool) or not isinstance(r, int) or r == RANGE_INVALID:
            return -1
        if r == RANGE_NO_ECHO:
            return self.max_cm[i] + 1
        if r < self.min_cm[i] or r > self.max_cm[i]:
            return -1
        return r


def polar_to_bins(sector_cm, yaw_cdeg, out, world_frame=True):
    """Resample a polar histogram of distances into the 72 body-frame bins of ``out``.

    ``sector_cm``: one value per sector, sector k covering [k*w, (k+1)*w) with w = 360 deg /
    len(sector_cm) (the VFH layout of docs/architecture.md: 24 x 15 deg, in the world frame,
    clockwise from north). Values use the OBSTACLE_DISTANCE encoding already (cm, the caller's
    max_distance + 1 = free, UINT16_MAX = unknown). ``yaw_cdeg``: vehicle heading, cdeg clockwise
    from north, used when ``world_frame`` (bin i looks at world bearing i*5 deg + yaw).
    Each bin takes the sector under its centre. Returns ``out`` (72 values); allocates nothing."""
    n = len(sector_cm)
    if n < 1 or _FULL_CDEG % n:
        raise ValueError("polar histogram needs a sector count dividing 36000 cdeg, got %d sectors" % n)
    if len(out) != BIN_COUNT:
        raise ValueError("polar_to_bins output needs %d values, got %d" % (BIN_COUNT, len(out)))
    w = _FULL_CDEG // n
    off = yaw_cdeg if world_frame else 0
    for i in range(BIN_COUNT):
        a = (i * BIN_WIDTH_CDEG + off) % _FULL_CDEG
        out[i] = sector_cm[a // w]
    return out
