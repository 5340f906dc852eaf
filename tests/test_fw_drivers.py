"""MicroPython firmware drivers against fakes of `machine`, on CPython and in the MicroPython VM.

The scenarios (tests/fw_vectors/drivers.py) run once per runtime; every assertion below is checked
on both results, and the two runtimes must agree exactly. The oracles are independent of the
drivers: datasheet arithmetic, Decimal maths for the NMEA coordinates, XOR checksums computed here.
"""
from decimal import Decimal, ROUND_HALF_UP
from functools import reduce

import pytest

import fw_env
from fw_vectors import drivers as V

US_PER_CM = 58  # HC-SR04 / MB1240 datasheets


@pytest.fixture(scope="module")
def cpython_results():
    return fw_env.normalise(V.run_all())


@pytest.fixture(scope="module")
def vm_results(request):
    from mphost import vm as mpvm
    if not mpvm.available():
        pytest.fail("MicroPython VM not installed: run `make setup`")
    res, _ = fw_env.run_vm(mpvm.run_micropython,
                           "import json\nfrom fw_vectors import drivers\nprint(json.dumps(drivers.run_all()))\n")
    return res


@pytest.fixture(params=["cpython", "micropython"])
def r(request, cpython_results, vm_results):
    return cpython_results if request.param == "cpython" else vm_results


def test_runtimes_agree_on_every_vector(cpython_results, vm_results):
    assert set(cpython_results) == set(vm_results)
    for name in cpython_results:
        assert "EXCEPTION" not in cpython_results[name], cpython_results[name]
        assert "EXCEPTION" not in vm_results[name], vm_results[name]
        if name != "irq_heap_locked":          # MicroPython only (heap_lock)
            assert vm_results[name] == cpython_results[name], name


def test_irq_handlers_allocate_nothing(vm_results):
    s = vm_results["irq_heap_locked"]
    assert s["skipped"] is False and s["error"] is None
    assert s["hcsr04"] == 100 and s["mb1240"] == 50           # 5800 us, 2900 us at 58 us/cm
    assert s["ppm_frames"] == 2 and s["ppm_edges"] == 36      # first frame syncs, the last ends at the next


def _e7(deg_min, hemi, deg_digits):
    """Independent oracle: NMEA ddmm.mmmm -> 1e-7 degrees with Decimal, half-up."""
    d = Decimal(deg_min[:deg_digits]) + Decimal(deg_min[deg_digits:]) / 60
    v = int((d * 10 ** 7).quantize(Decimal(1), rounding=ROUND_HALF_UP))
    return -v if hemi in "SW" else v


# ------------------------------------------------------------------------------------ HC-SR04

