"""host.sim_bench (make bench-sim): both variants flown, figures per part, and a flight that
differs between the fast and the reference code fails the bench."""
import json

import pytest

from host import sim_bench
from host.part_timer import PARTS

ONE_TREE = {"name": "one-tree", "bounds_m": {"x_min": -5, "x_max": 30, "y_min": -12, "y_max": 12},
            "start": {"x_m": 0, "y_m": 0, "yaw_deg": 0}, "goal": {"x_m": 22, "y_m": 0, "radius_m": 2.0},
            "time_limit_s": 60, "obstacles": [{"kind": "circle", "x_m": 10, "y_m": 0.3, "radius_m": 0.4}]}


def test_the_bench_flies_both_variants_the_same_and_reports_each_part(tmp_path, capsys):
    world = tmp_path / "one-tree.json"
    world.write_text(json.dumps(ONE_TREE))
    assert sim_bench.main(["--world", str(world), "--targets", "inprocess", "--runs", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    t = out["targets"]["inprocess"]
    assert t["identical"] is True and t["loop_ratio_ref_over_fast"] > 0.0
    for v in sim_bench.VARIANTS:
        f = t[v]
        assert f["steps"] > 100 and f["realtime_factor"] > 0.0 and f["startup_s"] > 0.0
        assert f["cpu_realtime_factor"] > 0.0 and f["process_cpu_s"] > 0.0
        assert f["process_s"] > f["loop_s"] > 0.0
        assert sorted(f["loop_us_per_step"]) == sorted(PARTS)
        assert f["loop_us_per_step"]["board"] > 0.0 and f["loop_us_per_step"]["vehicle"] > 0.0


def test_a_baseline_revision_flies_beside_the_fast_code(tmp_path, capsys):
    world = tmp_path / "one-tree.json"
    world.write_text(json.dumps(ONE_TREE))
    assert sim_bench.main(["--world", str(world), "--targets", "inprocess", "--runs", "1",
                           "--baseline", "HEAD", "--json"]) == 0
    t = json.loads(capsys.readouterr().out)["targets"]["inprocess"]
    assert t["variants"] == ["fast", "reference", "baseline"] and t["identical"] is True
    assert t["baseline"]["steps"] == t["fast"]["steps"] > 100
    assert t["loop_ratio_over_fast"]["baseline"] > 0.0 and t["process_cpu_ratio_over_fast"]["baseline"] > 0.0


def _fake_fly(differ):
    def fly(world, target, reference, out_dir, root=None):
        m = {"realtime_factor": 50.0, "cpu_realtime_factor": 60.0, "wall_time_s": 1.0, "startup_s": 0.5, "steps": 2,
             "flight_time_s": 0.1, "loop_us_per_step": dict.fromkeys(PARTS, 1.0), "end_reason": "goal",
             "process_cpu_s": 1.5}
        steps = ['{"t_s": 0.05, "x_m": %s}\n' % ("0.1" if reference and differ else "0.0")]
        return m, 2.0, steps
    return fly


def test_a_flight_that_differs_fails_the_bench(monkeypatch, capsys):
    monkeypatch.setattr(sim_bench, "fly", _fake_fly(differ=False))
    assert sim_bench.main(["--targets", "inprocess", "--runs", "2"]) == 0
    assert "trajectories identical" in capsys.readouterr().out
    monkeypatch.setattr(sim_bench, "fly", _fake_fly(differ=True))
    assert sim_bench.main(["--targets", "inprocess", "--runs", "2"]) == 1
    assert "trajectories DIFFER" in capsys.readouterr().out


@pytest.mark.parametrize("args, message", [(["--runs", "0"], "argument --runs: must be in [1, 50], got 0"),
                                           (["--targets", "warp"], "--targets: unknown target 'warp'"),
                                           (["--world", "atlantis"], "world atlantis: no such file"),
                                           (["--baseline", "no-such-rev"], "--baseline no-such-rev: git archive failed")])
def test_bad_arguments_are_one_line_errors(args, message, capsys):
    try:
        rc = sim_bench.main(args)
    except SystemExit as e:       # argparse's own exit
        rc = e.code
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and message in err, err
