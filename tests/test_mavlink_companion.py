"""host.companion against a pymavlink-driven fake autopilot on UDP loopback: the right messages
out, the steering overrides only while the switch is on, overrides stop on link loss, pilot
pass-through with the switch off, bad CRCs dropped and counted; bad URLs, unreachable endpoints
and silent vehicles end with a clear message and an exit code, in bounded time."""
import argparse
import socket
import threading
import time

import pytest
from pymavlink import mavutil

from host import companion as C
from host.mavlink_link import mavlink2 as mv
from shared_algos import protocol as P
from shared_algos.obstacle_distance import SonarBins

RANGES = [150, 0, 420, 200, 300, 250, 0, 0, 0, 250, 0]   # 420 > HC-SR04 max: sent as 401 (no echo)
SENT_CM = [150, 401, 401, 200, 300, 500, 401, 401, 401, 250, 401]
LAT, LON = 249681234, 1211945678
OUT = (1300, 1600, 1450, 1700)


def free_udp_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def free_tcp_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class FakeAutopilot(threading.Thread):
    """An ArduPilot-like vehicle (sysid 1, compid 1) streaming to udpout:127.0.0.1:port at 50 Hz
    ticks; records what it receives as (monotonic time, message). With ``key`` it signs with
    pymavlink's own signing (link id 3) and accepts only frames signed with that key; every frame
    it sends is kept in ``sent_frames``."""

    def __init__(self, port, switch_us=1900, heartbeat=True, key=None):
        super().__init__(daemon=True)
        self.conn = mavutil.mavlink_connection("udpout:127.0.0.1:%d" % port, source_system=1,
                                               source_component=1, dialect="common")
        self.sent_frames = []
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True, link_id=3)
            self.conn.mav.set_send_callback(lambda m: self.sent_frames.append(bytes(m.get_msgbuf())))
        self.switch_us = switch_us
        self.heartbeat = heartbeat
        self.silent = False
        self.corrupt = 0
        self.rx = []
        self.lock = threading.Lock()
        self.stop_evt = threading.Event()
        self.silent_since = None

    def go_silent(self):
        self.silent_since = time.monotonic()
        self.silent = True

    def run(self):
        mav = self.conn.mav
        k = 0
        t0 = time.monotonic()
        while not self.stop_evt.is_set():
            ms = int((time.monotonic() - t0) * 1000)
            if not self.silent:
                if k % 10 == 0 and self.heartbeat:
                    mav.heartbeat_send(mv.MAV_TYPE_QUADROTOR, mv.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 5, 4)
                if k % 2 == 0:
                    mav.attitude_send(ms, 0.05, -0.02, 0.7, 0.0, 0.0, 0.01)
                    mav.rc_channels_send(ms, 8, 1200, 1500, 1500, 1500, self.switch_us, 1500, 1500, 1500,
                                         *([65535] * 10), 255)
                if k % 5 == 0:
                    mav.global_position_int_send(ms, LAT, LON, 100000, 5000, 0, 0, 0, 4011)
                    for i, r in enumerate(RANGES):
                        mx = 765 if i == 5 else 400
                        cur = r if 0 < r <= mx else mx + 1
                        mav.distance_sensor_send(ms, 20 if i == 5 else 2, mx, cur, 1, i, 100, 255)
                if self.corrupt:
                    buf = bytearray(mav.heartbeat_encode(2, 3, 0, 0, 4).pack(mav))
                    buf[-1] ^= 0x5A
                    self.conn.write(bytes(buf))
                    self.corrupt -= 1
            while True:
                m = self.conn.recv_match(blocking=False)
                if m is None:
                    break
                with self.lock:
                    self.rx.append((time.monotonic(), m))
            k += 1
            time.sleep(0.02)

    def received(self, name):
        with self.lock:
            return [(t, m) for t, m in self.rx if m.get_type() == name]

    def stop(self):
        self.stop_evt.set()
        self.join(2)
        self.conn.close()


