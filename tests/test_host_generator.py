"""host.generator: every world blocks the straight line and keeps a 3 m path, on many seeds; the
path check itself is tested on hand-made gaps either side of 3 m; generation is deterministic."""
import math

import numpy as np
import pytest

from host import generator as G
from host.world import World

SEEDS_PER_KIND = 25


def _wall_world(gap_m):
    """A wall across the whole world with one gap of gap_m centred 5 m east of the line."""
    a, b = 5.0 - gap_m / 2, 5.0 + gap_m / 2
    return World({"bounds_m": {"x_min": -5, "x_max": 40, "y_min": -15, "y_max": 15},
                  "start": {"x_m": 0, "y_m": 0}, "goal": {"x_m": 30, "y_m": 0, "radius_m": 2},
                  "obstacles": [{"kind": "polygon", "points_m": [[15, -15], [15, a], [15.3, a], [15.3, -15]]},
                                {"kind": "polygon", "points_m": [[15, b], [15, 15], [15.3, 15], [15.3, b]]}]})


def test_path_check_accepts_3_5_m_and_rejects_2_5_m_gaps():
    assert G.wide_path_exists(_wall_world(3.5))
    assert not G.wide_path_exists(_wall_world(2.5))


def test_blocked_line_check_on_hand_made_worlds():
    w = _wall_world(3.5)
    assert G.straight_line_blocked(w)          # the gap is off the line
    open_w = World({"bounds_m": {"x_min": -5, "x_max": 40, "y_min": -15, "y_max": 15},
                    "start": {"x_m": 0, "y_m": 0}, "goal": {"x_m": 30, "y_m": 0},
                    "obstacles": [{"kind": "circle", "x_m": 15, "y_m": 0.5 + 0.46, "radius_m": 0.5}]})
    assert not G.straight_line_blocked(open_w)  # 0.46 m from the body radius: clear by 1 cm


@pytest.mark.parametrize("kind", G.KINDS)
def test_every_generated_world_is_blocked_and_passable(kind):
    for seed in range(SEEDS_PER_KIND):
        w = G.generate(kind, seed)
        # independent check of "blocked": sample the straight line densely
        xs = np.linspace(w.start_x_m, w.goal_x_m, 2000)
        ys = np.linspace(w.start_y_m, w.goal_y_m, 2000)
        least = min(w.clearance_m(float(x), float(y)) for x, y in zip(xs[::4], ys[::4]))
        assert least < G.VEHICLE_RADIUS_M, (kind, seed)
        assert G.wide_path_exists(w, width_m=3.0), (kind, seed)
        assert w.clearance_m(w.start_x_m, w.start_y_m) >= G.KEEP_OUT_M
        assert math.hypot(w.goal_x_m - w.start_x_m, w.goal_y_m - w.start_y_m) == pytest.approx(G.LENGTH_M)


def test_generation_is_a_pure_function_of_kind_and_seed(tmp_path):
    a = G.generate("mixed", 7).to_dict()
    b = G.generate("mixed", 7).to_dict()
    c = G.generate("mixed", 8).to_dict()
    assert a == b
    assert a["obstacles"] != c["obstacles"]
    paths = G.write_worlds("wall", 3, 2, str(tmp_path))
    from host.world import load_world
    assert [load_world(p).name for p in paths] == ["wall-3", "wall-4"]


def test_unknown_kind_is_a_value_error():
    with pytest.raises(ValueError, match="unknown world kind 'maze'"):
        G.generate("maze", 0)


def test_content_label_tells_walls_houses_and_trees():
    from host.world import load_world
    assert G.content_label(G.generate("wall", 3)) == "wall"
    assert G.content_label(G.generate("corridor", 3)) == "wall"        # its side walls are thin boxes
    assert G.content_label(G.generate("forest", 3)) == "trees"
    assert G.content_label(load_world("thesis")) == "house"            # a tree, a pole and a house
    labels = {G.content_label(G.generate("mixed", s)) for s in range(1, 30)}
    assert labels == {"wall", "house", "trees"}


def _summary_and_text(runs):
    """bench's summary of runs given as (seed, success, extra fields), and its printed text."""
    from host.bench import summarise, format_summary
    rows = [dict({"seed": s, "success": ok, "collisions": 0, "min_clearance_m": 1.0, "path_efficiency": 0.5,
                  "end_reason": "goal" if ok else "time_limit", "steps": 10}, **extra) for s, ok, extra in runs]
    s = summarise(rows)
    text = format_summary({"worlds": len(rows), "kind": "mixed", "seed": 1, "target": "inprocess",
                           "preset": "project", "profile": "realistic", "speed_mps": 1.5, "rate_hz": 20.0,
                           "wall_time_s": 1.0, "avoidance": s, "baseline": None})
    return s, text


def test_bench_summary_breaks_results_down_by_content():
    s, text = _summary_and_text([(1, True, {"content": "wall"}), (2, False, {"content": "wall"}),
                                 (3, True, {"content": "trees"})])
    assert s["by_content"] == {"wall": {"worlds": 2, "success_rate": 0.5, "end_reasons": {"goal": 1, "time_limit": 1}},
                               "trees": {"worlds": 1, "success_rate": 1.0, "end_reasons": {"goal": 1}}}
    assert s["by_passage"] == {"?": {"worlds": 3, "success_rate": 0.6667, "end_reasons": {"goal": 2, "time_limit": 1}}}
    assert "wall       2 worlds:  50.0% success (goal 1, time_limit 1)" in text


@pytest.mark.parametrize("gap_m", [3.4, 4.2, 6.0])
def test_passage_width_finds_the_gap_of_a_hand_made_wall(gap_m):
    # the only way is the gap: its width is the passage, to the bisection's 0.1 m plus the
    # 0.25 m cells of the path check
    w = _wall_world(gap_m)
    assert G.passage_width_m(w) == pytest.approx(gap_m, abs=0.35)


def test_passage_width_limits_and_labels():
    def open_w(x_min):
        return World({"bounds_m": {"x_min": x_min, "x_max": 40, "y_min": -15, "y_max": 15},
                      "start": {"x_m": 0, "y_m": 0}, "goal": {"x_m": 30, "y_m": 0}, "obstacles": []})
    assert G.passage_width_m(open_w(-10)) == 12.0            # wider than the search: its top
    # the bounds count: a start 5 m from the edge leaves a path at most 10 m wide
    assert G.passage_width_m(open_w(-5)) == pytest.approx(10.0, abs=0.35)
    assert G.passage_width_m(_wall_world(2.5)) == 3.0        # below the guarantee: its bottom
    assert [G.passage_label(x) for x in (3.0, 3.49, 3.5, 4.9, 5.0, 12.0)] == [
        "3-3.5 m", "3-3.5 m", "3.5-4 m", "4-5 m", "5+ m", "5+ m"]


def test_bench_summary_breaks_results_down_by_passage():
    s, text = _summary_and_text([(1, False, {"passage_m": 3.2}), (2, True, {"passage_m": 3.3}),
                                 (3, True, {"passage_m": 7.5})])
    assert s["by_passage"] == {"3-3.5 m": {"worlds": 2, "success_rate": 0.5, "end_reasons": {"goal": 1, "time_limit": 1}},
                               "5+ m": {"worlds": 1, "success_rate": 1.0, "end_reasons": {"goal": 1}}}
    assert "by narrowest passage:" in text
    assert "3-3.5 m    2 worlds:  50.0% success (goal 1, time_limit 1)" in text
