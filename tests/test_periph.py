"""host/periph.py, the peripheral models at the pins: their datasheet figures, checked by
arithmetic done here, and the firmware's own drivers (firmware/micropython/drivers) reading them
through the machine shim (CPython)."""
import fw_env  # noqa: F401  (import paths)
import machine
from machine import FakeClock, I2C

from host import periph as M
from shared_algos import imu as IMU
from shared_algos.sonar_layout import RANGE_INVALID, RANGE_NO_ECHO


def test_hcsr04_echo_58_us_per_cm_after_the_burst():
    assert M.hcsr04_echo(100, 1000) == (1000 + M.HCSR04_ECHO_DELAY_US, 5800)
    assert M.hcsr04_echo(2, 0)[1] == 116
    assert M.hcsr04_echo(RANGE_NO_ECHO, 0)[1] == 38000          # nothing in range: the long pulse
    assert M.hcsr04_echo(RANGE_INVALID, 0) is None              # dead: no pulse at all
    assert M.hcsr04_echo(100, 0, trig_width_us=5) is None       # a trigger under 10 us starts nothing


def test_mb1240_pulse_58_us_per_cm_clamped_to_its_range():
    assert M.mb1240_pulse(300, 0)[1] == 300 * 58
    assert M.mb1240_pulse(5, 0)[1] == 20 * 58                   # closer than 20 cm reports 20
    assert M.mb1240_pulse(RANGE_NO_ECHO, 0)[1] == 765 * 58      # no target: the maximum
    assert M.mb1240_pulse(RANGE_INVALID, 0) is None
    assert M.mb1240_pulse(300, 0, rx_width_us=20) is None       # RX must be held > 20 us


def _checksum_ok(sentence):
    body, cs = sentence[1:].split(b"*")
    c = 0
    for b in body:
        c ^= b
    return int(cs[:2], 16) == c and sentence.endswith(b"\r\n")


def test_neo6m_burst_rmc_then_gga_with_checksums_and_coordinates():
    fix = M.GpsFix(lat_e7=249680000, lon_e7=1211950000, fix=3, sats=8, speed_cm_s=150, course_cdeg=9000)
    burst = M.neo6m_burst(fix, 34020500)
    lines = [ln + b"\n" for ln in burst.split(b"\n") if ln]
    assert [ln[3:6] for ln in lines] == [b"RMC", b"GGA"]
    assert all(_checksum_ok(ln) for ln in lines)
    f = lines[1].split(b",")
    # 24.968 deg = 24 deg 58.08 min; 121.195 deg = 121 deg 11.7 min
    assert f[2:6] == [b"2458.08000", b"N", b"12111.70000", b"E"] and f[7] == b"08"
    assert f[1] == b"092700.50"
    r = lines[0].split(b",")
    assert r[2] == b"A" and r[7] == b"2.92" and r[8] == b"90.00"   # 150 cm/s = 2.916 kn
    # 9600 baud 8N1: a byte every 1041.7 us; the 5 Hz epoch fits in its 200 ms
    assert M.uart_arrival_us(0, 0, 9600) == 1042
    assert M.uart_arrival_us(len(burst) - 1, 0, 9600) < 200000


def test_neo6m_no_fix_says_void():
    burst = M.neo6m_burst(M.GpsFix(fix=0, sats=2), 0)
    assert b",V," in burst and b"GPGGA,000000.00,,,,,0,02" in burst


def test_ppm_frame_8_channels_in_22_5_ms_and_glitches():
    ch = [1500, 1100, 1900, 1500, 2000, 1000, 1500, 1500]
    edges, length = M.ppm_frame(ch, 1000)
    rises = [t for t, lv in edges if lv]
    assert length == 22500 and len(rises) == 9
    assert [b - a for a, b in zip(rises, rises[1:])] == ch
    assert all(t1 - t0 == M.PPM_PULSE_US for (t0, l0), (t1, l1) in zip(edges[::2], edges[1::2]))
    assert len([1 for _t, lv in M.ppm_frame(ch, 0, drop=3)[0] if lv]) == 8
    assert len([1 for _t, lv in M.ppm_frame(ch, 0, extra_us=700)[0] if lv]) == 10   # a spike between pulses
    dip = M.ppm_frame(ch, 0, extra_us=100)[0]                   # a dip inside the first separator pulse
    assert dip[:4] == [(0, 1), (100, 0), (120, 1), (400, 0)]