class FakePipeline:
    """The lead's Pipeline contract with a fixed answer, recording what it was given."""

    def __init__(self, mode=P.MODE_STEER):
        self.mode = mode
        self.out_us = list(OUT)
        self.flags = 0
        self.direction_cdeg = 4500
        self.sensors = []

    def step(self, m, now_us):
        self.sensors.append((now_us, m.as_dict()))
        return self.mode


@pytest.fixture
def vehicle():
    port = free_udp_port()
    link = mavutil.mavlink_connection("udpin:127.0.0.1:%d" % port, source_system=255,
                                      source_component=196, dialect="common")
    fake = FakeAutopilot(port)
    fake.start()
    yield fake, link
    fake.stop()
    link.close()


def make(link, pipeline, **kw):
    logs = []
    kw.setdefault("override", True)
    kw.setdefault("link_timeout_s", 0.3)
    comp = C.Companion(link, pipeline, target_system=1, target_component=1, log=logs.append, **kw)
    return comp, logs


def values(o):
    return [o.chan1_raw, o.chan2_raw, o.chan3_raw, o.chan4_raw, o.chan5_raw, o.chan6_raw, o.chan7_raw, o.chan8_raw]


def test_sends_the_right_messages_and_steers_while_switch_on(vehicle):
    fake, link = vehicle
    pipe = FakePipeline()
    comp, logs = make(link, pipe)
    comp.run(duration_s=1.2)
    time.sleep(0.1)
    # heartbeat from the companion
    hbs = fake.received("HEARTBEAT")
    assert hbs and hbs[0][1].type == mv.MAV_TYPE_ONBOARD_CONTROLLER
    assert hbs[0][1].get_srcSystem() == 255 and hbs[0][1].get_srcComponent() == 196
    # OBSTACLE_DISTANCE at 10 Hz with the sonars' bins
    ods = fake.received("OBSTACLE_DISTANCE")
    assert 6 <= len(ods) <= 14
    last = ods[-1][1]
    assert list(last.distances) == list(SonarBins().convert(
        [r if r <= (765 if i == 5 else 400) else 0 for i, r in enumerate(RANGES)]))
    assert last.frame == mv.MAV_FRAME_BODY_FRD and last.increment == 5 and last.max_distance == 765
    # overrides: roll, pitch, yaw from the pipeline; throttle and the rest left alone
    ovs = fake.received("RC_CHANNELS_OVERRIDE")
    assert len(ovs) >= 10
    o = ovs[-2][1]
    assert (o.target_system, o.target_component) == (1, 1)
    assert values(o) == [65535, 1600, 1450, 1700, 65535, 65535, 65535, 65535]
    # leaving run() gives the sticks back (0 = release to the RC radio)
    assert values(ovs[-1][1]) == [65535, 0, 0, 0, 65535, 65535, 65535, 65535]
    # what the pipeline was fed
    now_us, s = pipe.sensors[-1]
    assert s["range_cm"] == [r if r <= (765 if i == 5 else 400) else 0 for i, r in enumerate(RANGES)]
    assert s["rc_us"][:5] == [1200, 1500, 1500, 1500, 1900] and s["rc_flags"] == 0
    assert (s["lat_e7"], s["lon_e7"], s["gps_fix"]) == (LAT, LON, P.GPS_FIX_3D)
    assert s["imu_flags"] & P.IMU_VALID and s["imu_flags"] & P.IMU_MAG_VALID
    assert any(x[1]["sonar_fresh"] == (1 << 11) - 1 for x in pipe.sensors)
    assert comp.link_ok and "link to system 1 is up" in logs


