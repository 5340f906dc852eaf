"""make bench-core runs both chains interleaved with the same number of calls and reports the
minimum and median of each stage (figures are measured and printed, never asserted)."""
import json
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

from host import bench_core  # noqa: E402


def test_bench_core_reports_min_and_median_of_both_chains(tmp_path, capsys):
    out = tmp_path / "b.json"
    assert bench_core.main(["--steps", "2", "--repeat", "3", "--json", str(out)]) == 0
    d = json.load(open(out))
    assert (d["calls_per_round"], d["rounds"]) == (2, 3)
    assert [r["stage"] for r in d["stages"]] == list(bench_core.STAGES)
    for r in d["stages"]:
        assert 0 < r["literal_us_min"] <= r["literal_us_median"]
        assert 0 < r["optimized_us_min"] <= r["optimized_us_median"]
        assert abs(r["ratio_of_minima"] - r["literal_us_min"] / r["optimized_us_min"]) < 0.01 * r["ratio_of_minima"] + 0.01
    assert "full_step" in capsys.readouterr().out


def test_interleaved_gives_both_chains_the_same_calls_taking_turns_to_go_first():
    calls = {"a": [], "b": []}
    order = []
    ca = dict((s, (lambda s=s: (calls["a"].append(s), order.append("a")))) for s in bench_core.STAGES)
    cb = dict((s, (lambda s=s: (calls["b"].append(s), order.append("b")))) for s in bench_core.STAGES)
    ta, tb = bench_core.interleaved(ca, cb, 4, 3)
    assert calls["a"] == calls["b"] and len(calls["a"]) == 4 * 3 * len(bench_core.STAGES)
    assert all(len(ta[s]) == len(tb[s]) == 3 for s in bench_core.STAGES)
    per_stage = 8   # 4 calls of each chain per stage and round
    first = [order[k * per_stage * len(bench_core.STAGES)] for k in range(3)]
    assert first == ["a", "b", "a"]


def test_bad_arguments_are_one_line_errors(capsys):
    try:
        rc = bench_core.main(["--steps", "0"])
    except SystemExit as e:
        rc = e.code
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "--steps" in err, err