def test_servo_capture_in_us():
    cap = M.PwmCapture()
    cap.set(0, 100, 50, 1500000)
    cap.set(1, 100, 50, 0)
    assert cap.width_us[:2] == [1500, 0] and cap.changes == 1
    assert M.servo_width_us(50, 30000000) == 20000               # longer than the period: steady high


def test_corrupt_bytes_is_deterministic_and_hits_the_rate():
    data = bytes(10000)
    a, n = M.corrupt_bytes(data, 50, M.Xorshift32(7))
    b, m = M.corrupt_bytes(data, 50, M.Xorshift32(7))
    assert a == b and n == m and 400 < n < 600
    assert sum(1 for x in a if x) == n


def _driver_on_models(gyro_fs=3, accel_fs=2):
    from drivers.mpu9250 import MPU9250
    clock = machine.set_clock(FakeClock(0))
    I2C.detach_all()
    mpu = M.Mpu9250Regs()
    ak = M.Ak8963Regs(mpu, now_us=lambda: clock.now_us)
    I2C.attach(M.MPU_ADDR, mpu)
    I2C.attach(M.AK_ADDR, ak)
    drv = MPU9250(I2C(1), clock=clock, gyro_fs_code=gyro_fs, accel_fs_code=accel_fs)
    return drv, mpu, ak, clock


def test_mpu9250_registers_through_the_firmware_driver():
    drv, mpu, ak, clock = _driver_on_models(gyro_fs=2, accel_fs=1)
    assert mpu.fs_codes() == (2, 1) and mpu.bypass and drv.mag_ok
    assert drv.ak.asa == (176, 177, 165)                        # read from the fuse ROM mode
    # host counts at +-2000 dps / +-8 g; the chip set to +-1000 dps / +-4 g doubles them
    mpu.set_sample((100, -50, 16), (0, 0, 4096), gyro_fs_code=3, accel_fs_code=2)
    ak.set_field((300, 20, -400))
    assert drv.read()
    g = [round(v * IMU.GYRO_LSB_PER_DPS[2] / IMU.GYRO_LSB_PER_DPS[3]) for v in (100, -50, 16)]
    assert list(drv.gyro) == g and list(drv.accel) == [0, 0, 8192]
    assert drv.mag_valid and all(abs(a - b) <= 1 for a, b in zip(drv.mag, (300, 20, -400)))
    # no new magnetometer sample within its 10 ms: DRDY stays low, the last one is held
    assert drv.read() and not ak._ready()
    clock.advance_us(10000)
    assert ak._ready()


def test_i2c_faults_nack_and_stuck_give_oserrors_the_driver_counts():
    drv, mpu, ak, clock = _driver_on_models()
    mpu.nack = True
    assert not drv.read() and drv.last_errno == M.ENODEV
    mpu.nack = False
    mpu.stuck = True
    assert not drv.read() and drv.last_errno == M.ETIMEDOUT
    mpu.stuck = False
    assert drv.read()


def test_nmea_from_the_model_parses_back_to_the_fix():
    from drivers.neo6m import NMEAParser
    p = NMEAParser()
    fix = M.GpsFix(lat_e7=249681234, lon_e7=-1211955555, fix=3, sats=9, speed_cm_s=321, course_cdeg=27050)
    p.feed(M.neo6m_burst(fix, 1000))
    assert p.fix == 3 and p.sats == 9
    assert abs(p.lat_e7 - fix.lat_e7) <= 1 and abs(p.lon_e7 - fix.lon_e7) <= 1   # 1e-5 min = 1.7e-7 deg
    assert abs(p.speed_cm_s - 321) <= 1 and p.course_cdeg == 27050