def test_imu_from_attitude_reproduces_the_attitude():
    # the synthesised samples, scaled back, give the attitude (accel tilt, mag heading)
    import math
    from shared_algos.imu import ImuScaler
    imu = C.ImuFromAttitude()
    g, a, m = imu.sample(0.2, -0.1, 1.0, 0.1, 0.0, -0.2)
    out = [0.0] * 9
    ImuScaler(C.GYRO_FS, C.ACCEL_FS).convert(list(g) + list(a) + list(m), out)
    ax, ay, az = out[3:6]
    roll = math.atan2(-ay, -az)
    pitch = math.atan2(ax, math.hypot(ay, az))
    assert roll == pytest.approx(0.2, abs=2e-3) and pitch == pytest.approx(-0.1, abs=2e-3)
    assert out[0] == pytest.approx(0.1, abs=2e-3) and out[2] == pytest.approx(-0.2, abs=2e-3)


def test_link_loss_stops_overriding(vehicle):
    fake, link = vehicle
    comp, logs = make(link, FakePipeline())
    comp.run(duration_s=0.6)
    fake.go_silent()
    comp.run(duration_s=1.0)
    time.sleep(0.1)
    ovs = fake.received("RC_CHANNELS_OVERRIDE")
    steering = [t for t, o in ovs if o.chan2_raw == 1600]
    # (leaving the first run() released once; the loss must release again)
    releases = [t for t, o in ovs if o.chan2_raw == 0 and t > fake.silent_since + 0.1]
    assert steering, "overrides before the loss"
    # no steering once the link has been stale for link_timeout_s (+ slack for a loaded machine; without the check it would steer for the whole second)
    assert max(steering) <= fake.silent_since + 0.3 + 0.3
    assert 1 <= len(releases) <= 3 and min(releases) > max(steering)
    assert not comp.overriding
    assert any("stale" in line for line in logs)
    # WHEN the vehicle talks again THEN the steering resumes
    fake.silent = False
    t_back = time.monotonic()
    comp.run(duration_s=0.5)
    time.sleep(0.1)
    assert any(t > t_back and o.chan2_raw == 1600 for t, o in fake.received("RC_CHANNELS_OVERRIDE"))
    assert logs.count("link to system 1 is up") == 2


def test_switch_off_passes_the_pilot_through(vehicle):
    fake, link = vehicle
    fake.switch_us = 1100
    time.sleep(0.1)                       # drop what the fake sent before the switch went off
    while link.recv_match(blocking=False) is not None:
        pass
    comp, logs = make(link, FakePipeline())
    comp.run(duration_s=0.8)
    time.sleep(0.1)
    assert [(t, values(o), o.get_srcSystem(), o.get_srcComponent()) for t, o in fake.received("RC_CHANNELS_OVERRIDE")] == []      # never touched the sticks
    assert comp.steps >= 12 and fake.received("OBSTACLE_DISTANCE")
    # switch on -> steering, then off -> released (0) and nothing after
    fake.switch_us = 1900
    comp.run(duration_s=0.5)
    fake.switch_us = 1100
    t_off = time.monotonic()
    comp.run(duration_s=0.6)
    time.sleep(0.1)
    ovs = fake.received("RC_CHANNELS_OVERRIDE")
    steering = [t for t, o in ovs if o.chan2_raw == 1600]
    releases = [o for t, o in ovs if t > t_off and o.chan2_raw == 0]
    assert steering and max(steering) <= t_off + 0.35
    assert len(releases) >= 1
    assert all(values(o)[1:4] == [0, 0, 0] and values(o)[0] == 65535 for o in releases)


def test_passthrough_mode_and_no_override_flag(vehicle):
    fake, link = vehicle
    comp, _ = make(link, FakePipeline(mode=P.MODE_PASSTHROUGH))
    comp.run(duration_s=0.5)
    comp2, _ = make(link, FakePipeline(), override=False)
    comp2.run(duration_s=0.5)
    time.sleep(0.1)
    assert fake.received("RC_CHANNELS_OVERRIDE") == []


def test_bad_crc_frames_are_dropped_and_counted(vehicle):
    fake, link = vehicle
    comp, _ = make(link, FakePipeline())
    fake.corrupt = 7
    comp.run(duration_s=0.8)
    assert comp.crc_errors() == 7
    assert comp.bad_data == 7
    assert "bad frames dropped 7" in comp.status(comp.clock())
    assert comp.received["ATTITUDE"] > 10      # the good frames around them still count


