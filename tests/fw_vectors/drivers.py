"""Driver scenarios (see fw_vectors/__init__.py)."""
import machine
from machine import Pin, FakeClock, I2C, UART


def _fresh_clock(start_us=1000):
    c = FakeClock(start_us)
    machine.set_clock(c)
    return c


def _err(fn):
    """Run fn; return the exception's class name and message (or None)."""
    try:
        fn()
    except Exception as e:  # noqa: BLE001
        return [type(e).__name__, str(e)]
    return None


# ------------------------------------------------------------------------------------ HC-SR04

def scenario_hcsr04_blocking():
    from drivers.hcsr04 import HCSR04, SonarTrigger, REASONS
    clock = _fresh_clock()
    trig_pin = Pin(100)
    echo = Pin(101)
    trig = SonarTrigger(trig_pin, clock)
    s = HCSR04(echo, trig, max_cm=400, clock=clock, irq=False)
    out = {"timeout_us": s.timeout_us}
    cases = [(450, 1160), (450, 23200), (450, 23300), (450, None), (None, None), (450, 10), (450, 29), (450, 87)]
    res = []
    for wait, width in cases:
        echo._script_pulse(wait, width)
        t0 = clock.now_us
        r = s.measure_cm()
        res.append([r, REASONS[s.last_reason], clock.now_us - t0])
    out["results"] = res
    out["no_sensor"] = s.no_sensor
    # the trigger pulse: low, then high for exactly 10 us
    e = trig_pin.edges[:2]
    out["trigger_high_us"] = e[1][0] - e[0][0]
    out["trigger_levels"] = [e[0][1], e[1][1]]
    out["fired"] = trig.fired
    out["bad_max"] = _err(lambda: HCSR04(Pin(102), max_cm=1000, clock=clock))
    return out


def scenario_hcsr04_group():
    """Three sonars on one trigger line, timed by their echo IRQs."""
    from drivers.hcsr04 import HCSR04, SonarTrigger, REASONS
    clock = _fresh_clock()
    trig = SonarTrigger(Pin(110), clock)
    pins = [Pin(111), Pin(112), Pin(113)]
    s = [HCSR04(p, max_cm=400, clock=clock) for p in pins]
    now = clock.ticks_us()
    for x in s:
        x.arm(now)
    trig.pulse()
    # sonar 0: echo rises 500 us later, 150 cm (8700 us)
    clock.advance_us(500)
    pins[0]._drive(1)
    pins[1]._drive(1)          # sonar 1 rises too but never falls (no echo, held high)
    clock.advance_us(8700)
    pins[0]._drive(0)
    early = [x.result_cm(clock.ticks_us()) for x in s]
    early_reasons = [REASONS[x.last_reason] for x in s]
    clock.advance_us(60000 - 9200)
    t = clock.ticks_us()
    late = [x.result_cm(t) for x in s]
    late_reasons = [REASONS[x.last_reason] for x in s]
    # next cycle: stray edges before arm() do not count; a glitchy second rise after DONE is ignored
    pins[1]._drive(0)
    now = clock.ticks_us()
    for x in s:
        x.arm(now)
    trig.pulse()
    clock.advance_us(400)
    pins[2]._drive(1)
    clock.advance_us(580)
    pins[2]._drive(0)          # 10 cm
    clock.advance_us(100)
    pins[2]._drive(1)          # a second echo (multipath) after the first: ignored
    clock.advance_us(300)
    pins[2]._drive(0)
    clock.advance_us(59000)
    second = [x.result_cm(clock.ticks_us()) for x in s]
    return {"early": early, "early_reasons": early_reasons, "late": late, "late_reasons": late_reasons,
            "second": second, "irq_calls": [p.irq_calls for p in pins], "no_sensor": [x.no_sensor for x in s]}


