"""The simulated Arduino Mega over its pseudo-terminal: the avr-sim host target in the closed loop,
the board's sensor watchdog, and the FLIGHT firmware's own 20 Hz loop."""
import struct
import time

import pytest

from shared_algos import protocol as P
from avrsim import sim

BOARD_TO_HOST = sim.BOARD_TO_HOST


@pytest.fixture(scope="module")
def built():
    sim.build(("hil", "flight"))


frames_until = sim.frames_until


def test_closed_loop_on_avr_sim_matches_inprocess(built):
    """The same flight (seeded) with the AVR firmware in simavr and with the Python board. The two
    boards read different clocks (the in-process board the host's simulated time, the simulated
    AVR its own micros(), paced to the wall clock), so the time-based bookkeeping (sonar
    staleness, GPS timeout) may differ now and then; exact step-for-step equality is checked by
    test_avr_equivalence.py::test_endpoint_replays_thesis_flight with the clock held equal."""
    from host.sim import SimConfig, run_sim
    runs = {}
    for target in ("inprocess", "avr-sim"):
        # the AVR board runs its compiled configuration (the defaults: no site declination); the
        # host would configure the in-process board for the site, so pin it to the same settings
        over = {"ahrs.declination_deg": 0.0} if target == "inprocess" else {}
        r = run_sim(SimConfig(world="thesis", target=target, max_steps=150, keep_history=True,
                              board_overrides=over))
        runs[target] = r
    a, b = runs["inprocess"], runs["avr-sim"]
    assert b.metrics["end_reason"] == a.metrics["end_reason"]
    assert b.metrics["link"]["commands_lost"] == 0
    assert b.metrics["board"]["board_kind"] == P.BOARD_AVR
    n = len(a.history["out_us"])
    assert len(b.history["out_us"]) == n
    first_diff = next((k for k in range(n) if b.history["out_us"][k] != a.history["out_us"][k]
                       or b.history["mode"][k] != a.history["mode"][k]), n)
    if first_diff < n:
        # a divergence must start with a clock-driven flag (a sonar gone stale, the GPS timing)
        clock_flags = P.FLAG_SONAR_DEAD | P.FLAG_NO_GPS | P.FLAG_GPS_REJECTED | P.FLAG_SENSOR_STALE
        j = next(k for k in range(n) if b.history["flags"][k] != a.history["flags"][k])
        assert j <= first_diff and (b.history["flags"][j] ^ a.history["flags"][j]) & clock_flags, \
            "step %d: the AVR differs from the Python board without a clock-driven cause" % first_diff
    assert first_diff >= 10
    assert b.metrics["collisions"] == a.metrics["collisions"] == 0
    assert b.metrics["modes"]["steer"] > 0   # avoidance happened on the AVR


def test_watchdog_hovers_when_sensor_frames_stop(built):
    with sim.PtyBoard(sim.elf("hil")) as board:
        ser = board.serial
        ser.write(P.frame(P.MSG_PING, 0, struct.pack("<I", 99)))
        dec = P.Decoder(accept=BOARD_TO_HOST, buffer_len=1 << 16)
        got = frames_until(ser, P.MSG_HELLO, 5.0, dec)
        hello = [m for m in got if m.msg_type == P.MSG_HELLO][0]
        assert hello.token == 99 and hello.board_kind == P.BOARD_AVR and hello.sonar_count == P.SONARS
        # no SENSOR frame: after watchdog_timeout_us (200 ms) hover COMMANDs, 100 ms apart
        t0 = time.monotonic()
        got = frames_until(ser, P.MSG_COMMAND, 3.0, dec)
        cmd = [m for m in got if m.msg_type == P.MSG_COMMAND][0]
        assert cmd.flags & P.FLAG_SENSOR_STALE and cmd.mode == P.MODE_HOVER
        assert cmd.out_us[1:] == [1508, 1508, 1508]   # neutral roll, pitch, yaw (eq. 4.7 centre)
        assert time.monotonic() - t0 < 5.0
        ser.write(P.frame(P.MSG_REQUEST, 1, bytes([P.REQ_STATUS])))
        st = [m for m in frames_until(ser, P.MSG_STATUS, 3.0, dec) if m.msg_type == P.MSG_STATUS][0]
        assert st.watchdog_trips == 1 and st.frames_ok == 2