# --- main(): the command line, bad input --------------------------------------------------

def args(*argv):
    p = argparse.ArgumentParser()
    C.add_arguments(p)
    return p.parse_args(list(argv))


def test_main_end_to_end_with_the_real_pipeline(capsys):
    port = free_udp_port()
    fake = FakeAutopilot(port)
    # the companion listens, the fake streams to it
    res = {}

    def run():
        res["code"] = C.main(args("--mavlink", "udpin:127.0.0.1:%d" % port, "--override", "--duration-s", "1.5",
                                  "--heartbeat-timeout-s", "3"))

    th = threading.Thread(target=run)
    th.start()
    time.sleep(0.2)
    fake.start()
    th.join(10)
    fake.stop()
    assert res["code"] == 0
    err = capsys.readouterr().err
    assert "vehicle: system 1 component 1" in err and "stopped: link ok" in err
    assert len(fake.received("OBSTACLE_DISTANCE")) >= 8
    cmds = fake.received("COMMAND_LONG")
    assert {int(m.param1) for _, m in cmds} >= {30, 33, 65, 132}     # SET_MESSAGE_INTERVAL requests
    ovs = fake.received("RC_CHANNELS_OVERRIDE")
    # obstacles 1.5-3 m ahead (the nose at 2.5 m), switch on: the real pipeline steers or hovers, so
    # it overrides
    assert len([o for _, o in ovs if o.chan2_raw]) >= 10
    for _, o in ovs:
        assert values(o)[0] == 65535 and values(o)[4:] == [65535] * 4    # never throttle or the switch
        assert all(v == 0 or 1010 <= v <= 2007 for v in values(o)[1:4])  # eq. 4.7 within the T10J span


def test_malformed_url_exits_2(capsys):
    t = time.monotonic()
    assert C.main(args("--mavlink", "udp:nowhere")) == C.EXIT_BAD_INPUT
    assert "malformed MAVLink URL 'udp:nowhere'" in capsys.readouterr().err
    assert C.main(args("--mavlink", "udpin:0.0.0.0:14550", "--rcmap", "1,2,3")) == C.EXIT_BAD_INPUT
    assert "--rcmap" in capsys.readouterr().err
    assert time.monotonic() - t < 1.0


def test_unreachable_tcp_endpoint_exits_3(capsys):
    t = time.monotonic()
    assert C.main(args("--mavlink", "tcp:127.0.0.1:%d" % free_tcp_port())) == C.EXIT_LINK
    err = capsys.readouterr().err
    assert "cannot open MAVLink link tcp:127.0.0.1:" in err
    assert time.monotonic() - t < 5.0


def test_missing_serial_port_exits_3(capsys):
    assert C.main(args("--mavlink", "/dev/ttyNOSUCH0,921600")) == C.EXIT_LINK
    assert "does not exist" in capsys.readouterr().err


def test_vehicle_that_never_heartbeats_times_out(capsys):
    port = free_udp_port()
    fake = FakeAutopilot(port, heartbeat=False)      # streams everything but HEARTBEAT
    res = {}

    def run():
        res["code"] = C.main(args("--mavlink", "udpin:127.0.0.1:%d" % port, "--heartbeat-timeout-s", "0.8"))

    t = time.monotonic()
    th = threading.Thread(target=run)
    th.start()
    fake.start()
    th.join(5)
    fake.stop()
    assert res["code"] == C.EXIT_LINK
    assert time.monotonic() - t < 3.0
    assert "no HEARTBEAT from a vehicle on udpin:127.0.0.1:%d within 0.8 s" % port in capsys.readouterr().err


