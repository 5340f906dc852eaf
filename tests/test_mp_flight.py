"""The micropython-flight board on CPython (host/pinboard.py on the machine shim): the FLIGHT
firmware learns everything through its pins from the peripheral models (host/periph.py), the
vehicle flies the servo widths it sets, and electrical faults at the models are flagged as
docs/safety.md says. The VM runs of the same board are in tests/test_mp_flight_vm.py."""
import pytest

import fw_env  # noqa: F401  (import paths: the firmware and its machine shim)
from host import periph as M
from host.pinboard import PinBoard
from shared_algos import protocol as P
from shared_algos.sonar_layout import RANGE_INVALID, RANGE_NO_ECHO

RC_ON = [1500, 1508, 1580, 1508, 2000, 1500, 1500, 1500]       # ch5 high: avoidance on
RANGES = [400, 380, 300, 250, 200, 150, 200, 250, 300, RANGE_NO_ECHO, 390]
GYRO = [12, -7, 3]
ACCEL = [40, -25, 4096]                                           # chip frame, +-8 g: level, 1 g
MAG = [250, -40, -300]
FIX = [249680000, 1211950000, P.GPS_FIX_3D, 8, 120, 4500]


def stimulus(k, **kw):
    s = {"range_cm": RANGES, "rc_us": RC_ON, "gyro": GYRO, "accel": ACCEL, "mag": MAG,
         "gps": FIX + [(k // 4) & 0xFF]}
    s.update(kw)
    return s


def commands(chunks):
    """The COMMAND frames of the USB telemetry, one chunk per step (fed as a host reads them)."""
    d = P.Decoder(accept=(P.MSG_COMMAND, P.MSG_TIMING))
    out = []
    for usb in chunks:
        d.feed(usb)
        while True:
            f = d.poll()
            if f is None:
                break
            if f[0] == P.MSG_COMMAND:
                out.append(P.unpack_payload(P.MSG_COMMAND, f[2]))
    assert d.rejected() == 0
    return out


@pytest.fixture
def board():
    b = PinBoard()
    b.boot()
    yield b
    b.close()


def fly(b, steps, make=stimulus, k0=0):
    usb = []
    o = None
    for k in range(k0, k0 + steps):
        o = b.step(make(k))
        usb.append(o["usb"])
    return o, commands(usb)


def test_every_sensor_reaches_the_firmware_through_its_pins(board):
    o, cmds = fly(board, 40)
    loop = board.app.loop
    m = loop.msg
    expect = [0 if r == RANGE_NO_ECHO else r for r in RANGES]   # a long no-echo pulse reads RANGE_NO_ECHO (0)
    assert list(m.range_cm) == expect
    assert list(m.rc_us) == RC_ON and not m.rc_flags
    assert list(m.gyro_raw) == GYRO and list(m.accel_raw) == ACCEL
    assert all(abs(a - b) <= 1 for a, b in zip(m.mag_raw, MAG))   # through the ASA round trip
    assert m.imu_flags & P.IMU_VALID and m.imu_flags & P.IMU_MAG_VALID
    assert abs(m.lat_e7 - FIX[0]) <= 1 and abs(m.lon_e7 - FIX[1]) <= 1 and m.gps_fix == P.GPS_FIX_3D
    assert abs(m.gps_speed_cm_s - FIX[4]) <= 1 and m.gps_course_cdeg == FIX[5]
    # the flight controller gets exactly what the firmware meant
    assert o["pwm"] == list(loop.hw.pwm.out_us) == list(cmds[-1].out_us)
    assert len(cmds) == 40 and o["loops"] == 1 and loop.overruns == 0 and loop.exceptions == 0
    d = board.diagnostics()
    assert d["models"]["echoes"] > 0 and d["ppm"]["frames_bad"] == 0 and d["gps"]["bad_checksum"] == 0


def test_the_vehicle_is_flown_by_the_servo_widths_and_reaches_the_thesis_goal(monkeypatch):
    from host import target_mpflight as T
    from host.sim import SimConfig, Simulator
    monkeypatch.setattr(T.MicroPythonFlightTarget, "runtime", "cpython")
    cfg = SimConfig(world="thesis", target="micropython-flight", seed=0)
    res = Simulator(cfg).run()
    m = res.metrics
    assert m["reached_goal"] and m["collisions"] == 0, m["end_reason"]
    assert m["modes"]["steer"] > 0
    h = res.history
    assert any(out != pilot for out, pilot in zip(h["out_us"], h["pilot_us"]))   # the board, not the pilot


def _flags(cmds):
    return cmds[-1].flags


def test_dead_sonar_no_pulse_is_flagged_dead(board):
    ranges = list(RANGES)
    ranges[2] = RANGE_INVALID
    fly(board, 10)
    _o, cmds = fly(board, 30, lambda k: stimulus(k, range_cm=ranges), k0=10)
    h = board.app.loop.hw.ring.health
    assert h.dead_mask == 1 << 2 and h.reason[2] == 1             # DEAD_NO_SENSOR: the echo never rose
    assert board.app.loop.msg.range_cm[2] == RANGE_INVALID        # unknown on the wire, never free
    assert cmds[-1].sonar_dead == 1 << 2 and _flags(cmds) & P.FLAG_SONAR_DEAD


@pytest.mark.parametrize("fault,errno", [("nack", M.ENODEV), ("stuck", M.ETIMEDOUT)])
def test_i2c_nack_or_bus_stuck_low_flags_no_imu_and_the_loop_keeps_its_period(board, fault, errno):
    fly(board, 10)
    _o, cmds = fly(board, 30, lambda k: stimulus(k, elec={"i2c": fault}), k0=10)
    loop = board.app.loop
    d = board.diagnostics()
    assert _flags(cmds) & P.FLAG_NO_IMU and not loop.msg.imu_flags & P.IMU_VALID
    assert d["imu"]["i2c_errors"] > 0 and loop.hw.imu.last_errno == errno
    assert loop.overruns == 0 and loop.loops == 40 and loop.exceptions == 0
    _o, cmds = fly(board, 30, k0=40)                               # the chip answers again
    assert not _flags(cmds) & P.FLAG_NO_IMU


def test_magnetometer_nack_runs_6_axis(board):
    _o, cmds = fly(board, 30, lambda k: stimulus(k, elec={"i2c": "mag-nack"}))
    assert _flags(cmds) & P.FLAG_MAG_REJECTED and not board.app.loop.msg.imu_flags & P.IMU_MAG_VALID
    assert board.app.loop.msg.imu_flags & P.IMU_VALID


def test_gps_uart_noise_is_counted_and_heavy_noise_means_no_gps(board):
    _o, cmds = fly(board, 40, lambda k: stimulus(k, elec={"gps_noise_pm": 5}))
    d = board.diagnostics()
    assert d["models"]["gps_hit"] > 0 and d["gps"]["bad_checksum"] > 0
    assert not _flags(cmds) & P.FLAG_NO_GPS                        # most epochs still get through
    _o, cmds = fly(board, 60, lambda k: stimulus(k, elec={"gps_noise_pm": 200}), k0=40)
    assert _flags(cmds) & P.FLAG_NO_GPS                            # no good fix for 2 s: map hold


@pytest.mark.parametrize("glitch", ["drop", "extra"])
def test_ppm_glitches_are_rejected_without_losing_the_link(board, glitch):
    _o, cmds = fly(board, 40, lambda k: stimulus(k, elec={"ppm": glitch}))
    d = board.diagnostics()["ppm"]
    # a missing pulse merges two channels into a sync gap: both halves of that frame are bad
    assert d["frames_bad"] > 0 and d["bad_count"] > 0 and d["frames_ok"] > d["frames_bad"]
    assert not _flags(cmds) & P.FLAG_RC_LOST and cmds[-1].mode != P.MODE_FAILSAFE
    assert list(board.app.loop.msg.rc_us) == RC_ON                 # a bad frame never reaches the channels


def test_ppm_spike_shorter_than_the_glitch_filter_is_ignored(board):
    _o, cmds = fly(board, 40, lambda k: stimulus(k, elec={"ppm": "extra", "ppm_extra_us": 100}))
    d = board.diagnostics()["ppm"]
    assert d["glitches"] > 0 and d["frames_bad"] == 0


def test_ppm_signal_lost_means_failsafe(board):
    fly(board, 10)
    _o, cmds = fly(board, 30, lambda k: stimulus(k, rc_lost=1), k0=10)
    assert _flags(cmds) & P.FLAG_RC_LOST and cmds[-1].mode == P.MODE_FAILSAFE


# the --fault kinds of host/faults.py that act at a sensor, through the models (the frames-* kinds
# have no frame link to act on here; sonar-blind and sonar-stuck take longer than this test flies)
FAULTS = ("sonar-dead:5@2", "sonar-silent@2", "gps-loss@2", "gps-jump:20@2", "gps-far:300@2", "imu-nan@2",
          "imu-saturate@2", "imu-invalid@2", "rc-loss@2+3", "board-hang@2+2",
          # and the electrical ones (host.faults.PIN_KINDS) that show in COMMAND.flags
          "i2c-nack@2", "i2c-stuck@2", "mag-nack@2", "gps-noise:300@2")


def test_fault_kinds_reach_the_board_through_the_models(monkeypatch):
    from host import target_mpflight as T
    from host.sim import SimConfig, Simulator
    monkeypatch.setattr(T.MicroPythonFlightTarget, "runtime", "cpython")
    late = []
    for f in FAULTS:
        cfg = SimConfig(world="thesis", target="micropython-flight", seed=5, keep_history=False, faults=[f],
                        max_steps=110)
        fm = Simulator(cfg).run().metrics["faults"][0]
        if fm["detected_s"] is None or fm["detect_delay_s"] > 3.0:
            late.append((f, fm["detect_delay_s"]))
    assert not late, "faults not flagged within 3 s: %r" % late


def test_ppm_glitch_faults_never_lose_the_link_and_need_a_pin_target(monkeypatch):
    from host import target_mpflight as T
    from host.faults import FaultInjector, parse_faults
    from host.sim import SimConfig, Simulator
    monkeypatch.setattr(T.MicroPythonFlightTarget, "runtime", "cpython")
    inj = FaultInjector(parse_faults(["ppm-drop@1", "gps-noise:7@0+2", "i2c-stuck@3"]), None)
    assert inj.electrical(1.5) == {"ppm": "drop", "gps_noise_pm": 7} and inj.electrical(3) == {"ppm": "drop", "i2c": "stuck"}
    for f in ("ppm-drop@1", "ppm-extra@1"):
        m = Simulator(SimConfig(world="thesis", target="micropython-flight", seed=5, keep_history=False,
                                faults=[f], max_steps=80)).run().metrics
        assert m["end_reason"] == "max_steps" and m["modes"]["failsafe"] <= 1, (f, m["modes"])  # only the first step's
    with pytest.raises(ValueError, match="acts at a board's pins"):
        Simulator(SimConfig(world="thesis", target="inprocess", faults=["i2c-nack@1"]))
