"""host.faults: the --fault spellings, what each kind does at the board's inputs, and when the
board flagged it; bench --faults' table."""
import pytest

from shared_algos import protocol as P
from shared_algos.sonar_layout import RANGE_INVALID, RANGE_NO_ECHO

from host.campaign import CampaignError, parse_fault_list
from host.faults import DEFAULT_FAULTS, DEFAULT_PIN_FAULTS, KINDS, PIN_KINDS, FaultError, FaultInjector, parse_fault


def _msg():
    m = P.Message(P.MSG_SENSOR)
    m.range_cm = [300] * 11
    m.sonar_fresh = (1 << 11) - 1
    m.gyro_raw, m.accel_raw, m.mag_raw = [1, 2, 3], [4, 5, -4096], [7, 8, 9]
    m.imu_flags = P.IMU_VALID | P.IMU_MAG_VALID
    m.lat_e7, m.lon_e7 = 250000000, 1210000000
    m.gps_fix, m.gps_sats, m.gps_vel_valid = P.GPS_FIX_3D, 8, 1
    m.rc_us = [1500] * 8
    m.rc_flags = 0
    return m


def _inject(spec, t_s=6.0, m=None):
    m = m or _msg()
    FaultInjector([parse_fault(spec)], lambda n, e: (int(n * 90), int(e * 99))).apply_sensors(m, t_s)
    return m


@pytest.mark.parametrize("bad,needle", [
    ("sonar-dead:3", "needs KIND"), ("nope@3", "unknown kind 'nope'"), ("sonar-dead@3", "takes SONARS"),
    ("sonar-dead:11@3", "sonar index must be in 0..10"), ("frames-reorder:2@1", "rate must be in"),
    ("rc-loss@x", "start time must be a number"), ("rc-loss@3+0", "duration must be positive"),
    ("sonar-stuck:1@3", "takes SONAR:CM"),
])
def test_a_malformed_fault_is_one_line_naming_it_and_listing_the_kinds(bad, needle):
    with pytest.raises(FaultError) as e:
        parse_fault(bad)
    text = str(e.value)
    assert needle in text and "\n" not in text
    if "unknown kind" in needle or "needs KIND" in needle or "takes" in needle:
        assert "sonar-blind:SONARS" in text and "board-hang" in text


def test_every_default_fault_parses_and_every_kind_has_one():
    kinds = {parse_fault(d).kind for d in DEFAULT_FAULTS}
    pin = {parse_fault(d).kind for d in DEFAULT_PIN_FAULTS}
    assert kinds == set(KINDS) - set(PIN_KINDS) and pin == set(PIN_KINDS)   # 'all': what every target takes


def test_a_fault_acts_only_in_its_window():
    f = parse_fault("rc-loss@5+3")
    assert [f.active(t) for t in (4.99, 5.0, 7.99, 8.0)] == [False, True, True, False]
    assert parse_fault("gps-loss@5").active(1e5)


def test_sonar_faults_show_in_the_readings_of_the_sonars_that_fired():
    m = _msg()
    m.sonar_fresh = 0b11111111101            # sonar 1 did not fire this step
    m = _inject("sonar-dead:0,1,2@5", m=m)
    assert m.range_cm[:4] == [RANGE_INVALID, 300, RANGE_INVALID, 300]
    assert _inject("sonar-blind:5@5").range_cm[5] == RANGE_NO_ECHO
    assert _inject("sonar-stuck:4:123@5").range_cm[4] == 123
    assert _inject("sonar-silent@5").sonar_fresh == 0
    assert _inject("sonar-dead:5@7").range_cm[5] == 300     # not yet


def test_gps_imu_and_rc_faults_at_the_frame():
    m = _inject("gps-loss@5")
    assert (m.gps_fix, m.gps_vel_valid) == (P.GPS_NO_FIX, 0)
    m = _inject("gps-jump:20@5")
    assert (m.lat_e7, m.lon_e7) == (250000000 + 1800, 1210000000)
    m = _inject("gps-far:300@0")
    assert m.lat_e7 > 250000000 + 1e6 and m.lon_e7 > 1210000000 + 1e6
    assert _inject("imu-nan@5").accel_raw == [0, 0, 0]
    assert _inject("imu-saturate@5").gyro_raw == [32767, -32768, 32767]
    assert _inject("imu-invalid@5").imu_flags & (P.IMU_VALID | P.IMU_MAG_VALID) == 0
    m = _inject("rc-loss@5")
    assert m.rc_flags & P.RC_SIGNAL_LOST