def scenario_mb1240():
    from drivers.mb1240 import MB1240, REASONS
    clock = _fresh_clock()
    pw = Pin(120)
    rx = Pin(121)
    m = MB1240(pw, rx, clock=clock)
    out = {}
    out["before_any"] = [m.read_cm(clock.ticks_us()), REASONS[m.last_reason]]
    res = []
    for width in (5800, 765 * 58, 10 * 58, 44 * 58 + 20):
        clock.advance_us(50000)
        pw._drive(1)
        clock.advance_us(width)
        pw._drive(0)
        res.append([m.read_cm(clock.ticks_us()), REASONS[m.last_reason], m.fresh(), m.fresh()])
    out["readings"] = res
    clock.advance_us(260000)
    out["stale"] = [m.read_cm(clock.ticks_us()), REASONS[m.last_reason]]
    m.trigger()
    out["rx_edges"] = [[e[1]] for e in rx.edges]
    out["rx_high_us"] = rx.edges[1][0] - rx.edges[0][0]
    out["bad_stale"] = _err(lambda: MB1240(Pin(122), stale_ms=10, clock=clock))
    return out


# ------------------------------------------------------------------------------- MPU-9250/AK8963

def _imu_bus(who=0x71, asa=(176, 128, 64), wia=0x48, with_ak=True):
    from fakes.mpu9250_fake import FakeMPU9250, FakeAK8963
    I2C.detach_all()
    mpu = FakeMPU9250(who)
    I2C.attach(0x68, mpu)
    ak = None
    if with_ak:
        ak = FakeAK8963(mpu, asa=asa, wia=wia)
        I2C.attach(0x0C, ak)
    return I2C(0), mpu, ak


def scenario_mpu9250():
    from drivers.mpu9250 import MPU9250, ERROR_NAMES
    clock = _fresh_clock()
    out = {}
    i2c, mpu, ak = _imu_bus()
    imu = MPU9250(i2c, gyro_fs_code=3, accel_fs_code=2, gyro_offset=(10, -20, 5),
                  accel_offset=(0, 0, 100), mag_offset=(1, 2, 3), clock=clock)
    out["regs"] = {"gyro_config": mpu.regs[0x1B], "accel_config": mpu.regs[0x1C], "config": mpu.regs[0x1A],
                   "int_pin_cfg": mpu.regs[0x37], "user_ctrl": mpu.regs[0x6A], "pwr_mgmt_1": mpu.regs[0x6B]}
    out["reset_written"] = [0x6B, 0x80] in [list(w) for w in mpu.writes]
    out["ak_modes"] = list(ak.modes)
    out["asa"] = list(imu.ak.asa)
    out["imu_flags_fs"] = imu.imu_flags_fs
    mpu.set_sample((100, -200, 4096 + 100), (-32768, 32767, 0))
    ak.set_sample(1000, -1000, 32000)
    ok = imu.read()
    out["read1"] = [ok, list(imu.accel), list(imu.gyro), list(imu.mag), imu.mag_valid]
    # no new magnetometer sample: the last one is held a few reads, then invalid
    held = []
    for _ in range(5):
        imu.read()
        held.append(imu.mag_valid)
    out["mag_held"] = held
    # overflow (HOFL): dropped and counted
    ak.set_sample(5, 5, 5, overflow=True)
    imu.read()
    out["hofl"] = [imu.mag_valid, imu.mag_overflows, ERROR_NAMES[imu.last_error]]
    # an I2C error in the middle of the accel/gyro burst
    mpu.fail_after = 0
    ok = imu.read()
    out["i2c_fault"] = [ok, imu.valid, imu.mag_valid, imu.errors, imu.i2c_errors, ERROR_NAMES[imu.last_error],
                        imu.last_errno, imu.consecutive_errors]
    ak.set_sample(0, 0, 0)
    ok = imu.read()
    out["after_fault"] = [ok, imu.valid, imu.mag_valid, imu.consecutive_errors]
    # an I2C error on the magnetometer only: accel/gyro still good
    ak.set_sample(1, 1, 1)
    ak.fail_after = 1          # ST1 read succeeds, the data burst fails
    ok = imu.read()
    out["mag_fault"] = [ok, imu.valid, imu.mag_valid, ERROR_NAMES[imu.last_error]]
    # a brown-out: the chip resets; the periodic check notices, no samples until reinit()
    from drivers.mpu9250 import CHECK_EVERY
    mpu.power_cycle()
    oks = [imu.read() for _ in range(CHECK_EVERY)]
    out["brownout"] = [oks.count(True) > 0, oks[-1], imu.config_lost, imu.needs_reinit,
                       ERROR_NAMES[imu.last_error]]
    imu.reinit()
    mpu.set_sample((1, 2, 3), (4, 5, 6))
    ak.set_sample(7, 8, 9)
    out["after_reinit"] = [imu.read(), imu.config_lost, imu.needs_reinit, mpu.regs[0x1B], imu.reinits,
                           imu.mag_valid]
    # WHO_AM_I mismatch, chip missing, AK8963 missing, bad config
    i2c, mpu, ak = _imu_bus(who=0x70)
    out["who_am_i_wrong"] = _err(lambda: MPU9250(i2c, clock=clock))
    I2C.detach_all()
    out["missing"] = _err(lambda: MPU9250(I2C(0), clock=clock))
    i2c, mpu, ak = _imu_bus(with_ak=False)
    imu = MPU9250(i2c, clock=clock)
    out["no_mag"] = [imu.mag_ok, imu.mag_error is not None]
    mpu.set_sample((1, 2, 3), (4, 5, 6))
    out["no_mag_read"] = [imu.read(), imu.mag_valid]
    i2c, mpu, ak = _imu_bus(wia=0x00)
    imu = MPU9250(i2c, clock=clock)
    out["ak_wrong_wia"] = [imu.mag_ok, imu.mag_error]
    i2c, mpu, ak = _imu_bus()
    out["bad_fs"] = _err(lambda: MPU9250(i2c, gyro_fs_code=4, clock=clock))
    out["bad_offset"] = _err(lambda: MPU9250(i2c, accel_offset=(1, 2), clock=clock))
    out["mpu9255"] = _err(lambda: MPU9250(_imu_bus(who=0x73)[0], clock=clock))
    return out


