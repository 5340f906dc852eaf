"""The Arduino port against shared_algos: golden vectors made here from the Python stages (never
hand-copied), run through the same C++ sources built twice, host-native (g++) and for the
ATmega2560 in simavr (firmware/arduino/tests/vector_main.cpp).

Integer stages (local grid, global grid, VFH, CRC, the endpoint's integer outputs) must be
bit-exact; float stages (AHRS, PID) agree within named float32 tolerances.
"""
import math
import random
import struct

import pytest

from shared_algos import protocol as P
from shared_algos.ahrs import Ahrs
from shared_algos.endpoint import BoardEndpoint
from shared_algos.global_grid import GlobalGrid
from shared_algos.local_grid import LocalGrid
from shared_algos.params import Config
from shared_algos.pid import make_cascade
from shared_algos.rc import calibrations_from_settings
from shared_algos.sonar_layout import SonarLayout
from shared_algos.strategy import Strategy
from shared_algos.trig import isqrt, sin_q14, cos_q14
from shared_algos.vfh import Vfh, HOVER
from tools.simavr import sim
from tools.simavr import vectors as V

# AHRS: float32 vs the float64 reference over 400 steps of a moving, noisy attitude. The filter is
# contractive, so rounding (float32 eps 6e-8 per operation, ~100 operations per step) does not
# accumulate beyond ~1e-5; 5e-5 rad (0.003 deg) leaves margin and is 2 orders below the 0.5 cdeg
# resolution of the COMMAND angles.
AHRS_FLOAT32_ATOL_RAD = 5e-5
AHRS_QUAT_FLOAT32_ATOL = 5e-5
# PID: outputs are O(1) normalised torques; float32 relative error 1e-6 per step, 200 steps.
PID_FLOAT32_ATOL = 1e-4

RUNNERS = ("host", "avr")
# the port is built with the board's default configuration (generated headers): so are the vectors
CFG = Config()


@pytest.fixture(scope="module")
def built():
    sim.build(("vectors", "host"))


def run(where, recs):
    return V.run_host(recs) if where == "host" else V.run_avr(recs)


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


# ---- integer stages: bit-exact ------------------------------------------------------------------

def local_vectors(seed=1, n=300):
    lay = SonarLayout(CFG.sonar_rows)
    lg = LocalGrid(lay, CFG.local_grid)
    rng = random.Random(seed)
    recs, want = [], []
    for k in range(n):
        r = []
        for i in range(lay.count):
            c = rng.randrange(7)
            if c == 0:
                r.append(0)                          # no echo
            elif c == 1:
                r.append(0xFFFF)                     # invalid
            elif c == 2:
                r.append(rng.choice((1, lay.max_cm[i] + 1, 5000)))   # out of limits
            elif c == 3:
                r.append(rng.choice((lay.min_cm[i], lay.max_cm[i])))  # the limits themselves
            else:
                r.append(rng.randrange(lay.min_cm[i], lay.max_cm[i] + 1))
        f = lg.update(r)
        recs.append(V.rec("L", struct.pack("<11H", *r)))
        want.append(struct.pack("<H", f) + bytes(lg.occ) + bytes(lg.seen))
    return recs, want


@pytest.mark.parametrize("where", RUNNERS)
def test_local_grid_bit_exact(built, where):
    recs, want = local_vectors()
    got = [p for _op, p in run(where, recs)]
    assert len(got) == len(want)
    bad = [k for k in range(len(want)) if got[k] != want[k]]
    assert bad == [], "local grid differs from shared_algos at vectors %s" % bad[:10]
    # the vectors exercise echoes, no-echo and invalid readings
    assert any(w[2:82] != bytes(80) for w in want) and any(w[0:2] != b"\0\0" for w in want)