def test_the_sticks_freeze_at_their_last_value_when_the_rc_is_lost():
    inj = FaultInjector([parse_fault("rc-loss@5")], lambda n, e: (0, 0))
    m = _msg()
    m.rc_us = [1500, 1600, 1400, 1500, 1000, 1000, 1000, 1000]
    inj.apply_sensors(m, 4.0)
    m2 = _msg()
    m2.rc_us = [900] * 8
    inj.apply_sensors(m2, 5.0)
    assert m2.rc_us == [1500, 1600, 1400, 1500, 1000, 1000, 1000, 1000]


class _Rng:
    def __init__(self, v):
        self.v = v

    def random(self):
        return self.v


def test_link_faults_choose_their_action_by_rate_and_a_hung_board_gets_nothing():
    inj = FaultInjector([parse_fault("frames-duplicate:0.1@5"), parse_fault("board-hang@8+1")], None)
    assert inj.link_action(6.0, _Rng(0.05)) == "duplicate"
    assert inj.link_action(6.0, _Rng(0.5)) == "send"
    assert inj.link_action(8.5, _Rng(0.5)) == "hang"
    assert inj.link_action(4.0, _Rng(0.0)) == "send"


def test_detection_is_the_first_step_after_the_start_that_shows_the_faults_bits():
    inj = FaultInjector([parse_fault("rc-loss@5"), parse_fault("board-hang@5+1")], None)
    inj.observe(4.0, P.FLAG_RC_LOST)              # before the fault: not its detection
    inj.observe(5.05, 0)
    inj.observe(5.10, P.FLAG_RC_LOST, autopilot_failsafe=True)
    inj.observe(5.15, P.FLAG_RC_LOST)
    s = {d["kind"]: d for d in inj.summary()}
    assert s["rc-loss"]["detected_s"] == 5.10 and s["rc-loss"]["detect_delay_s"] == pytest.approx(0.1)
    assert s["board-hang"]["detected_s"] == 5.10


def test_bench_fault_lists():
    assert parse_fault_list("all") == list(DEFAULT_FAULTS)
    assert parse_fault_list("sonar-blind:4,5,6@5,gps-loss") == ["sonar-blind:4,5,6@5", "gps-loss@5"]
    with pytest.raises(CampaignError, match="given twice"):
        parse_fault_list("gps-loss,gps-loss@5")


def test_a_flight_records_its_fault_and_when_the_board_flagged_it(tmp_path):
    import json
    from host.sim import SimConfig, run_sim
    cfg = SimConfig(world="thesis", target="inprocess", keep_history=False, out_dir=str(tmp_path),
                    faults=("rc-loss@2+2",), max_steps=120)
    m = run_sim(cfg).metrics
    (f,) = m["faults"]
    assert f["fault"] == "rc-loss@2+2" and f["detected_s"] is not None and 2.0 <= f["detected_s"] <= 2.5
    rows = [json.loads(l) for l in open(tmp_path / "steps.jsonl")][1:-1]
    active = [r["t_s"] for r in rows if r["faults_active"]]
    assert min(active) == pytest.approx(2.05) and max(active) == pytest.approx(4.0)
    flagged = [r["t_s"] for r in rows if r["faults_flagged"]]
    assert flagged == [f["detected_s"]]
    assert any(r["flags"] & P.FLAG_RC_LOST for r in rows if r["faults_active"])


def test_bench_faults_table_counts_collisions_added_against_the_fault_free_run():
    from host.bench import fault_table
    def row(seed, fault, coll, det=None, reason="goal"):
        return {"role": "avoid", "world_seed": seed, "speed_mps": 1.5, "settings": "{}", "preset": "project",
                "fault": fault, "collisions": coll, "success": not coll, "end_reason": reason,
                "fault_detect_s": det}
    rows = [row(1, "", 0), row(2, "", 1), row(1, "x@5", 1, 0.4), row(2, "x@5", 1, 0.6, "target_timeout")]
    none, x = fault_table(rows, ["x@5"])
    assert none["fault"] == "none" and none["collisions"] == 1 and none["collisions_added"] == 0
    assert x["collisions"] == 2 and x["collisions_added"] == 1 and x["crashes"] == 1
    assert x["detect_s_median"] == 0.6 and x["detect_s_max"] == 0.6 and x["detected"] == 2