def test_flight_firmware_runs_its_own_loop(built):
    """FLIGHT: the drivers feed the pipeline at 20 Hz; with no receiver attached the RC is lost
    (failsafe), and a SENSOR frame from the link is an unknown type to it (its sensors are at its
    pins): an ERROR, never a COMMAND."""
    with sim.PtyBoard(sim.elf("flight")) as board:
        ser = board.serial
        dec = P.Decoder(accept=BOARD_TO_HOST, buffer_len=1 << 16)
        ser.write(P.frame(P.MSG_PING, 0, struct.pack("<I", 5)))
        frames_until(ser, P.MSG_HELLO, 5.0, dec)
        # the loop runs by itself: steps pile up (20 per simulated second) without any SENSOR frame
        t_end = time.monotonic() + 15.0
        loops = []
        sent = 1   # the PING
        while time.monotonic() < t_end and (not loops or loops[-1].loops < 10):
            time.sleep(0.25)
            ser.write(P.frame(P.MSG_REQUEST, 1, bytes([P.REQ_TIMING])))
            sent += 1
            loops += [m for m in frames_until(ser, P.MSG_TIMING, 5.0, dec) if m.msg_type == P.MSG_TIMING]
        t = loops[-1]
        assert t.loops >= 10 and t.loops > loops[0].loops, [m.loops for m in loops]
        assert t.unit == P.TIMING_CYCLES and 0 < t.stage[5] < 16000000 // 20   # a step fits its 50 ms slot
        ser.write(P.frame(P.MSG_SENSOR, 2, bytes(P.PAYLOAD_LEN[P.MSG_SENSOR])))
        ser.write(P.frame(P.MSG_REQUEST, 3, bytes([P.REQ_STATUS])))
        got = frames_until(ser, P.MSG_STATUS, 3.0, dec)
        assert not [m for m in got if m.msg_type == P.MSG_COMMAND]   # no reply to the SENSOR frame
        assert [m.code for m in got if m.msg_type == P.MSG_ERROR] == [P.ERR_UNKNOWN_TYPE]
        st = [m for m in got if m.msg_type == P.MSG_STATUS][0]
        assert st.frames_ok == sent + 1 and st.unknown_type == 1   # + the REQUEST; the SENSOR refused


def test_literal_firmware_answers_slowly(built):
    """The literal build (the thesis's method: floats, atan2/sqrt per cell, every step) speaks the
    same protocol, says so in HELLO, and its step costs far more cycles than the optimised one."""
    sim.build(("hil",))
    from host.record import record_flight
    frames, _ep, _m = record_flight("thesis", max_steps=12)
    steps = {}
    for name, kind in (("hil", P.BOARD_AVR), ("hil_literal", P.BOARD_AVR_LITERAL)):
        with sim.PtyBoard(sim.elf(name), timeout_s=5.0) as board:
            ser = board.serial
            dec = P.Decoder(accept=BOARD_TO_HOST, buffer_len=1 << 16)
            ser.write(P.frame(P.MSG_PING, 0, struct.pack("<I", 1)))
            hello = [m for m in frames_until(ser, P.MSG_HELLO, 5.0, dec) if m.msg_type == P.MSG_HELLO][0]
            assert hello.board_kind == kind
            for f, _now in frames[:10]:
                t_us = struct.unpack("<I", f[P.HEADER_LEN:P.HEADER_LEN + 4])[0]
                ser.write(f)
                t_end = time.monotonic() + 10.0
                while time.monotonic() < t_end:   # the answer, not a watchdog hover
                    got = frames_until(ser, P.MSG_COMMAND, 10.0, dec)
                    if any(m.msg_type == P.MSG_COMMAND and m.t_us == t_us for m in got):
                        break
            ser.write(P.frame(P.MSG_REQUEST, 1, bytes([P.REQ_TIMING])))
            t = [m for m in frames_until(ser, P.MSG_TIMING, 5.0, dec) if m.msg_type == P.MSG_TIMING][-1]
            assert t.loops == 10 and t.unit == P.TIMING_CYCLES
            steps[name] = t.stage[5]
    assert steps["hil_literal"] > 10 * steps["hil"], steps


def test_avr_sim_refuses_settings_it_was_not_built_with():
    """The firmware's settings are compiled in: a host asking for others gets an error that says
    how to build them, never a board silently running something else."""
    from host.targets import TargetError, TargetOptions, create_target
    t = create_target("avr-sim", TargetOptions(board_overrides={"vfh.window_cm": 0}))
    with pytest.raises(TargetError, match="vfh.window_cm=0.*gen_params_cpp"):
        t._check_settings()
    # settings equal to the compiled ones are fine
    same = create_target("avr-sim", TargetOptions(board_overrides={"ahrs.declination_deg": 0.0}))
    same._check_settings()
