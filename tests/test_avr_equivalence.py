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
from shared_algos.sonar_layout import SonarLayout
from shared_algos.vfh import Vfh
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
        out = struct.pack("<ihhBBBB", d, v.k_n, v.k_f, 1 if v.blocked else 0, 1 if v.steer else 0,
                          v.wide_count, v.valley_count)
        out += struct.pack("<24i", *v.hist) + struct.pack("<24i", *v.smooth) + bytes(v.free)
        out += struct.pack("<hb", v.near_cm, v.near_sector)   # nearest certain cell (strategy's lean-away)
        want.append(out)
    return recs, want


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
