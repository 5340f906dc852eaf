"""The FLIGHT firmware at its pins (avrsim/flight_harness.c, avrsim/flight.py): its drivers meet
the peripheral models (echo timing with group firing, the MPU-9250/AK8963 over TWI, NEO-6M
sentences on UART1, PPM, servo capture), the C models match their Python twins (host/periph.py)
on the same inputs, and a short closed-loop flight runs on the avr-flight target."""
import pytest

from avrsim import flight, sim
from shared_algos import protocol as P
from shared_algos.sonar_layout import RANGE_INVALID, RANGE_NO_ECHO

CYC_PER_US = sim.F_CPU_HZ // 1000000
STEP_CYCLES = 50000 * CYC_PER_US      # the FLIGHT loop's 20 Hz period
SERVO_TOLERANCE_US = 5                # issue 15: a servo pulse within 5 us of what the firmware meant
RANGE_TOLERANCE_CM = 2                # issue 15: echo range error at most 2 cm
STICKS_US = [1100, 1508, 1508, 1508, 1900, 1500, 1500, 1500]   # throttle low, centred, avoid on


def quiet_truth():
    """A level board, every sonar seeing something, a GPS fix, the pilot's sticks."""
    t = flight.PinTruth()
    t.range_cm = [90 + 23 * i for i in range(len(t.range_cm))]
    t.range_cm[3] = RANGE_NO_ECHO            # nothing in range: the 38 ms pulse
    t.accel = [12, -30, 4096]                # 1 g at +-8 g
    t.gyro = [5, -3, 2]
    t.mag = [210, -35, -380]
    t.lat_e7, t.lon_e7, t.fix, t.sats = 249681234, 1211955555, True, 9
    t.speed_cm_s, t.course_cdeg = 150, 9000
    t.rc_us = list(STICKS_US)
    return t


def parse_events(path):
    ev = {}
    for line in open(path):
        p = line.split()
        ev.setdefault(p[0], []).append(p[1:])
    return ev


def fly(tmp_path, truth, seconds, change=None, name="ev"):
    """Run the board ``seconds`` of simulated time in 50 ms periods; ``change(t_s, truth)`` may
    edit the truth before each period. Returns (reports, events)."""
    path = str(tmp_path / (name + ".txt"))
    reps = []
    with flight.FlightBoard(events=path) as board:
        for k in range(int(round(seconds * 20))):
            if change is not None:
                change(k / 20.0, truth)
            board.set_truth(truth)
            reps.append(board.run(50000))
    return reps, parse_events(path)


@pytest.fixture(scope="module")
def quiet_run(tmp_path_factory):
    sim.build(("flight",))
    return fly(tmp_path_factory.mktemp("pins"), quiet_truth(), 3.0)


def steps(ev):
    return [(int(b), int(e), int(m), int(f), [int(x) for x in o]) for b, e, m, f, *o in ev["STEP"]]


def test_echo_ranges_read_back_with_every_interrupt_active(quiet_run):
    """Each fresh reading the firmware took equals the range its echo pulse encoded, to 2 cm,
    with the UART, TWI, timer and TELEM interrupts running (group 0 fires ten sonars at once)."""
    _reps, ev = quiet_run
    rows = [(int(i), int(meas), int(model)) for i, meas, model in ev["RANGE"]]
    assert len(rows) >= 150
    for i, meas, model in rows:
        if model == -1:
            assert meas == RANGE_NO_ECHO, "sonar %d: the 38 ms no-echo pulse read as %d cm" % (i, meas)
        else:
            assert abs(meas - model) <= RANGE_TOLERANCE_CM, "sonar %d read %d cm for %d cm" % (i, meas, model)
    assert {i for i, _m, _c in rows} == set(range(11))   # the MB1240 (A5) included
    echo = ev["ECHO"]
    assert all(int(fall) > int(rise) > int(tf) for _i, _tr, tf, rise, fall, _cm in echo)


def test_servo_pulses_are_what_the_firmware_meant(quiet_run):
    """Every captured pulse on the four outputs is within 5 us of the step's Outputs.out_us
    (the latest step before the pulse started)."""
    reps, ev = quiet_run
    st = steps(ev)
    assert len(st) >= 55
    checked = 0
    for k, rise, fall, w100 in ev["SERVO"]:
        rise = int(rise)
        before = [s for s in st if s[1] < rise]
        if not before:
            continue
        meant = [before[-1][4][int(k)]]
        after = [s for s in st if rise <= s[1] < rise + 2000]   # an OCR written just before the mark
        meant += [s[4][int(k)] for s in after]
        assert min(abs(int(w100) / 100.0 - m) for m in meant) <= SERVO_TOLERANCE_US
        checked += 1
    assert checked >= 4 * 120
    assert reps[-1].servo_pulses[0] >= 140   # 50 Hz on every output