# ------------------------------------------------------------------------------------- NEO-6M

UBLOX_GGA = b"$GPGGA,092725.00,4717.11399,N,00833.91590,E,1,08,1.01,499.6,M,48.0,M,,*5B\r\n"
UBLOX_RMC = b"$GPRMC,083559.00,A,4717.11437,N,00833.91522,E,0.004,77.52,091202,,,A*57\r\n"
NMEA_GGA = b"$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n"
NMEA_RMC = b"$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A\r\n"
SIRF_GGA_W = b"$GPGGA,161229.487,3723.2475,N,12158.3416,W,1,07,1.0,9.0,M,,,,0000*18\r\n"
GSV = b"$GPGSV,3,1,11,03,03,111,00,04,15,270,00,06,01,010,00,13,06,292,00*74\r\n"


def _cs(body):
    c = 0
    for b in body:
        c ^= b
    return b"$" + body + b"*" + ("%02X" % c).encode() + b"\r\n"


def _snap(p):
    return [p.lat_e7, p.lon_e7, p.fix, p.sats, p.seq, p.quality]


def scenario_nmea():
    from drivers.neo6m import NMEAParser, REASONS
    out = {}
    p = NMEAParser()
    p.feed(UBLOX_RMC)
    p.feed(UBLOX_GGA)
    out["ublox"] = _snap(p) + [p.speed_cm_s, p.course_cdeg, p.hdop_x100, p.alt_cm, p.utc_hhmmss]
    p = NMEAParser()
    # byte by byte through a UART, in small reads
    u = UART(1, rxbuf=1024)
    u._inject(NMEA_RMC + NMEA_GGA + GSV + SIRF_GGA_W)
    n = 0
    while u.any():
        n += p.poll(u, max_bytes=16)
    out["classic"] = [n] + _snap(p) + [p.speed_cm_s, p.course_cdeg, p.ignored]
    out["west"] = [p.lat_e7, p.lon_e7, p.sats]
    # bad input: each rejected with its reason, the parser keeps going
    p = NMEAParser()
    bad = bytearray(UBLOX_GGA)
    bad[20] = ord("9") if bad[20] != ord("9") else ord("8")      # one digit changed
    p.feed(bytes(bad))
    r1 = REASONS[p.last_reason]
    p.feed(UBLOX_GGA[:40] + UBLOX_GGA)                             # truncated, then a good one
    r2 = [p.no_checksum, p.gga, p.seq]
    p.feed(b"$GPGGA," + b"1" * 120 + b"*00\r\n")                   # longer than NMEA allows
    r3 = REASONS[p.last_reason]
    p.feed(_cs(b"GPGGA,092725.00,47x7.11399,N,00833.91590,E,1,08,1.01,499.6,M,48.0,M,,"))
    r4 = REASONS[p.last_reason]
    p.feed(_cs(b"GPGGA,092725.00,4717.11399,N,00833.91590,Q,1,08,1.01,499.6,M,48.0,M,,"))
    r5 = REASONS[p.last_reason]
    p.feed(b"\x00\xff garbage \x01$GPGGA,1*ZZ\r\n")
    r6 = [REASONS[p.last_reason], p.no_start > 0]
    p.feed(_cs(b"GPRMC,1,A,4807"))                                  # too few fields
    r7 = REASONS[p.last_reason]
    p.feed(UBLOX_GGA)
    out["bad"] = [r1, r2, r3, r4, r5, r6, r7, p.counters(), _snap(p)]
    # fix quality: 0 = no fix, 6 = estimated (not a fix), RMC void clears the fix
    p = NMEAParser()
    p.feed(UBLOX_GGA)
    seq1 = p.seq
    p.feed(_cs(b"GPGGA,092726.00,4717.11399,N,00833.91590,E,0,08,1.01,499.6,M,48.0,M,,"))
    q0 = [p.fix, p.seq]
    p.feed(_cs(b"GPGGA,092727.00,4717.11399,N,00833.91590,E,6,08,1.01,499.6,M,48.0,M,,"))
    q6 = [p.fix, p.seq]
    p.feed(_cs(b"GPGGA,092728.00,4717.11399,N,00833.91590,E,1,03,1.01,499.6,M,48.0,M,,"))
    s3 = [p.fix, p.seq]
    p.feed(_cs(b"GPRMC,092729.00,V,,,,,,,091202,,,N"))
    void = [p.fix, p.rmc_valid]
    p.feed(UBLOX_GGA)
    after_void = [p.fix, p.seq]
    p.feed(UBLOX_RMC)
    p.feed(_cs(b"GNGGA,092730.00,0000.00000,S,00000.00001,W,2,12,0.8,1.0,M,0.0,M,,"))
    gn = [p.fix, p.lat_e7, p.lon_e7]
    p.feed(_cs(b"GPGGA,092730.00,,,,,0,00,99.99,,,,,,"))
    empty = [p.fix, p.lat_e7]
    out["quality"] = [seq1, q0, q6, s3, void, after_void, gn, empty]
    return out


