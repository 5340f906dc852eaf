"""The wavefront planner (shared_algos.planner): out of a dead end the way in, straight for the
goal on open ground, an enclosed vehicle flagged GOAL_UNREACHABLE, arrival, the field and its
memory following the grid's shifts, and the integer bearing against math.atan2."""
import math

import pytest

from shared_algos import protocol as P
from shared_algos.global_grid import GlobalGrid, GlobalGridSettings
from shared_algos.planner import Planner, atan2_cdeg, steering, UNREACHED
from shared_algos.planner_settings import PlannerSettings
from shared_algos.goal import Plan
from shared_algos.trig import angle_diff_cdeg

ATAN2_ATOL_CDEG = 2     # the Q14 sine table is interpolated per degree: the bisection lands within 2 cdeg
N = 24
C = N // 2


def planner(enabled=True, **tuning):
    return Planner(PlannerSettings(enabled=enabled), GlobalGridSettings(), **tuning)


def grid_with(cells, cert=15):
    g = GlobalGrid()
    g.reset(0, 0)
    for r, c in cells:
        g.cert[r * N + c] = cert
    return g


def plan_once(pl, g, x_cm=0, y_cm=0, rec=None):
    """Steps until a plan has finished (at most a plan's worth of steps)."""
    rec = rec if rec is not None else Plan()
    s = pl.settings
    for _ in range(2 + s.max_sweeps * (N * N // s.cells_per_step + 1)):
        pl.step(g, x_cm, y_cm, rec)
        if pl.phase == 0 and pl.sweep:
            break
    return rec


def test_atan2_cdeg_matches_math_atan2():
    for n, e in [(1, 0), (0, 1), (-1, 0), (0, -1), (3, 4), (-3, 4), (-3, -4), (3, -4), (1000, 1), (1, 1000),
                 (2 ** 20, -2 ** 19), (-7, 2), (80, 80), (123456, 654321)]:
        want = math.degrees(math.atan2(e, n)) % 360.0 * 100.0
        got = atan2_cdeg(e, n)
        assert 0 <= got < 36000
        assert abs(((got - want) + 18000) % 36000 - 18000) <= ATAN2_ATOL_CDEG, (n, e, got, want)
    assert atan2_cdeg(0, 0) == 0


def test_open_ground_heads_for_the_goal():
    pl = planner()
    pl.set_goal(3000, 1500, 200)          # 30 m north, 15 m east: outside the grid
    rec = plan_once(pl, grid_with([]))
    assert rec.status == P.GOAL_ACTIVE
    want = math.degrees(math.atan2(1500, 3000)) * 100.0
    # the 8-connected field's steepest descent leans to the nearest multiple of 45 deg
    assert angle_diff_cdeg(rec.direction_cdeg, int(want)) <= 2000
    assert rec.direction_cdeg == 4500


def test_leaves_a_dead_end_the_way_it_came():
    """A U open to the south around the vehicle, its back wall between it and the goal north:
    the plan leads south, out of the mouth (the way in), not into the back wall."""
    walls = [(C + 5, c) for c in range(C - 4, C + 5)]                  # back wall, 4 m north
    walls += [(r, C - 4) for r in range(C - 4, C + 6)] + [(r, C + 4) for r in range(C - 4, C + 6)]
    pl = planner()
    pl.set_goal(2400, 0, 200)
    rec = plan_once(pl, grid_with(walls))
    assert rec.status == P.GOAL_ACTIVE
    assert 9000 < rec.direction_cdeg < 27000, rec.direction_cdeg       # southward
    # the pipeline steers along it: the pilot's intent (north, at the goal) is 90+ deg away
    assert steering(rec.direction_cdeg, 0, False, pl.settings)


def test_remembers_a_wall_the_grid_forgot():
    """Once blocked, a wall that fades below blocked_cert costs remembered_cost: the plan still
    leads out of the U."""
    walls = [(C + 5, c) for c in range(C - 4, C + 5)]
    walls += [(r, C - 4) for r in range(C - 4, C + 6)] + [(r, C + 4) for r in range(C - 4, C + 6)]
    pl = planner()
    pl.set_goal(2400, 0, 200)
    g = grid_with(walls)
    plan_once(pl, g)
    for r, c in walls[:9]:
        g.cert[r * N + c] = 1            # the back wall faded (free readings through it)
    rec = plan_once(pl, g)
    assert 9000 < rec.direction_cdeg < 27000, rec.direction_cdeg
    forgetful = planner(remembered_cost=0)
    forgetful.set_goal(2400, 0, 200)
    rec2 = plan_once(forgetful, g)
    assert not (9000 < rec2.direction_cdeg < 27000)                      # without memory: into it


def test_enclosed_vehicle_is_unreachable_and_gives_no_direction():
    ring = [(r, c) for r in range(C - 3, C + 4) for c in range(C - 3, C + 4)
            if max(abs(r - C), abs(c - C)) == 3]
    pl = planner()
    pl.set_goal(3000, 0, 200)
    rec = plan_once(pl, grid_with(ring))
    assert rec.status == P.GOAL_UNREACHABLE and rec.direction_cdeg == -1
    assert pl.dist[C * N + C] == UNREACHED


def test_arrival_and_disabled_planner():
    pl = planner()
    pl.set_goal(150, -100, 200)
    rec = Plan()
    pl.step(grid_with([]), 0, 0, rec)
    assert rec.status == P.GOAL_REACHED and rec.direction_cdeg == -1
    off = planner(enabled=False)
    off.set_goal(3000, 0, 200)
    off.step(grid_with([]), 0, 0, rec)
    assert rec.status == P.GOAL_ACTIVE and rec.direction_cdeg == -1    # held, not planned


def test_field_and_memory_follow_the_grid():
    pl = planner(visited_radius_cells=0)
    pl.set_goal(3000, 0, 200)
    g = grid_with([])
    rec = Plan()
    pl.step(g, 0, 0, rec)                         # aligned; the vehicle's cell visited
    assert pl.visited[C] >> C & 1
    pl.dist[5 * N + 7] = 42
    g.update_origin = None
    g.origin_n += 1                               # the grid moved one cell north, two west
    g.origin_e -= 2
    pl.step(g, 80, -160, rec)
    assert pl.dist[4 * N + 9] == 42               # the same world cell
    assert pl.visited[C - 1] >> (C + 2) & 1       # the old vehicle cell, now one row down, two right
    g.origin_n += 30                              # farther than the grid: everything forgotten
    pl.step(g, 2480, -160, rec)
    assert pl.visited[C - 1] == 0 and pl.dist[4 * N + 9] == UNREACHED


def test_settings_refuse_inverted_hysteresis():
    with pytest.raises(ValueError, match="steer_below_deg"):
        planner(steer_above_deg=20, steer_below_deg=30)
    with pytest.raises(ValueError, match="unknown planner tuning"):
        planner(no_such=1)