def test_sensors_reach_the_pipeline(quiet_run):
    """With everything attached no input is flagged missing: the IMU answered on TWI, the GPS
    sentences parsed, the PPM frames decoded."""
    _reps, ev = quiet_run
    st = steps(ev)
    missing = P.FLAG_NO_IMU | P.FLAG_NO_GPS | P.FLAG_RC_LOST | P.FLAG_SENSOR_STALE
    late = [s for s in st if s[0] > 1.0 * sim.F_CPU_HZ]
    assert late and all(s[3] & missing == 0 for s in late), [hex(s[3]) for s in late[:5]]
    assert {s[2] for s in late} <= {P.MODE_PASSTHROUGH, P.MODE_STEER}   # flying: no hover, no failsafe


def test_loop_period_and_jitter(quiet_run):
    _reps, ev = quiet_run
    begins = [s[0] for s in steps(ev)]
    periods = [b - a for a, b in zip(begins, begins[1:])]
    assert abs(sum(periods) / len(periods) - STEP_CYCLES) < 0.01 * STEP_CYCLES
    assert max(abs(p - STEP_CYCLES) for p in periods) < 2000 * CYC_PER_US   # < 2 ms late or early


# -- the C models against their Python twins (host/periph.py), on the same inputs

def test_sonar_models_match_the_python_twins(quiet_run):
    from host import periph
    _reps, ev = quiet_run
    truth = quiet_truth()
    for i, tr, tf, rise, fall, cm in ev["ECHO"]:
        i, tr, tf, rise, fall = int(i), int(tr), int(tf), int(rise), int(fall)
        model = periph.mb1240_pulse if i == 5 else periph.hcsr04_echo   # A5 is the MB1240
        # the MB1240 times its pulse from RX's rise, the HC-SR04 from the trigger's fall
        want = model(truth.range_cm[i], (tr if i == 5 else tf) // CYC_PER_US, (tf - tr) // CYC_PER_US)
        assert want is not None
        assert (rise // CYC_PER_US, (fall - rise) // CYC_PER_US) == want, "sonar %d" % i


def test_nmea_bytes_match_the_python_twin(quiet_run):
    from host import periph
    _reps, ev = quiet_run
    assert len(ev["NMEA"]) >= 14
    for _cyc, utc_ms, fix, lat, lon, sats, speed, course, hexbytes in ev["NMEA"]:
        f = periph.GpsFix(int(lat), int(lon), P.GPS_FIX_3D if int(fix) else P.GPS_NO_FIX, int(sats), int(speed),
                          int(course))
        assert bytes.fromhex(hexbytes) == periph.neo6m_burst(f, int(utc_ms))


def test_ppm_frames_match_the_python_twin(quiet_run):
    from host import periph
    _reps, ev = quiet_run
    assert len(ev["PPM"]) >= 120
    for _cyc, length, *rises in ev["PPM"]:
        edges, want_len = periph.ppm_frame(STICKS_US, 0)
        assert [int(r) for r in rises] == [t for t, lv in edges if lv] and int(length) == want_len


def test_imu_registers_match_the_python_twins(quiet_run):
    """The firmware's own TWI traffic (probe, configuration, fuse ROM, bursts), replayed byte by
    byte on host.periph's register files at the same times: every byte read is the same."""
    from host import periph
    _reps, ev = quiet_run
    truth = quiet_truth()
    now = [0]
    mpu = periph.Mpu9250Regs()
    ak = periph.Ak8963Regs(mpu, asa=flight.MODEL_ASA, now_us=lambda: now[0])
    mpu.set_sample(truth.gyro, truth.accel, truth.gyro_fs, truth.accel_fs)
    ak.set_field(truth.mag)
    chips = {periph.MPU_ADDR: mpu, periph.AK_ADDR: ak}
    reads = 0
    for cyc, addr, op, reg, byte in ev["TWI"]:
        now[0] = int(cyc) // CYC_PER_US
        chip = chips[int(addr, 16)]
        if op == "W":
            chip.write(int(reg, 16), bytes([int(byte, 16)]))
        else:
            assert chip.read(int(reg, 16), 1)[0] == int(byte, 16), "%s reg %s at cycle %s" % (addr, reg, cyc)
            reads += 1
    assert reads > 500
    assert mpu.fs_codes() == (3, 2) and mpu.bypass and ak.mode == 0x16


# -- electrical faults at the pins: flagged, and the loop keeps its period

def _after(ev, t_s):
    return [s for s in steps(ev) if s[0] > t_s * sim.F_CPU_HZ]


def _faulted(tmp_path, name, apply, at_s=1.0, seconds=3.0):
    def change(t_s, truth):
        if t_s >= at_s:
            apply(truth)
    _reps, ev = fly(tmp_path, quiet_truth(), seconds, change, name)
    begins = [s[0] for s in steps(ev)]
    periods = [b - a for a, b in zip(begins, begins[1:])]
    assert max(abs(p - STEP_CYCLES) for p in periods) < 2000 * CYC_PER_US, "%s: the loop lost its period" % name
    return ev


def _set_range(i, v):
    def apply(t):
        t.range_cm[i] = v
    return apply


def _ppm(drop=flight.PPM_NO_DROP, extra_us=0, lost=False):
    def apply(t):
        t.ppm_drop, t.ppm_extra_us = drop, extra_us
        if lost:
            t.rc_us = [0] * 8
    return apply


def _imu_nack(t):
    t.mpu_nack = True


def _gps_noise(t):
    t.gps_noise_permille = 1000


# (fault, what it does to the truth from 1 s, the flag docs/safety.md gives it, when it must show)
@pytest.mark.parametrize("name,apply,flag,by_s", [
    ("dead-sonar", _set_range(2, RANGE_INVALID), P.FLAG_SONAR_DEAD, 2.5),
    ("i2c-nack", _imu_nack, P.FLAG_NO_IMU, 1.5),
    ("gps-noise", _gps_noise, P.FLAG_NO_GPS, 3.3),   # no accepted fix for gps_timeout_us = 2 s
    ("ppm-lost", _ppm(lost=True), P.FLAG_RC_LOST, 1.8),
    # a pulse missing from every frame: 1508 + 1508 us passes for a sync gap (shared_algos.ppm)
    ("ppm-missing-pulse", _ppm(drop=3), P.FLAG_RC_LOST, 1.8),
    ("ppm-extra-pulse", _ppm(extra_us=700), P.FLAG_RC_LOST | P.FLAG_RC_OUT_OF_CAL, 1.8),
])
def test_electrical_fault_is_flagged(tmp_path, name, apply, flag, by_s):
    ev = _faulted(tmp_path, name, apply, seconds=by_s + 0.5)
    before = [s for s in steps(ev) if 0.6 * sim.F_CPU_HZ < s[0] < 1.0 * sim.F_CPU_HZ]
    assert before and all(s[3] & flag == 0 for s in before), name
    assert _after(ev, by_s) and all(s[3] & flag for s in _after(ev, by_s)), \
        "%s not flagged: %s" % (name, [hex(s[3]) for s in _after(ev, by_s)][:4])
    if name.startswith("ppm-"):   # docs/safety.md: RC lost or implausible -> failsafe
        assert all(s[2] == P.MODE_FAILSAFE for s in _after(ev, by_s))
    if name == "dead-sonar":
        assert all(int(i) != 2 for i, *_r in ev["ECHO"][-40:])   # no pulse at all
    if name.startswith("ppm-") and name != "ppm-lost":
        from host import periph
        kw = {"drop": 3} if "missing" in name else {"extra_us": 700}
        edges, _n = periph.ppm_frame(STICKS_US, 0, **kw)
        assert [int(r) for r in ev["PPM"][-1][2:]] == [t for t, lv in edges if lv]
    if name == "gps-noise":
        from host import periph
        sent = b"".join(bytes.fromhex(h[0]) for h in ev["U1"][5:8] if h)
        clean = b"".join(bytes.fromhex(h[-1]) for h in ev["NMEA"][4:7])
        assert sent != clean and len(sent) == len(clean)   # every byte hit: a bit flipped in each
        assert all(bin(a ^ b).count("1") == 1 for a, b in zip(sent, clean))
        assert periph.corrupt_bytes(clean, 1000, periph.Xorshift32(1))[1] == len(clean)


# -- the avr-flight target in the closed loop

def test_avr_flight_target_flies_and_forwards_telem():
    """Six seconds of the thesis world on avr-flight: the vehicle flies on the captured servo
    pulses, the board answers PING/FENCE/REQUEST on UART0, and its TELEM bytes reach
    --board-mavlink-out, where pymavlink decodes every frame at the configured rates."""
    import socket
    import threading
    from pymavlink.dialects.v20 import common as mavlink2
    from shared_algos import mavlink as M
    from host.sim import SimConfig, run_sim
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    port = sock.getsockname()[1]
    got = bytearray()
    done = threading.Event()

    def listen():
        while not done.is_set():
            try:
                got.extend(sock.recv(65536))
            except socket.timeout:
                pass
    th = threading.Thread(target=listen)
    th.start()
    try:
        r = run_sim(SimConfig(world="thesis", target="avr-flight", max_steps=130, keep_history=True,
                              board_mavlink_out="udpout:127.0.0.1:%d" % port))
    finally:
        done.set()
        th.join()
        sock.close()
    m = r.metrics
    assert m["end_reason"] == "max_steps", m["failure"]
    assert m["board"]["board_kind"] == P.BOARD_AVR and m["fence"]["enabled"] == 1
    assert m["link"]["commands_lost"] == 0 and min(m["link"]["servo_pulses"]) >= 300
    assert m["modes"]["passthrough"] + m["modes"]["steer"] >= 100
    # the throttle passes through: the PPM link's jitter and micros()' 4 us steps apart
    assert abs(r.history["out_us"][-1][0] - r.history["pilot_us"][-1][0]) <= 5
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = False
    frames = mav.parse_buffer(bytes(got)) or []
    assert mav.total_receive_errors == 0 and len(got) == m["link"]["telem_bytes"]
    seqs = [f.get_seq() for f in frames]
    assert seqs == [k & 0xFF for k in range(len(frames))], "TELEM frames lost or out of order"
    od = [f for f in frames if f.get_type() == "OBSTACLE_DISTANCE"]
    ds = [f for f in frames if f.get_type() == "DISTANCE_SENSOR"]
    span_s = (od[-1].time_usec - od[0].time_usec) / 1e6
    assert abs((len(od) - 1) / span_s - M.TELEM_RATE_HZ) <= 0.1 * M.TELEM_RATE_HZ
    # a HEARTBEAT carries no time: it is dated by the OBSTACLE_DISTANCE before it (100 ms apart)
    hb_us, last_us = [], None
    for f in frames:
        if f.get_type() == "OBSTACLE_DISTANCE":
            last_us = f.time_usec
        elif f.get_type() == "HEARTBEAT" and last_us is not None:
            hb_us.append(last_us)
    assert len(hb_us) >= 4
    hb_hz = (len(hb_us) - 1) / ((hb_us[-1] - hb_us[0]) / 1e6)
    assert abs(hb_hz - M.TELEM_HEARTBEAT_HZ) <= 0.1 * M.TELEM_HEARTBEAT_HZ, hb_hz
    assert ds and {d.id for d in ds} <= set(range(11))


def test_fault_kinds_reach_avr_flight_through_the_pins():
    """--fault kinds in a closed-loop flight: a dead sonar (no echo pulse), an MPU-9250 that does
    not acknowledge (i2c-nack, a pin kind) and GPS line noise are each flagged by the firmware."""
    from host.sim import SimConfig, run_sim
    r = run_sim(SimConfig(world="thesis", target="avr-flight", max_steps=100, keep_history=False,
                          faults=["sonar-dead:2@1", "i2c-nack@1", "gps-noise:1000@1"]))
    m = r.metrics
    assert m["end_reason"] == "max_steps", m["failure"]
    got = {f["kind"]: f["detected_s"] for f in m["faults"]}
    assert set(got) == {"sonar-dead", "i2c-nack", "gps-noise"}
    assert all(t is not None and 1.0 <= t <= 4.5 for t in got.values()), got


def test_measurements_meet_the_targets_with_busy_inputs():
    """host.avr_flight_bench on 3 s of changing ranges, sticks, IMU and GPS: every figure within
    its issue-15 target (range p99 <= 2 cm, servo <= 5 us, SRAM <= 3072 B, TELEM rates 10 %)."""
    from host import avr_flight_bench as B
    r = B.measure(seconds=3.0, seed=7)
    assert B.failures(r) == []
    assert r["range_error_cm"]["n"] >= 150 and r["servo"]["pulses"] >= 500
    assert r["loop"]["steps"] >= 55 and r["stack_bytes"] and r["stack_bytes"] < 8192 - r["sram_bytes"]