# ---------------------------------------------------------------------------------------- PPM

def _ppm_edge(pin, clock):
    """A 300 us pulse; the decoder times its rising edge."""
    pin._drive(1)
    clock.advance_us(300)
    pin._drive(0)


def _ppm_frame(pin, clock, widths, sync_us=8000, jitter=None):
    """Channel intervals (rising edge to rising edge) then the sync gap, whose closing edge
    starts the next frame: the decoder completes a frame on that edge."""
    for i, w in enumerate(widths):
        j = jitter[i] if jitter else 0
        clock.advance_us(w - 300 + j)
        _ppm_edge(pin, clock)
    clock.advance_us(sync_us - 300)
    _ppm_edge(pin, clock)


def scenario_ppm():
    from shared_algos.ppm import PpmDecoder, PpmSettings
    from drivers.ppm_in import PpmIn
    clock = _fresh_clock(start_us=(1 << 30) - 50000)    # starts 50 ms before ticks_us wraps
    pin = Pin(130)
    ppm = PpmIn(pin, PpmDecoder(PpmSettings()), clock=clock)
    dec = ppm.decoder
    chans = [1500, 1010, 2007, 1200, 1800, 1000, 2000, 1500]
    out = {}
    lost0 = ppm.poll(clock.ticks_us())
    _ppm_edge(pin, clock)
    _ppm_frame(pin, clock, chans)               # first sync only
    _ppm_frame(pin, clock, chans)
    _ppm_frame(pin, clock, chans)
    out["first"] = [lost0, ppm.poll(clock.ticks_us()), dec.channel_count, list(dec.channels_us)[:8],
                    dec.frames_ok, dec.frames_bad]
    jit = [3, -4, 5, -5, 2, -1, 4, -3]
    _ppm_frame(pin, clock, chans, jitter=jit)
    out["jitter"] = [list(dec.channels_us)[:8], dec.frames_ok, dec.frames_bad]
    # a missing pulse: 7 channels -> wrong count, rejected; the last good frame stays
    _ppm_frame(pin, clock, chans[:7])
    out["missing"] = [dec.bad_count, dec.frames_bad, list(dec.channels_us)[:8], ppm.poll(clock.ticks_us())]
    # a pulse out of range (3 ms would be a sync gap; 2.5 ms is just bad)
    _ppm_frame(pin, clock, [1500, 2500, 1500, 1500, 1500, 1500, 1500, 1500])
    out["bad_pulse"] = [dec.bad_pulse, dec.frames_bad]
    _ppm_frame(pin, clock, chans)
    out["recovered"] = [dec.frames_ok, ppm.poll(clock.ticks_us())]
    # signal lost: nothing for 150 ms
    clock.advance_us(150000)
    out["lost"] = [ppm.poll(clock.ticks_us()), dec.signal_lost]
    # the learned count outlives the loss: 6 channels are adopted after relearn_frames (5)
    # agreeing frames
    _ppm_edge(pin, clock)
    for _k in range(4):
        _ppm_frame(pin, clock, chans[:6])
    out["still_lost"] = [ppm.poll(clock.ticks_us()), dec.channel_count]
    for _k in range(2):
        _ppm_frame(pin, clock, chans[:6])
    out["relearn"] = [ppm.poll(clock.ticks_us()), dec.channel_count, list(dec.channels_us)[:8]]
    out["edges"] = ppm.edges
    return out