def test_nobody_at_udpout_times_out(capsys):
    t = time.monotonic()
    assert C.main(args("--mavlink", "udpout:127.0.0.1:%d" % free_udp_port(),
                       "--heartbeat-timeout-s", "0.5")) == C.EXIT_LINK
    assert "no HEARTBEAT" in capsys.readouterr().err
    assert time.monotonic() - t < 2.0


def test_rcmap_and_settings_validation():
    assert C.parse_rcmap("3,1,2,4,7") == (3, 1, 2, 4, 7)
    for bad in ("1,2,3,4", "1,1,2,3,4", "0,1,2,3,4", "a,b,c,d,e", "1,2,3,4,9"):
        with pytest.raises(ValueError, match="--rcmap"):
            C.parse_rcmap(bad)
    with pytest.raises(ValueError, match="rate_hz"):
        C.Companion(None, FakePipeline(), 1, rate_hz=0)


def test_rcmap_ardupilot_order(vehicle):
    # ArduPilot's default RCMAP: roll 1, pitch 2, throttle 3, yaw 4; switch on ch5
    fake, link = vehicle
    fake.switch_us = 1900
    pipe = FakePipeline()
    comp, _ = make(link, pipe, rcmap=(3, 1, 2, 4, 5))
    comp.run(duration_s=0.6)
    time.sleep(0.1)
    o = fake.received("RC_CHANNELS_OVERRIDE")[-2][1]
    assert values(o) == [1600, 1450, 65535, 1700, 65535, 65535, 65535, 65535]
    assert pipe.sensors[-1][1]["rc_us"][:5] == [1500, 1200, 1500, 1500, 1900]   # project order: T first


class _Sink:
    def __init__(self):
        self.data = bytearray()

    def write(self, b):
        self.data += b


def _from_autopilot(*msgs):
    """Messages as the companion receives them: packed by system 1, parsed back."""
    out = mv.MAVLink(_Sink(), srcSystem=1, srcComponent=1)
    raw = b"".join(m.pack(out) for m in msgs)
    return mv.MAVLink(_Sink()).parse_buffer(raw)


def test_goal_from_the_mission_item_and_the_position_target():
    from shared_algos.params import Config
    from shared_algos.pipeline import Pipeline
    import types
    sent = _Sink()
    link = types.SimpleNamespace(mav=mv.MAVLink(sent, srcSystem=255, srcComponent=196))
    pipe = Pipeline(Config())
    logs = []
    comp = C.Companion(link, pipe, 1, log=logs.append, clock=lambda: 0.0)
    goal_lat, goal_lon = LAT + 2000, LON - 1500
    for m in _from_autopilot(mv.MAVLink_mission_current_message(3)):
        comp.handle(m, 0.0)
    asked = mv.MAVLink(_Sink()).parse_buffer(bytes(sent.data))
    assert [(a.get_type(), a.seq) for a in asked] == [("MISSION_REQUEST_INT", 3)]
    item = mv.MAVLink_mission_item_int_message(1, 1, 3, mv.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 16, 1, 1,
                                               0, 3.5, 0, 0, goal_lat, goal_lon, 20.0)
    for m in _from_autopilot(item):
        comp.handle(m, 0.0)
    assert comp.goal_waiting and not pipe.planner.has_goal     # no home yet: it waits
    pos = mv.MAVLink_global_position_int_message(0, LAT, LON, 0, 0, 0, 0, 0, 0)
    for m in _from_autopilot(pos):
        comp.handle(m, 0.0)
    comp.tick(0.0)
    assert pipe.planner.has_goal and not comp.goal_waiting
    assert (pipe.goal_lat_e7, pipe.goal_lon_e7, pipe.planner.radius_cm) == (goal_lat, goal_lon, 350)
    target = mv.MAVLink_position_target_global_int_message(0, 6, 0, LAT + 5, LON + 5, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    for m in _from_autopilot(target):
        comp.handle(m, 0.1)                 # at the vehicle: refused, logged, no goal
    assert not pipe.planner.has_goal and comp.goal_refusals == 1
    assert any("goal_at_vehicle" in s for s in logs)
