"""The micropython-flight target in the MicroPython VM (mphost/vm_flight.mjs): the FLIGHT firmware
on the peripheral models gives, byte for byte, what it gives on CPython; the MAVLink its TELEM
UART sends decodes with pymavlink at the configured rates and reaches --board-mavlink-out; and
building the FLIGHT hardware with each peripheral absent in turn never blocks and degrades as
docs/safety.md says."""
import socket

import pytest

import fw_env  # noqa: F401  (import paths)
from host import target_mpflight as T
from host.targets import TargetOptions
from shared_algos import mavlink as MAV
from shared_algos import protocol as P
from shared_algos.sonar_layout import RANGE_INVALID, RANGE_NO_ECHO

STEPS = 120          # 6 s of 50 ms steps
RC_ON = [1500, 1508, 1580, 1508, 2000, 1500, 1500, 1500]
RANGES = [400, 380, 300, 250, 200, 150, 200, 250, 300, RANGE_NO_ECHO, 390]


def stimulus(k):
    """6 s of a scripted world: an obstacle closing in ahead, the GPS at 5 Hz moving north, a
    sonar unplugged from 3 s, a glitched PPM frame in four and GPS line noise from 4 s."""
    ranges = list(RANGES)
    ranges[4] = ranges[5] = ranges[6] = max(60, 300 - 3 * k)
    if k >= 60:
        ranges[8] = RANGE_INVALID
    elec = {"ppm": "drop"} if 40 <= k < 80 else {}
    if k >= 80:
        elec["gps_noise_pm"] = 5
    return {"range_cm": ranges, "rc_us": RC_ON, "gyro": [3, -2, 1], "accel": [10, -5, 4096],
            "mag": [250, -40, -300], "gps": [249680000 + 90 * (k // 4), 1211950000, 3, 8, 150, 0, (k // 4) & 0xFF],
            "elec": elec}


def _run(runtime):
    t = T.MicroPythonFlightTarget(TargetOptions())
    t.runtime = runtime
    t.open()
    try:
        boot = t.boot()
        outs = [t.step(stimulus(k), 50000) for k in range(STEPS)]
        return boot, outs, t.telem, t.diagnostics(), t.link_stats()
    finally:
        t.close()


@pytest.fixture(scope="module")
def vm_run():
    from mphost import vm as mpvm
    if not mpvm.available():
        pytest.fail("MicroPython VM not installed: run `make setup`")
    return _run("vm")


def test_vm_and_cpython_give_identical_outputs(vm_run):
    boot, outs, _telem, diag, _link = vm_run
    cboot, couts, _ct, cdiag, _cl = _run("cpython")
    assert boot["mode"] == "flight" and boot["errors"] == [] and boot["build_us"] == cboot["build_us"]
    for k, (a, b) in enumerate(zip(outs, couts)):
        assert a == b, "step %d differs" % k
    assert diag["ppm"] == cdiag["ppm"] and diag["gps"] == cdiag["gps"] and diag["models"] == cdiag["models"]
    assert diag["exceptions"] == 0 and diag["overruns"] == 0
    assert diag["ppm"]["frames_bad"] > 0 and diag["gps"]["bad_checksum"] > 0      # the faults did act
    assert diag["sonar"]["dead_mask"] == 1 << 8


def _frames(chunks):
    from pymavlink.dialects.v20 import common as mavlink2
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = False
    frames = []
    for t_us, data in chunks:
        for m in mav.parse_buffer(data) or ():
            frames.append((m, t_us))
    assert mav.total_receive_errors == 0
    return frames


def test_pymavlink_decodes_every_telem_frame_at_the_configured_rates(vm_run):
    _boot, _outs, telem, diag, _link = vm_run
    frames = _frames(telem)
    assert [m.get_seq() for m, _t in frames] == [k & 0xFF for k in range(len(frames))]   # none lost
    by = {}
    for m, t in frames:
        by.setdefault(m.get_type(), []).append((m, t))
    assert set(by) == {"HEARTBEAT", "OBSTACLE_DISTANCE", "DISTANCE_SENSOR"}
    c = diag["telem"]
    assert (c["heartbeat"], c["obstacle_distance"], c["distance_sensor"]) == \
        (len(by["HEARTBEAT"]), len(by["OBSTACLE_DISTANCE"]), len(by["DISTANCE_SENSOR"]))
    rates = {"HEARTBEAT": MAV.TELEM_HEARTBEAT_HZ, "OBSTACLE_DISTANCE": MAV.TELEM_RATE_HZ}
    for name, hz in rates.items():
        ts = [t for _m, t in by[name]]
        rate = (len(ts) - 1) * 1e6 / (ts[-1] - ts[0])
        assert abs(rate - hz) <= 0.1 * hz, "%s at %.2f Hz, configured %d Hz" % (name, rate, hz)
    for i in range(P.SONARS):
        ts = [t for m, t in by["DISTANCE_SENSOR"] if m.id == i]
        if i == 8:
            assert ts and ts[-1] < telem[-1][0] - 1000000    # unplugged: its DISTANCE_SENSORs stop
            continue
        rate = (len(ts) - 1) * 1e6 / (ts[-1] - ts[0])
        assert abs(rate - MAV.TELEM_RATE_HZ) <= 0.1 * MAV.TELEM_RATE_HZ, "sonar %d at %.2f Hz" % (i, rate)
    last = [m for m, t in by["DISTANCE_SENSOR"] if t == by["OBSTACLE_DISTANCE"][-1][1]]
    assert {m.id: m.current_distance for m in last if m.id in (0, 1, 10)} == {0: 400, 1: 380, 10: 390}


def test_board_mavlink_out_forwards_the_telem_bytes(tmp_path):
    """sim --board-mavlink-out udpout:HOST:PORT: a UDP listener gets every TELEM byte."""
    from host.sim import SimConfig, Simulator
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.05)
    port = rx.getsockname()[1]
    cfg = SimConfig(world="thesis", target="micropython-flight", seed=1000001, keep_history=False,
                    max_steps=40, board_mavlink_out="udpout:127.0.0.1:%d" % port)
    m = Simulator(cfg).run().metrics
    got = b""
    try:
        while True:
            got += rx.recv(65536)
    except socket.timeout:
        pass
    finally:
        rx.close()
    assert m["end_reason"] == "max_steps", m["failure"]
    assert len(got) == m["link"]["telem_bytes"] > 0
    frames = _frames([(0, got)])
    assert {f.get_type() for f, _t in frames} == {"HEARTBEAT", "OBSTACLE_DISTANCE", "DISTANCE_SENSOR"}


ABSENT = ("imu", "mag", "gps", "ppm", "sonars", "i2c-stuck")
ABSENT_SCRIPT = r"""
import json
import pinboard
from shared_algos import protocol as P
from shared_algos.sonar_layout import RANGE_INVALID
res = {}
for absent in %r:
    b = pinboard.PinBoard(absent=absent)
    app = b.boot()
    usb = bytearray()
    for k in range(60):
        o = b.step({"range_cm": [300] * 11, "rc_us": [1500, 1508, 1508, 1508, 2000, 1500, 1500, 1500],
                    "gyro": [0, 0, 0], "accel": [0, 0, 4096], "mag": [250, -40, -300],
                    "gps": [249680000, 1211950000, 3, 8, 0, 0, (k // 4) & 255]})
    loop = app.loop
    p = loop.pipeline
    res["+".join(absent)] = {"mode": app.mode, "errors": app.errors, "build_us": b.build_us,
                             "flags": p.flags, "pmode": p.mode, "imu_flags": loop.msg.imu_flags,
                             "gps_fix": loop.msg.gps_fix, "dead_mask": loop.hw.ring.health.dead_mask,
                             "ranges": list(loop.msg.range_cm), "exceptions": loop.exceptions,
                             "overruns": loop.overruns, "loops": loop.loops, "pwm": o["pwm"]}
    b.close()
print(json.dumps(res))
"""


def test_flight_hardware_builds_with_each_peripheral_absent_in_turn_in_the_vm(tmp_path):
    """Issue 19 part 4 on the models: main.build never blocks (a stuck I2C bus costs one 5 ms
    timeout per transfer), the missing device's error is listed, and the board flies degraded."""
    import os
    import shutil
    from mphost import vm as mpvm
    lib = tmp_path / "pinlib"
    lib.mkdir()
    for f in ("periph.py", "pinboard.py"):
        shutil.copy(os.path.join(fw_env.ROOT, "host", f), str(lib / f))
    cases = [(a,) for a in ABSENT] + [("imu", "gps", "ppm", "sonars")]
    res, _ = fw_env.run_vm(mpvm.run_micropython, "sys.path.append('/lib/pinlib')\n" + ABSENT_SCRIPT % (cases,),
                           dirs=("firmware/micropython", "shared_algos", str(lib)))
    for absent in cases:
        r = res["+".join(absent)]
        errors = " | ".join(r["errors"])
        assert r["mode"] == "flight" and r["exceptions"] == 0 and r["loops"] == 60 and r["overruns"] == 0, absent
        assert r["build_us"] < 1000000, "main.build waited %d us on devices" % r["build_us"]
        assert all(w > 0 for w in r["pwm"]), "the outputs must be driven"
        no_imu = "imu" in absent or "i2c-stuck" in absent
        if no_imu:
            assert "no IMU" in errors and r["flags"] & P.FLAG_NO_IMU and not r["imu_flags"] & P.IMU_VALID
        else:
            assert r["imu_flags"] & P.IMU_VALID
        if "mag" in absent:
            assert "AK8963 magnetometer missing" in errors and r["flags"] & P.FLAG_MAG_REJECTED
        if "gps" in absent:
            assert r["flags"] & P.FLAG_NO_GPS and r["gps_fix"] == P.GPS_NO_FIX
        else:
            assert not r["flags"] & P.FLAG_NO_GPS
        if "ppm" in absent:
            assert r["pmode"] == P.MODE_FAILSAFE and r["flags"] & P.FLAG_RC_LOST
        else:
            assert r["pmode"] != P.MODE_FAILSAFE
        if "sonars" in absent:
            assert r["ranges"] == [RANGE_INVALID] * 11 and r["dead_mask"] == (1 << 11) - 1   # the MB1240 too: no pulse after its RX command
        else:
            assert r["dead_mask"] == 0 and RANGE_INVALID not in r["ranges"]