# ---------------------------------------------------------------------------------------- PWM

def scenario_pwm():
    from drivers.pwm_out import PwmOut
    _fresh_clock()
    pwm = PwmOut([Pin(16), Pin(17), Pin(18), Pin(19)])
    before = [p.duty_ns() for p in pwm._pwm]
    pwm.write([1010, 1508, 2007, 1234])
    after = [p.duty_ns() for p in pwm._pwm]
    freqs = [p.freq() for p in pwm._pwm]
    pwm.write([100, 1500, 3000, 1500])
    clamped = [list(pwm.out_us), pwm.clamped]
    pwm.stop()
    stopped = [p.duty_ns() for p in pwm._pwm]
    errs = [_err(lambda: PwmOut([Pin(1), Pin(2), Pin(3)])),
            _err(lambda: PwmOut([Pin(1), Pin(2), Pin(3), Pin(4)], freq_hz=1000)),
            _err(lambda: PwmOut([Pin(1), Pin(2), Pin(3), Pin(4)], min_us=2000, max_us=1000))]
    return {"before": before, "after": after, "freqs": freqs, "clamped": clamped, "stopped": stopped, "errors": errs}


# ------------------------------------------------------------------------------ config, pins

def scenario_config():
    from fwapp import config as C
    import boards
    pico = boards.get("pico")
    esp = boards.get("esp32")
    allg = ("sonar", "i2c", "gps", "ppm", "pwm")
    out = {}
    p, e = C.pin_map(pico, {})
    out["pico_default"] = C.validate_pins(pico, p, allg) + C.validate_pins(pico, p, ("hil",))
    p, e = C.pin_map(esp, {})
    out["esp32_default"] = C.validate_pins(esp, p, allg)
    cases = [
        (pico, {"ppm": 16}),                          # PWM ch1's pin
        (pico, {"ppm": 25}),                          # the LED
        (pico, {"ppm": 40}),                          # no such GPIO
        (pico, {"i2c_sda": 7, "i2c_scl": 6}),         # swapped
        (pico, {"i2c_id": 0}),                        # GP6/7 are I2C1
        (pico, {"pwm": [16, 17, 18, 0]}),             # GP0 = slice 0 A, as GP16
        (pico, {"gps_rx": 6}),                        # not a UART1 RX pin and the I2C SDA
        (pico, {"sonar_pins": [8, 9]}),               # too few
        (pico, {"nonsense": 3}),                      # unknown role
        (esp, {"pwm": [25, 26, 27, 34]}),             # input-only as an output
        (esp, {"ppm": 7}),                            # flash pin
        (esp, {"gps_uart_id": 0}),                    # the REPL
    ]
    res = []
    for board, ov in cases:
        p, e = C.pin_map(board, ov)
        try:
            e = e + C.validate_pins(board, p, allg)
        except Exception as ex:  # noqa: BLE001
            e = e + ["EXC " + type(ex).__name__]
        res.append(e)
    out["cases"] = res
    cfg, e = C.merge({"mode": "flight", "wdt_ms": 99999, "bogus": 1, "loop_period_us": "fast",
                      "pwm_min_us": 1500, "pwm_max_us": 1500})
    out["merge"] = [cfg["mode"], cfg["wdt_ms"], cfg["loop_period_us"], cfg["pwm_min_us"], e]
    cfg, e = C.merge([1, 2])
    out["merge_list"] = [cfg["mode"], e]
    return out