def global_vectors(seed=2, n=160):
    """A wandering vehicle (whole-cell shifts, negative coordinates, every yaw) over random local
    grids made by the Python local grid."""
    lg = LocalGrid(SonarLayout(CFG.sonar_rows), CFG.local_grid)
    gg = GlobalGrid(CFG.global_grid, CFG.local_grid)
    rng = random.Random(seed)
    x, y, yaw = -37, 55, 0
    gg.reset(x, y)
    recs = [V.rec("g", struct.pack("<ii", x, y))]
    want = [b""]
    for k in range(n):
        ranges = [rng.choice((0, rng.randrange(20, 400), rng.randrange(20, 400))) for _ in range(11)]
        ranges[5] = rng.randrange(20, 766)
        lg.update(ranges)
        x += rng.randrange(-70, 90)
        y += rng.randrange(-90, 70)
        yaw = rng.choice((yaw + rng.randrange(-700, 700), rng.randrange(-72000, 72000), 4500, 9000, 0))
        if k == n // 2:
            x += 5000   # a jump beyond the grid: everything cleared
        w = gg.update(lg, x, y, yaw)
        recs.append(V.rec("G", bytes(lg.occ) + bytes(lg.seen) + struct.pack("<iii", x, y, yaw)))
        want.append(struct.pack("<Hii", w, gg.origin_n, gg.origin_e) + bytes(gg.cert))
    return recs, want


@pytest.mark.parametrize("where", RUNNERS)
def test_global_grid_bit_exact(built, where):
    recs, want = global_vectors()
    got = [p for _op, p in run(where, recs)]
    bad = [k for k in range(len(want)) if got[k] != want[k]]
    assert bad == [], "global grid differs from shared_algos at vectors %s" % bad[:10]
    assert max(max(w[10:]) for w in want[1:]) == 15   # certainty reached cert_max somewhere


def vfh_vectors(seed=3, n=200):
    v = Vfh(CFG.global_grid, CFG.vfh)
    rng = random.Random(seed)
    recs, want = [V.rec("v")], [b""]
    for k in range(n):
        kind = k % 4
        cert = bytearray(576)
        if kind == 0:      # sparse obstacles
            for _ in range(rng.randrange(0, 30)):
                cert[rng.randrange(576)] = rng.randrange(1, 16)
        elif kind == 1:    # a wall
            r = rng.randrange(13, 20)
            for c in range(rng.randrange(0, 12), rng.randrange(12, 24)):
                cert[r * 24 + c] = 15
        elif kind == 2:    # dense random
            for i in range(576):
                cert[i] = rng.randrange(16) if rng.random() < 0.5 else 0
        else:              # ring: no wide valley -> hover
            for i in range(576):
                rr, cc = divmod(i, 24)
                if 2 <= max(abs(rr - 12), abs(cc - 12)) <= 3:
                    cert[i] = 15
        target = rng.randrange(-36000, 72000)
        heading = rng.randrange(0, 36000)
        d = v.step(cert, target, heading)
        recs.append(V.rec("V", bytes(cert) + struct.pack("<ii", target, heading)))
        want.append(vfh_reply(v, d))
    return recs, want


def vfh_reply(v, d):
    """The runner's 'V' reply for Vfh ``v`` after a step that returned ``d``."""
    out = struct.pack("<ihhBBBB", d, v.k_n, v.k_f, 1 if v.blocked else 0, 1 if v.steer else 0,
                      v.wide_count, v.valley_count)
    out += struct.pack("<24i", *v.hist) + struct.pack("<24i", *v.smooth) + bytes(v.free)
    out += struct.pack("<hb", v.near_cm, v.near_sector)   # nearest certain cell (strategy's lean-away)
    return out


@pytest.mark.parametrize("where", RUNNERS)
def test_vfh_bit_exact(built, where):
    recs, want = vfh_vectors()
    got = [p for _op, p in run(where, recs)]
    bad = [k for k in range(len(want)) if got[k] != want[k]]
    assert bad == [], "VFH differs from shared_algos at vectors %s" % bad[:10]
    dirs = [struct.unpack("<i", w[:4])[0] for w in want[1:]]
    assert -1 in dirs and any(d >= 0 for d in dirs)   # both hover and steering were exercised
    assert any(struct.unpack("<h", w[-3:-1])[0] >= 0 for w in want[1:])   # a nearest cell was found


