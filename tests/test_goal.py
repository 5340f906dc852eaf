"""The GOAL message: the board places a goal from its home fix, refuses what it cannot use with an
ERROR naming the reason (and then has no goal), reports GOAL_STATE; the C++ endpoint (host g++
and the simulated AVR) answers the same bytes as shared_algos'."""
import math
import struct

import pytest

from shared_algos import protocol as P
from shared_algos.endpoint import BoardEndpoint
from shared_algos.nav import EARTH_RADIUS_M
from shared_algos.params import Config
from host.targets import GOAL_STATUS_NAMES

HOME_LAT_E7 = 249650000      # Taoyuan
HOME_LON_E7 = 1212000000
CM_PER_E7_LAT = EARTH_RADIUS_M * math.pi / 180.0 * 1e-7 * 100.0   # closed form: 1e-7 deg of latitude in cm
GOAL_CM_ATOL = 1             # rounding to whole centimetres


def sensor(t_us, seq, lat_e7=HOME_LAT_E7, lon_e7=HOME_LON_E7):
    m = P.Message(P.MSG_SENSOR, t_us=t_us, range_cm=[0] * P.SONARS,
                  sonar_fresh=0x7FF, accel_raw=[0, 0, 8192], imu_flags=P.IMU_VALID | (1 << P.IMU_ACCEL_FS_SHIFT),
                  lat_e7=lat_e7, lon_e7=lon_e7, gps_fix=P.GPS_FIX_3D, gps_sats=9, gps_seq=seq,
                  rc_us=[1500, 1500, 1500, 1500, 2000, 1500, 1500, 1500])
    return m


def goal(lat_e7, lon_e7, radius_cm):
    return P.Message(P.MSG_GOAL, lat_e7=lat_e7, lon_e7=lon_e7, radius_cm=radius_cm)


def session():
    """A GOAL before any fix, one fix, then good and bad goals, REQ_GOAL, a clear and a RESET."""
    enc = P.Encoder()
    frames = [goal(HOME_LAT_E7 + 1000, HOME_LON_E7, 200),          # no home yet
              sensor(50000, 1), sensor(100000, 2),
              goal(HOME_LAT_E7 + 3000, HOME_LON_E7 - 2000, 200),   # 33 m north, 20 m west
              P.Message(P.MSG_REQUEST, what=P.REQ_GOAL),
              goal(HOME_LAT_E7 + 10, HOME_LON_E7 + 10, 300),       # the vehicle is inside its circle
              goal(910000000, HOME_LON_E7, 200),                   # latitude beyond 90 deg
              goal(HOME_LAT_E7 + 3000, HOME_LON_E7, P.GOAL_RADIUS_MAX_CM + 1),   # radius too large
              goal(HOME_LAT_E7 + 90000000, HOME_LON_E7, 200),      # 1000 km away: beyond the grid's maths
              goal(HOME_LAT_E7 - 2500, HOME_LON_E7 + 4000, 500),
              sensor(150000, 3),
              goal(HOME_LAT_E7 - 2500, HOME_LON_E7 + 4000, 0),     # radius 0: clear
              goal(HOME_LAT_E7 + 3000, HOME_LON_E7, 200),
              P.Message(P.MSG_RESET, what=1),
              P.Message(P.MSG_REQUEST, what=P.REQ_GOAL)]
    return b"".join(enc.encode(f) for f in frames)


def replies(data):
    ep = BoardEndpoint(Config(), board_kind=P.BOARD_AVR)
    return ep.feed(data, 1000), ep


def test_goal_session_states_and_refusals():
    out, ep = replies(session())
    msgs = [m for m in P.decode_all(out) if m.msg_type in (P.MSG_ERROR, P.MSG_GOAL_STATE)]
    errors = [P.ERR_NAMES[m.code] for m in msgs if m.msg_type == P.MSG_ERROR]
    assert errors == ["goal_no_home", "goal_at_vehicle", "goal_out_of_range", "goal_out_of_range",
                      "goal_out_of_range"]
    assert all(m.detail == P.MSG_GOAL for m in msgs if m.msg_type == P.MSG_ERROR)
    assert [m.count for m in msgs if m.msg_type == P.MSG_ERROR] == [1, 2, 3, 4, 5]
    states = [m for m in msgs if m.msg_type == P.MSG_GOAL_STATE]
    assert [GOAL_STATUS_NAMES[m.status] for m in states] == [
        "none", "active", "active", "none", "none", "none", "none", "active", "none", "active", "none"]
    first = states[1]
    assert (first.lat_e7, first.lon_e7, first.radius_cm) == (HOME_LAT_E7 + 3000, HOME_LON_E7 - 2000, 200)
    assert abs(first.north_cm - 3000 * CM_PER_E7_LAT) <= GOAL_CM_ATOL
    east_want = -2000 * CM_PER_E7_LAT * math.cos(math.radians((HOME_LAT_E7 + 1500) * 1e-7))
    assert abs(first.east_cm - east_want) <= GOAL_CM_ATOL
    for refused in states[3:7]:       # a refused goal leaves the board without one
        assert (refused.lat_e7, refused.lon_e7, refused.radius_cm, refused.north_cm) == (0, 0, 0, 0)
    assert ep.pipeline.planner.has_goal is False      # RESET forgot it with the home
    assert ep.pipeline.nav.has_home is False


def test_goal_without_a_planner_changes_no_command():
    """planner.enabled off (the thesis, and the default): a goal is held and reported, the
    COMMANDs are those of a board without one."""
    data = session()
    enc = P.Encoder()
    plain = b"".join(enc.encode(sensor(50000 * k, k)) for k in range(1, 4))
    with_goal, _ = replies(data)
    without, _ = replies(plain)
    cmds = lambda raw: [(m.out_us, m.mode, m.direction_cdeg, m.flags) for m in P.decode_all(raw)
                        if m.msg_type == P.MSG_COMMAND]
    assert cmds(with_goal) == cmds(without)


@pytest.fixture(scope="module")
def built():
    from avrsim import sim
    sim.build(("vectors", "host"))


@pytest.mark.parametrize("where", ["host", "avr"])
@pytest.mark.parametrize("chunk", [7, 200])
def test_goal_session_byte_exact(built, where, chunk):
    from avrsim import vectors as V
    data = session()
    ep = BoardEndpoint(Config(), board_kind=P.BOARD_AVR)
    want = b"".join(ep.feed(data[i:i + chunk], 1000) for i in range(0, len(data), chunk))
    recs = [V.rec("R", bytes([P.BOARD_AVR]))]
    recs += [V.rec("E", struct.pack("<I", 1000) + data[i:i + chunk]) for i in range(0, len(data), chunk)]
    got = V.run_host(recs) if where == "host" else V.run_avr(recs)
    assert b"".join(p for _op, p in got) == want