# ------------------------------------------------------------------------------- sonar health

def scenario_sonar_health():
    from fwapp.sonars import SonarHealth
    h = SonarHealth(3, no_echo_dead_ms=10000, no_sensor_dead=3)
    t = 0
    seq = []
    # sonar 0: no echo every 160 ms for 12 s, then one echo
    for k in range(76):
        r = h.filter(0, 0, False, t)
        if k in (0, 61, 62, 63, 75):
            seq.append([t, r, h.dead_mask, h.reason[0]])
        t += 160000
    seq.append([t, h.filter(0, 123, False, t), h.dead_mask, h.reason[0]])
    seq.append([t, h.filter(0, 0, False, t + 1), h.dead_mask])
    # sonar 1: the echo never rises (no sensor): dead on the third in a row, alive when it answers
    ns = [h.filter(1, 0xFFFF, True, t), h.dead_mask, h.filter(1, 0xFFFF, True, t), h.dead_mask,
          h.filter(1, 0xFFFF, True, t), h.dead_mask, h.filter(1, 0, False, t), h.dead_mask,
          h.filter(1, 77, False, t), h.dead_mask]
    return {"no_echo": seq, "no_sensor": ns, "deaths": h.deaths}


def run_all():
    out = {}
    for name in ("hcsr04_blocking", "hcsr04_group", "mb1240", "mpu9250", "nmea", "ppm", "pwm",
                 "config", "sonar_health", "irq_heap_locked"):
        fn = globals()["scenario_" + name]
        try:
            out[name] = fn()
        except Exception as e:  # noqa: BLE001 - report, so the other runtime's result is still compared
            out[name] = {"EXCEPTION": "%s: %s" % (type(e).__name__, e)}
    return out


def scenario_irq_heap_locked():
    """The pin IRQ handlers allocate nothing: run them with the heap locked (MicroPython only;
    on CPython the lock does not exist and the scenario reports 'skipped')."""
    try:
        import micropython
        lock = micropython.heap_lock
        unlock = micropython.heap_unlock
    except (ImportError, AttributeError):
        return {"skipped": True}
    from drivers.hcsr04 import HCSR04
    from drivers.mb1240 import MB1240
    from drivers.ppm_in import PpmIn
    from shared_algos.ppm import PpmDecoder
    clock = _fresh_clock()
    echo = Pin(140)
    s = HCSR04(echo, clock=clock)
    pw = Pin(141)
    m = MB1240(pw, clock=clock)
    ppm_pin = Pin(142)
    ppm = PpmIn(ppm_pin, PpmDecoder(), clock=clock)
    s.arm(clock.ticks_us())
    # every handler call below happens with the heap locked: any allocation raises MemoryError
    err = None
    lock()
    try:
        echo._drive(1)
        clock.now_us += 5800
        echo._drive(0)
        for _ in range(3):
            pw._drive(1)
            clock.now_us += 2900
            pw._drive(0)
            clock.now_us += 97100
        for frame in range(4):
            for w in (1500, 1500, 1500, 1500, 1500, 1500, 1500, 1500, 8000):
                ppm_pin._drive(1)
                clock.now_us += 300
                ppm_pin._drive(0)
                clock.now_us += w - 300
    except MemoryError:
        err = "MemoryError"
    finally:
        unlock()
    return {"skipped": False, "error": err, "hcsr04": s.result_cm(clock.ticks_us()),
            "mb1240": m.read_cm(clock.ticks_us()), "ppm_frames": ppm.decoder.frames_ok,
            "ppm_edges": ppm.edges}