@pytest.mark.parametrize("where", RUNNERS)
def test_crc_bit_exact(built, where):
    rng = random.Random(4)
    blobs = [b"123456789", b""] + [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
                                   for _ in range(30)]
    got = run(where, [V.rec("C", b) for b in blobs])
    assert [struct.unpack("<H", p)[0] for _op, p in got] == [P.crc16(b) for b in blobs]
    assert struct.unpack("<H", got[0][1])[0] == 0x29B1   # CRC-16/CCITT-FALSE check value


def test_isqrt_bit_exact_on_both_runners(built):
    """trig.isqrt (Newton) and the port's isqrt_u32 (digit by digit): the same floor(sqrt(n))
    over 0..300, around perfect squares and powers of two, the 32-bit limit and random values."""
    rng = random.Random(7)
    ns = list(range(301)) + [0xFFFFFFFF, 0xFFFFFFFE, 0xFFFE0001, 0xFFFE0000, 1 << 31, (1 << 31) - 1]
    for _ in range(200):
        k = rng.randrange(2, 65536)
        ns += [k * k - 1, k * k, k * k + 1]
    ns += [(1 << b) + o for b in range(2, 32) for o in (-1, 0, 1)]
    ns += [rng.randrange(1 << 32) for _ in range(300)]
    chunks = [ns[i:i + 170] for i in range(0, len(ns), 170)]
    recs = [V.rec("I", struct.pack("<%dI" % len(c), *c)) for c in chunks]
    for where in RUNNERS:
        got = [struct.unpack("<%dI" % (len(p) // 4), p) for _op, p in run(where, recs)]
        for c, g in zip(chunks, got):
            bad = [(n, r, isqrt(n)) for n, r in zip(c, g) if r != isqrt(n)]
            assert bad == [], "%s: isqrt differs %s" % (where, bad[:5])


# ---- the strategy's velocity brake: bit-exact -----------------------------------------------------

STRATEGY_REPLY = "<4HB8i"


def strategy_reply(st, md):
    return struct.pack(STRATEGY_REPLY, *(list(st.out_us) + [md, st.lean_roll_cdeg, st.lean_pitch_cdeg,
                                                           st.approach_cm_s, st.allowed_cm_s, st.slow_q8,
                                                           st.error_cdeg, st.roll_cdeg, st.yaw_stick_cdeg]))


def brake_vectors(seed=8, n=600):
    """VFH steps on grids with a few certain cells (the nearest one at every distance the grid has,
    from the neighbours inside brake_stop_cm to beyond brake_distance_cm), each followed by a
    strategy step (hovering or steering, where the lean-away applies) with a ground velocity: toward
    the nearest cell faster and slower than sqrt(2 a (d - stop)), away from it, in every quadrant
    (negative components), up to nav.max_speed_m_s, or no valid velocity (the distance rule).
    Returns records, the expected replies, and per vector what the Python _lean did."""
    st_s = CFG.strategy
    v = Vfh(CFG.global_grid, CFG.vfh)
    st = Strategy(calibrations_from_settings(CFG.rc, 4), st_s)
    calls = []
    orig = st._lean

    def spy(vfh, yaw_cdeg):   # records what the lean-away saw (the vectors' coverage)
        calls.append(vfh.near_cm)
        orig(vfh, yaw_cdeg)
    st._lean = spy
    vmax = int(CFG.nav.max_speed_m_s * 100)
    size = CFG.global_grid.size
    c0 = size // 2
    cmin = CFG.vfh.near_cert_min
    rng = random.Random(seed)
    recs, want, cases = [V.rec("v"), V.rec("s")], [b"", b""], []
    for k in range(n):
        cert = bytearray(size * size)
        if k % 25 != 24:     # else an empty grid: no nearest cell
            for _ in range(rng.randrange(1, 4)):
                r = c0 + rng.randrange(-6, 7)
                c = c0 + rng.randrange(-6, 7)
                if (r, c) != (c0, c0):
                    cert[r * size + c] = rng.choice((15, 15, 15, cmin, cmin - 1, 10))
        target = rng.randrange(0, 36000)
        yaw = rng.randrange(0, 36000)
        d = v.step(cert, target, yaw)
        recs.append(V.rec("V", bytes(cert) + struct.pack("<ii", target, yaw)))
        want.append(vfh_reply(v, d))
        bearing = v.near_sector * v.sector_cdeg + v.sector_cdeg // 2 if v.near_sector >= 0 else rng.randrange(36000)
        kind = rng.randrange(7)
        if kind == 6 and 0 <= v.near_cm < st_s.brake_distance_cm:
            # exactly at the limit (v == allowed: no lean) or one above it
            room = v.near_cm - st_s.brake_stop_cm
            allowed = isqrt(2 * st_s.brake_accel_cm_s2 * room) if room > 0 else 0
            want_v = allowed + rng.choice((0, 0, 1))
            cb, sb = cos_q14(bearing), sin_q14(bearing)
            for sp in range(max(0, want_v - 3), want_v + 4):
                vn = int(round(sp * cb / 16384.0))
                ve = int(round(sp * sb / 16384.0))
                if (vn * cb + ve * sb) >> 14 == want_v:
                    break
        elif kind == 0:
            sp, course = rng.randrange(0, 120), bearing + rng.randrange(-4000, 4000)     # slow, toward it
        elif kind in (1, 2):
            sp, course = rng.randrange(100, 700), bearing + rng.randrange(-3000, 3000)  # about the limit
        elif kind == 3:
            sp, course = rng.randrange(0, vmax + 1), rng.randrange(36000)               # anywhere, any speed
        elif kind == 4:
            sp, course = rng.randrange(50, 600), bearing + 18000 + rng.randrange(-5000, 5000)   # away
        else:
            sp, course = rng.choice((vmax, vmax - 1, 0)), bearing
        if kind != 6 or not (0 <= v.near_cm < st_s.brake_distance_cm):
            a = math.radians(course / 100.0)
            vn = int(round(sp * math.cos(a)))
            ve = int(round(sp * math.sin(a)))
        valid = rng.random() < 0.8
        pilot = [rng.randrange(1100, 1900), rng.randrange(1300, 1700), rng.randrange(1200, 1800),
                 rng.randrange(1300, 1700)]
        if rng.random() < 0.5 or d == HOVER:
            direction = HOVER if rng.random() < 0.7 else rng.randrange(36000)
        else:
            direction = d
        st.vn_cm_s, st.ve_cm_s, st.vel_valid = (vn, ve, True) if valid else (0, 0, False)
        del calls[:]
        md = st.step(pilot, yaw, v, direction)
        recs.append(V.rec("S", struct.pack("<4Hiihhb", *(pilot + [yaw, direction, st.vn_cm_s, st.ve_cm_s,
                                                                   1 if valid else 0]))))
        want.append(strategy_reply(st, md))
        cases.append((list(calls), valid, st.vn_cm_s, st.ve_cm_s, st.approach_cm_s, st.allowed_cm_s,
                      st.lean_roll_cdeg, st.lean_pitch_cdeg))
    return recs, want, cases


@pytest.mark.parametrize("where", RUNNERS)
def test_strategy_velocity_brake_bit_exact(built, where):
    s = CFG.strategy
    assert s.brake_mode == "velocity" and s.brake_distance_cm > 0   # the compiled configuration
    recs, want, cases = brake_vectors()
    got = [p for _op, p in run(where, recs)]
    assert len(got) == len(want)
    bad = [k for k in range(len(want)) if got[k] != want[k]]
    assert bad == [], "VFH + strategy differ from shared_algos at records %s" % bad[:10]
    # coverage: what the Python lean-away did in these vectors
    seen = set()
    top = s.brake_max_deg * 100
    for calls, valid, vn, ve, v, allowed, lr, lp in cases:
        if not calls or not (0 <= calls[0] < s.brake_distance_cm):
            continue
        d = calls[0]
        lean = lr != 0 or lp != 0
        if not valid:
            seen.add("no velocity: distance rule" if lean else "no velocity, no lean")
            continue
        if d <= s.brake_stop_cm:
            seen.add("d <= stop, approaching" if v > 0 and lean else "d <= stop, not approaching")
        elif v > allowed:
            seen.add("faster than allowed")
            if v == allowed + 1:
                seen.add("1 cm/s above the limit")
            if (v - allowed) * s.brake_gain_cdeg_per_cm_s >= top:
                seen.add("lean at brake_max_deg")
        else:
            seen.add("slower than allowed")
            if v == allowed:
                seen.add("at the limit")
            assert not lean
        if vn < 0 and ve < 0 and v > allowed:
            seen.add("both components negative, braking")
        if v < 0:
            seen.add("moving away")
    expected = {"no velocity: distance rule", "d <= stop, approaching", "d <= stop, not approaching",
                "faster than allowed", "lean at brake_max_deg", "slower than allowed",
                "both components negative, braking", "moving away", "at the limit", "1 cm/s above the limit"}
    assert expected <= seen, expected - seen


# ---- the pipeline's GPS velocity (speed + course -> NED cm/s): bit-exact --------------------------

def gps_velocity_frames(seed=9, n=500):
    """SENSOR frames at 20 Hz with a fix every 4th (5 Hz): speeds from 0 to beyond
    nav.max_speed_m_s, courses over the whole circle and beyond 35999, fixes without a velocity,
    repeated fixes, lost fixes and gaps longer than pipeline.gps_timeout_us (the velocity ages out)."""
    rng = random.Random(seed)
    enc = P.Encoder()
    vmax = int(CFG.nav.max_speed_m_s * 100)
    t = 1000000
    seq = 0
    out = []
    for k in range(n):
        t += 50000
        if k % 97 == 96:
            t += CFG.pipeline.gps_timeout_us + rng.randrange(0, 500000)   # a gap: everything ages out
        m = P.Message(P.MSG_SENSOR)
        m.t_us = t & 0xFFFFFFFF
        m.range_cm = [0] * 11
        m.sonar_fresh = 0x7FF
        m.imu_flags = P.IMU_VALID | P.IMU_MAG_VALID | 3
        m.accel_raw = [0, 0, 16384]
        m.mag_raw = [0, 200, -300]
        m.lat_e7 = 249681000 + rng.randrange(-3, 4)
        m.lon_e7 = 1211944000 + rng.randrange(-3, 4)
        lost = 150 <= k < 150 + 60          # 3 s without a fix: FLAG_NO_GPS
        if k % 4 == 0 and not lost:
            seq = (seq + 1) & 0xFF
        m.gps_fix = P.GPS_NO_FIX if lost else P.GPS_FIX_3D
        m.gps_sats = 8
        m.gps_seq = seq
        m.gps_vel_valid = 0 if rng.random() < 0.15 else rng.choice((1, 1, 1, 2))
        m.gps_speed_cm_s = rng.choice((rng.randrange(0, 400), rng.randrange(0, vmax + 1), vmax, vmax + 1,
                                       rng.randrange(vmax, 65536), 0))
        m.gps_course_cdeg = rng.choice((rng.randrange(36000), rng.randrange(36000), 0, 9000, 18000, 27000,
                                        35999, 36000, rng.randrange(36000, 65536)))
        m.rc_us = [1300, 1508, 1400, 1508, 2000, 0, 0, 0]
        out.append((enc.encode(m), t & 0xFFFFFFFF))
    return out


@pytest.mark.parametrize("where", RUNNERS)
def test_pipeline_gps_velocity_bit_exact(built, where):
    frames = gps_velocity_frames()
    py = BoardEndpoint(board_kind=P.BOARD_AVR)
    recs, want = [V.rec("R", bytes([P.BOARD_AVR]))], [b""]
    states = []
    for fr, now in frames:
        recs.append(V.rec("E", struct.pack("<I", now) + fr))
        want.append(py.feed(fr, now))
        p = py.pipeline
        st = p.strategy
        state = (1 if p.vel_fix_us >= 0 else 0, max(p.vel_fix_us, 0), p.vel_n_cm_s, p.vel_e_cm_s,
                 1 if st.vel_valid else 0, st.vn_cm_s, st.ve_cm_s)
        states.append(state)
        recs.append(V.rec("W"))
        want.append(struct.pack("<BIhhBhh", *state))
    got = run(where, recs)
    assert len(got) == len(want)
    # the velocity state bit-exact after every frame (the COMMANDs too, but for the AHRS angles,
    # which test_endpoint_replays_thesis_flight compares within its float32 tolerance)
    bad = [k for k in range(2, len(want), 2) if got[k][1] != want[k]]
    assert bad == [], "GPS velocity differs from shared_algos after frames %s: %s vs %s" % (
        [k // 2 for k in bad[:10]], [struct.unpack("<BIhhBhh", got[k][1]) for k in bad[:3]],
        [struct.unpack("<BIhhBhh", want[k]) for k in bad[:3]])
    for k in range(1, len(want), 2):
        ca = [m.as_dict() for m in P.decode_all(got[k][1])]
        cb = [m.as_dict() for m in P.decode_all(want[k])]
        for a in ca + cb:
            for key in ANGLE_FIELDS:
                a.pop(key, None)
        assert ca == cb, "frame %d: replies differ" % (k // 2)
    # coverage: velocities in every quadrant, taken and aged out
    assert any(s[4] and s[5] < 0 and s[6] < 0 for s in states)
    assert any(s[4] and s[5] > 0 and s[6] > 0 for s in states)
    assert any(s[0] and not s[4] for s in states)          # a velocity that aged out (or no GPS)
    assert sum(1 for s in states if s[4]) > len(states) // 2


# ---- float stages: named tolerances ------------------------------------------------------------

def imu_sequence(seed=5, n=400):
    """Body rates and the specific force / field they imply, with noise (FRD, rad/s, g, uT)."""
    rng = random.Random(seed)
    out = []
    roll = pitch = yaw = 0.0
    for k in range(n):
        p_ = 0.4 * math.sin(0.03 * k)
        q_ = 0.3 * math.cos(0.021 * k)
        r_ = 0.2
        roll += p_ * 0.02
        pitch += q_ * 0.02
        yaw += r_ * 0.02
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        acc = (sp + rng.gauss(0, 0.01), -sr * cp + rng.gauss(0, 0.01), -cr * cp + rng.gauss(0, 0.01))
        cy, sy = math.cos(yaw), math.sin(yaw)
        # field 25 uT north, 40 uT down, seen in body (ZYX), rough: enough to drive the mag term
        mag = (25 * cy * cp - 40 * sp, -25 * sy * cr + 40 * sr * cp, 25 * sy * sr + 40 * cr * cp)
        gyro = (p_ + rng.gauss(0, 0.002), q_ + rng.gauss(0, 0.002), r_ + rng.gauss(0, 0.002))
        use_mag = 0 if k % 50 == 49 else 1
        out.append((use_mag, [f32(v) for v in gyro + acc + mag], f32(0.02)))
    return out


@pytest.mark.parametrize("where", RUNNERS)
def test_ahrs_within_float32_tolerance(built, where):
    seq = imu_sequence()
    a = Ahrs(CFG.ahrs)
    recs, want = [V.rec("a")], [None]
    for use_mag, v, dt in seq:
        f = a.update(*(v + [dt])) if use_mag else a.update_6axis(*(v[:6] + [dt]))
        recs.append(V.rec("A", struct.pack("<B10f", use_mag, *(v + [dt]))))
        want.append((f, (a.q0, a.q1, a.q2, a.q3), (a.roll_rad, a.pitch_rad, a.yaw_rad)))
    got = run(where, recs)
    worst_q = worst_e = 0.0
    for k in range(1, len(want)):
        p = got[k][1]
        flags = p[0]
        vals = struct.unpack("<7f", p[1:29])
        assert flags == want[k][0], "AHRS flags differ at step %d: %d vs %d" % (k, flags, want[k][0])
        worst_q = max(worst_q, max(abs(vals[i] - want[k][1][i]) for i in range(4)))
        for i in range(3):
            d = abs(vals[4 + i] - want[k][2][i])
            worst_e = max(worst_e, min(d, 2 * math.pi - d))
    assert worst_q <= AHRS_QUAT_FLOAT32_ATOL, worst_q
    assert worst_e <= AHRS_FLOAT32_ATOL_RAD, worst_e


@pytest.mark.parametrize("where", RUNNERS)
@pytest.mark.parametrize("axis", [0, 2])
def test_pid_within_float32_tolerance(built, where, axis):
    cas = make_cascade(CFG.pid, ("roll", "pitch", "yaw")[axis])
    rng = random.Random(6 + axis)
    recs, want = [V.rec("p", bytes([axis]))], [None]
    ang = rate = 0.0
    for k in range(200):
        sp = f32(rng.choice((0.0, 0.3, -0.5, 3.0)) if k % 40 == 0 else (0.2 if axis < 2 else 3.1))
        ang = f32(ang + rate * 0.01)
        rate = f32(0.9 * rate + 0.5 * cas.output)
        dt = f32(0.01 if k != 77 else 0.0)   # one bad dt: previous output held, FLAG_BAD_DT
        out = cas.update(sp, ang, rate, dt)
        recs.append(V.rec("P", struct.pack("<4f", sp, ang, rate, dt)))
        want.append((out, cas.rate_setpoint, cas.flags))
    got = run(where, recs)
    for k in range(1, len(want)):
        o, rs = struct.unpack("<2f", got[k][1][:8])
        assert got[k][1][8] == want[k][2], "PID flags differ at step %d" % k
        assert abs(o - want[k][0]) <= PID_FLOAT32_ATOL, (k, o, want[k][0])
        assert abs(rs - want[k][1]) <= PID_FLOAT32_ATOL * 10, (k, rs, want[k][1])


# ---- the whole board: a recorded closed-loop flight through both endpoints ----------------------

@pytest.fixture(scope="module")
def thesis_flight():
    from host.target_avr import record_flight
    frames, ep, _metrics = record_flight("thesis")
    assert len(frames) > 200
    # the host sent the world's bounds as the geofence before the flight (FENCE): so do we
    f = ep.pipeline.fence
    assert f.enabled
    fence = P.Encoder().encode(P.Message(P.MSG_FENCE, enabled=f.enabled, margin_cm=f.margin_cm,
                                         north_min_cm=f.north_min_cm, north_max_cm=f.north_max_cm,
                                         east_min_cm=f.east_min_cm, east_max_cm=f.east_max_cm))
    frames = [(fence, 0)] + frames
    py = BoardEndpoint()
    want, painted = [], 0
    for fr, now in frames:
        want.append(py.feed(fr, now))
        painted += py.pipeline.fence.painted > 0
    assert painted > 20   # the fence was painted into the grid on many steps
    recs = [V.rec("E", struct.pack("<I", now) + fr) for fr, now in frames]
    return recs, want


ANGLE_FIELDS = ("roll_cdeg", "pitch_cdeg", "yaw_cdeg")
# COMMAND angles are AHRS float outputs rounded to 0.01 deg: float32 may round the other way
COMMAND_ANGLE_ATOL_CDEG = 1


@pytest.mark.parametrize("where", RUNNERS)
def test_endpoint_replays_thesis_flight(built, thesis_flight, where):
    recs, want = thesis_flight
    got = run(where, recs)
    assert len(got) == len(want)
    mismatches = []
    steer = 0
    for k in range(len(want)):
        mg = P.decode_all(got[k][1])
        me = P.decode_all(want[k])
        assert [m.name for m in mg] == [m.name for m in me], "step %d: reply frames differ" % k
        for a, b in zip(mg, me):
            da, db = a.as_dict(), b.as_dict()
            for key in da:
                if key in ANGLE_FIELDS:
                    d = abs(da[key] - db[key])
                    if key == "yaw_cdeg":
                        d = min(d, 36000 - d)
                    if d > COMMAND_ANGLE_ATOL_CDEG:
                        mismatches.append((k, key, da[key], db[key]))
                elif da[key] != db[key]:
                    mismatches.append((k, key, da[key], db[key]))
            if a.msg_type == P.MSG_COMMAND and a.mode == P.MODE_STEER:
                steer += 1
    assert mismatches == [], mismatches[:10]
    assert steer > 10   # the flight really steered around obstacles
    assert P.decode_all(want[0])[0].msg_type == P.MSG_FENCE_STATE