def test_hcsr04_blocking_pulse_widths_and_timeouts(r):
    s = r["hcsr04_blocking"]
    assert s["timeout_us"] == 400 * US_PER_CM * 11 // 10
    res = s["results"]
    assert res[0][:2] == [1160 // US_PER_CM, "ok"]          # 20 cm
    assert res[1][:2] == [400, "ok"]                         # the datasheet maximum
    assert res[2][:2] == [0, "no_echo"]                      # longer than 400 cm: free space
    assert res[3][:2] == [0, "no_echo"]                      # never fell within the timeout
    assert res[4][:2] == [0xFFFF, "no_sensor"]               # never rose: no sensor -> invalid
    assert res[5][0] == 1 and res[6][0] == 1                 # a real echo never reads 0 (= no echo)
    assert res[7][0] == 2                                    # 87 us -> 1.5 cm rounds to 2
    # the blocking read waits at most the timeout on each side of the echo
    assert res[3][2] <= 450 + s["timeout_us"] + 20 and res[4][2] <= s["timeout_us"] + 20
    assert s["no_sensor"] == 1
    assert s["trigger_levels"] == [1, 0] and s["trigger_high_us"] == 10   # datasheet: 10 us
    assert s["bad_max"][0] == "ValueError" and "max_cm" in s["bad_max"][1]


def test_hcsr04_group_firing_on_echo_irqs(r):
    s = r["hcsr04_group"]
    assert s["early"][0] == 8700 // US_PER_CM == 150
    assert s["early_reasons"] == ["ok", "not_done", "no_sensor"]
    assert s["late"] == [150, 0, 0xFFFF]                     # echo held past the timeout = no echo
    assert s["late_reasons"] == ["ok", "no_echo", "no_sensor"]
    # second cycle: sonar 2 hears 10 cm; its second (multipath) pulse is ignored
    assert s["second"] == [0xFFFF, 0xFFFF, 10]
    assert s["no_sensor"] == [1, 1, 2]


def test_mb1240_pulse_width_codes(r):
    s = r["mb1240"]
    assert s["before_any"] == [0xFFFF, "stale"]
    assert s["readings"][0] == [100, "ok", True, False]      # 5800 us / 58 = 100 cm, fresh once
    assert s["readings"][1][:2] == [0, "no_echo"]           # 765 cm = "no target" report
    assert s["readings"][2][:2] == [20, "ok"]               # below 20 cm reads 20 (datasheet)
    assert s["readings"][3][:2] == [44, "ok"]
    assert s["stale"] == [0xFFFF, "stale"]                   # no pulse for 260 ms
    assert s["rx_edges"] == [[1], [0]] and s["rx_high_us"] >= 20   # datasheet: RX high > 20 us
    assert s["bad_stale"][0] == "ValueError"


# ------------------------------------------------------------------------------------ MPU-9250

def test_mpu9250_configuration_registers(r):
    s = r["mpu9250"]
    assert s["reset_written"]
    assert s["regs"]["gyro_config"] == 3 << 3               # GYRO_FS_SEL = 3: +-2000 dps
    assert s["regs"]["accel_config"] == 2 << 3              # ACCEL_FS_SEL = 2: +-8 g
    assert s["regs"]["int_pin_cfg"] & 0x02                  # BYPASS_EN: the AK8963 on the bus
    assert s["regs"]["user_ctrl"] & 0x20 == 0               # I2C master off
    assert s["regs"]["pwr_mgmt_1"] == 0x01                  # PLL clock
    # AK8963: power down, fuse ROM, power down, continuous mode 2 with 16-bit output (0x16)
    assert s["ak_modes"] == [0x00, 0x0F, 0x00, 0x16]
    assert s["asa"] == [176, 128, 64]
    assert s["imu_flags_fs"] == 3 | (2 << 2)                # protocol.IMU_* full-scale bits


def test_mpu9250_sample_offsets_and_sensitivity_adjustment(r):
    ok, accel, gyro, mag, mag_valid = r["mpu9250"]["read1"]
    assert ok and mag_valid
    assert accel == [100 - 0, -200 - 0, 4196 - 100]
    assert gyro == [-32768, 32767, 0 - 5]                    # offsets, saturated at int16
    # AK8963 datasheet 8.3.11: Hadj = H * ((ASA - 128) * 0.5 / 128 + 1), floored, minus offset
    for raw, asa, off, got in zip((1000, -1000, 32000), (176, 128, 64), (1, 2, 3), mag):
        assert got == int(Decimal(raw) * (Decimal(asa - 128) / 256 + 1) // 1) - off


def test_mpu9250_faults_are_flagged_never_raised(r):
    s = r["mpu9250"]
    assert s["mag_held"] == [True, True, True, False, False]
    assert s["hofl"] == [False, 1, "mag_overflow"]
    ok, valid, mag_valid, errors, i2c_errors, last, errno, consecutive = s["i2c_fault"]
    assert (ok, valid, mag_valid) == (False, False, False)
    assert i2c_errors == 1 and last == "i2c_imu" and errno == 5 and consecutive == 1
    assert s["after_fault"] == [True, True, True, 0]
    assert s["mag_fault"] == [True, True, False, "i2c_mag"]


def test_mpu9250_brownout_detected_and_reinitialised(r):
    s = r["mpu9250"]
    assert s["brownout"] == [True, False, True, True, "config_lost"]
    assert s["after_reinit"] == [True, False, False, 3 << 3, 1, True]


def test_mpu9250_identity_and_config_errors(r):
    s = r["mpu9250"]
    assert s["who_am_i_wrong"][0] == "OSError" and "WHO_AM_I=0x70" in s["who_am_i_wrong"][1]
    assert s["missing"][0] == "OSError" and "not answering" in s["missing"][1]
    assert s["mpu9255"] is None                              # 0x73 is accepted
    assert s["no_mag"] == [False, True] and s["no_mag_read"] == [True, False]
    assert s["ak_wrong_wia"][0] is False and "WIA=0x00" in s["ak_wrong_wia"][1]
    assert s["bad_fs"][0] == "ValueError" and "gyro_fs_code" in s["bad_fs"][1]
    assert s["bad_offset"][0] == "ValueError" and "accel_offset" in s["bad_offset"][1]


# -------------------------------------------------------------------------------------- NMEA

def test_real_sentences_have_the_checksums_we_parse():
    for line in (V.UBLOX_GGA, V.UBLOX_RMC, V.NMEA_GGA, V.NMEA_RMC, V.SIRF_GGA_W, V.GSV):
        body, cs = line[1:].strip().split(b"*")
        assert reduce(lambda a, c: a ^ c, body, 0) == int(cs, 16)


def test_nmea_ublox_example_to_integer_e7(r):
    lat, lon, fix, sats, seq, quality, speed, course, hdop, alt, utc = r["nmea"]["ublox"]
    assert lat == _e7("4717.11399", "N", 2) == 472852332
    assert lon == _e7("00833.91590", "E", 3)
    assert (fix, sats, seq, quality) == (3, 8, 1, 1)
    assert speed == round(0.004 * 185200 / 3600)            # knots -> cm/s
    assert course == 7752 and hdop == 101 and alt == 49960 and utc == 92725


def test_nmea_classic_sentences_through_the_uart(r):
    n, lat, lon, fix, sats, seq, quality, speed, course, ignored = r["nmea"]["classic"]
    assert n == 2 and seq == 2 and ignored == 1              # two GGA fixes; the GSV ignored
    assert lat == _e7("3723.2475", "N", 2) and lon == _e7("12158.3416", "W", 3)
    assert sats == 7 and fix == 3
    assert speed == int(Decimal("22.4") * 185200 / 3600 + Decimal("0.5")) and course == 8440


def test_nmea_bad_input_rejected_with_reasons(r):
    r1, r2, r3, r4, r5, r6, r7, counters, snap = r["nmea"]["bad"]
    assert r1 == "bad_checksum"
    assert r2 == [1, 1, 1]          # truncated sentence counted; the good one after it parsed
    assert r3 == "too_long"
    assert r4 == "bad_field" and r5 == "bad_field" and r7 == "bad_field"
    assert r6 == ["no_checksum", True]
    assert counters["bad_checksum"] == 1 and counters["too_long"] == 1 and counters["bad_field"] == 3
    assert snap[:2] == [472852332, _e7("00833.91590", "E", 3)] and snap[4] == 2   # still parsing


def test_nmea_fix_quality_rules(r):
    seq1, q0, q6, s3, void, after_void, gn, empty = r["nmea"]["quality"]
    assert seq1 == 1
    assert q0 == [0, 1] and q6 == [0, 1]          # quality 0 and 6 (estimated) are no fix, no new seq
    assert s3 == [2, 2]                            # 3 satellites: 2D
    assert void == [0, False] and after_void == [0, 2]   # RMC void holds 'no fix' until RMC is A
    assert gn == [3, 0, -2]                        # GN talker, S/W hemispheres, 1e-5 min rounds to 2e-7 deg
    assert empty == [0, 0]


# ---------------------------------------------------------------------------------------- PPM

CHANS = [1500, 1010, 2007, 1200, 1800, 1000, 2000, 1500]
JIT = [3, -4, 5, -5, 2, -1, 4, -3]


def test_ppm_frames_jitter_missing_pulse_and_loss(r):
    s = r["ppm"]
    lost0, lost1, count, chans, ok, bad = s["first"]
    assert lost0 is True and lost1 is False and count == 8 and chans == CHANS and bad == 0
    assert s["jitter"][0] == [c + j for c, j in zip(CHANS, JIT)] and s["jitter"][2] == 0
    bad_count, frames_bad, held, lost = s["missing"]
    assert bad_count == 1 and frames_bad == 1 and lost is False
    assert held == [c + j for c, j in zip(CHANS, JIT)]        # a bad frame never touches the output
    assert s["bad_pulse"] == [1, 2]
    assert s["recovered"][1] is False
    assert s["lost"] == [True, True]                          # 150 ms without a frame (> 100 ms)
    assert s["still_lost"] == [True, 8]                       # four agreeing 6-channel frames: not yet
    lost, count, chans = s["relearn"]
    assert lost is False and count == 6 and chans == CHANS[:6] + [0, 0]


# ---------------------------------------------------------------------------------------- PWM

def test_pwm_out_microseconds_and_clamp(r):
    s = r["pwm"]
    assert s["before"] == [0, 0, 0, 0]                # no pulse before the first command
    assert s["after"] == [1010000, 1508000, 2007000, 1234000]   # 1 us resolution via duty_ns
    assert s["freqs"] == [50, 50, 50, 50]
    assert s["clamped"] == [[900, 1500, 2100, 1500], 2]
    assert s["stopped"] == [0, 0, 0, 0]
    assert [e[0] for e in s["errors"]] == ["ValueError"] * 3


# ------------------------------------------------------------------------------ config / pins

def test_default_pin_maps_are_valid(r):
    assert r["config"]["pico_default"] == [] and r["config"]["esp32_default"] == []


def test_impossible_pin_maps_are_rejected_with_reasons(r):
    c = r["config"]["cases"]
    assert c[0] == ["pin 16 is used twice: pins.ppm and pins.pwm[0]"]
    assert "reserved" in c[1][0] and "not a GPIO" in c[2][0]
    assert len(c[3]) == 2 and "cannot be I2C1 SDA" in c[3][0]
    assert "cannot be I2C0 SDA" in c[4][0]
    assert "share PWM slice 0 channel A" in c[5][0]
    assert any("used twice" in e for e in c[6]) and any("UART1 RX" in e for e in c[6])
    assert "11 pins" in c[7][0] and "not a pin role" in c[8][0]
    assert any("input-only" in e for e in c[9])
    assert "reserved" in c[10][0] and "UART0 is the USB serial" in c[11][0]
    for e in c:
        assert e, "every impossible pin map gives a reason"


def test_config_merge_keeps_defaults_for_bad_values(r):
    mode, wdt, period, pwm_min, errors = r["config"]["merge"]
    assert mode == "flight" and wdt == 2000 and period == 50000 and pwm_min == 900
    assert len(errors) == 4
    assert r["config"]["merge_list"][0] == "hil"


# ------------------------------------------------------------------------------- sonar health

def test_dead_sonar_after_ten_seconds_of_no_echo_then_revives(r):
    s = r["sonar_health"]["no_echo"]
    assert s[0] == [0, 0, 0, 0]
    assert s[2][1] == 0 and s[2][2] == 0                # 9.92 s: still no echo (free)
    assert s[3] == [10080000, 0xFFFF, 1, 2]             # >= 10 s: dead, sent as RANGE_INVALID
    assert s[5] == [12160000, 123, 0, 0]                # one echo: alive
    assert s[6][1:] == [0, 0]


def test_dead_sonar_when_echo_never_rises(r):
    ns = r["sonar_health"]["no_sensor"]
    assert ns[0:6] == [0xFFFF, 0, 0xFFFF, 0, 0xFFFF, 2]   # third in a row: dead
    assert ns[6:8] == [0, 0]                               # answers (no echo): alive again
    assert ns[8:] == [77, 0]
    assert r["sonar_health"]["deaths"] == 2
