"""VFH (thesis 4.1): hand-worked oracles, threshold rule, valleys, HOVER, tables, VFH+ options."""
import math
import random

import pytest
from hypothesis import given, settings as hsettings, strategies as st

from shared_algos.vfh import Vfh, VfhSettings, HOVER, cell_sector
from shared_algos.global_grid import GlobalGridSettings

N = 24
C = 12


def idx(dn, de):
    """Global cell index of the cell dn cells north and de cells east of the vehicle cell."""
    return (C + dn) * N + (C + de)


def grid(*cells):
    g = bytearray(N * N)
    for dn, de, v in cells:
        g[idx(dn, de)] = v
    return g


def test_constants_follow_eq_4_1_and_4_2():
    v = Vfh()
    assert v.ws_cm == 960 and v.d_max_cm == 1357          # 960 sqrt(2) = 1357.6
    assert v.weight_a - v.weight_b * v.d_max_cm == 0       # a - b d_max = 0
    assert v.weight[0] == 0                                # the farthest cell (corner) weighs 0
    assert v.weight[idx(0, 0)] == 0                        # the vehicle's own cell
    assert v.weight[idx(1, 0)] == 1357 - 80
    assert v.weight[idx(3, 4)] == 1357 - 400               # 240-320-400 triangle: exact distance
    # the rule: one certain cell at 240 cm -> 15^2 (1357 - 240)
    assert v.threshold == 225 * 1117 == 251325


def test_sector_table_cardinal_diagonal_and_against_atan2():
    v = Vfh()
    assert v.sector[idx(1, 0)] == 0       # north
    assert v.sector[idx(0, 1)] == 6       # east, exactly 90 deg -> sector 6 ([90, 105))
    assert v.sector[idx(-1, 0)] == 12     # south
    assert v.sector[idx(0, -1)] == 18     # west
    assert v.sector[idx(2, 2)] == 3       # exactly 45 deg -> sector 3
    assert v.sector[idx(-3, -3)] == 15    # exactly 225 deg
    assert v.sector[idx(1, -1)] == 21     # exactly 315 deg
    assert v.sector[idx(5, -1)] == 23     # 348.7 deg
    # every other cell against atan2, with its distance to the nearest sector edge recorded: table
    # building in float32 (MicroPython boards) is exact if no lattice bearing is closer than 1e-4 deg
    margin = 360.0
    for dn in range(-12, 12):
        for de in range(-12, 12):
            if dn == 0 and de == 0:
                continue
            b = math.degrees(math.atan2(de, dn)) % 360.0
            exact = dn == 0 or de == 0 or abs(dn) == abs(de)
            assert v.sector[idx(dn, de)] == int(b // 15) % 24 or exact
            if not exact:
                margin = min(margin, abs(b / 15 - round(b / 15)) * 15)
    assert margin > 1e-2


def test_one_obstacle_dead_ahead_by_hand():
    # GIVEN one certain cell 3 cells (240 cm) north of the vehicle, heading and target north.
    v = Vfh()
    d = v.step(grid((3, 0, 15)), 0, 0)
    # h_0 = 15^2 (1357 - 240) = 251325 = T; the 11-sector window spreads it over sectors 19..5
    assert list(v.hist) == [251325] + [0] * 23
    assert [k for k in range(24) if not v.free[k]] == [0, 1, 2, 3, 4, 5, 19, 20, 21, 22, 23]
    # ONE valley, sectors 6..18 (13 > 5: wide); the target sector 0 is blocked
    assert (v.valley_count, v.wide_count) == (1, 1)
    assert v.blocked and v.steer and v.k_target == 0 and v.k_fd == 0
    # nearest free sectors to k_FD = 0: 6 (+6) and 18 (-6), both density 0; 18's centre (277.5 deg)
    # is nearer the target than 6's (97.5 deg) -> k_n = 18, k_f = 18 - 5 = 13,
    # theta = (18 + 13)/2 = sector 15.5 -> (15.5 + 0.5) * 15 = 240 deg
    assert (v.k_n, v.k_f) == (18, 13)
    assert d == 24000
    assert (v.valley_start, v.valley_len) == (6, 13)


def test_heading_decides_the_side():
    v = Vfh()
    # same obstacle, heading 30 deg (sector 2): sector 6 is 4 away, 18 is 8 away -> k_n = 6, k_f = 11
    d = v.step(grid((3, 0, 15)), 0, 3000)
    assert (v.k_fd, v.k_n, v.k_f) == (2, 6, 11)
    assert d == (6 + 11 + 1) * 750 == 13500


def test_threshold_rule_single_far_cell_does_not_block_two_do():
    v = Vfh()
    # one certain cell at 320 cm: 225 * 1037 = 233325 < T -> clear, the target is kept
    d = v.step(grid((4, 0, 15)), 0, 0)
    assert d == 0 and not v.blocked and not v.steer and v.k_n == 0
    # add a second at (4, -1): d = isqrt(320^2 + 80^2) = 329 -> 225 * 1028 = 231300; sector 23
    # is inside sector 0's window: 233325 + 231300 >= T -> blocked
    d = v.step(grid((4, 0, 15), (4, -1, 15)), 0, 0)
    assert v.blocked and d != 0
    # a weak cell (c = 5, 1/9 of the squared certainty) even at 80 cm does not block
    d = v.step(grid((1, 0, 5)), 4500, 0)
    assert d == 0 and not v.blocked


def test_clear_heading_is_returned_exactly():
    v = Vfh()
    d = v.step(grid((3, 0, 15)), 18012, 18012)  # heading and target due south, away from the obstacle
    assert d == 18012 and not v.steer and not v.blocked and v.k_fd == 12 and v.k_target == 12


def test_blocked_heading_steers_into_the_valley_nearest_the_target():
    v = Vfh()
    # the obstacle 240 cm north blocks sectors 19..5 (smoothing l = 5); free 6..18 is one valley
    d = v.step(grid((3, 0, 15)), 18012, 0)      # heading north (blocked), target south (clear)
    assert v.blocked and v.steer and v.k_target == 12
    assert d == 18012                           # turn to the clear target
    # target north (blocked) too: k_n = the valley sector nearest the target: 6 and 18 are both
    # 6 away with equal (zero) density; sector 18's centre (277.5 deg) is 82.5 deg from the
    # heading, sector 6's (97.5 deg) 97.5 deg -> k_n = 18, k_f = 18 - 5 = 13
    d = v.step(grid((3, 0, 15)), 0, 0)
    assert (v.k_n, v.k_f) == (18, 13) and d == (18 + 13 + 1) * 750


def blocking_grid(v, free_sectors):
    """Every cell of every sector not in free_sectors certain (the others empty)."""
    g = bytearray(N * N)
    for i in range(N * N):
        if v.weight[i] and v.sector[i] not in free_sectors:
            g[i] = 15
    return g


def test_valley_of_exactly_five_is_narrow_six_is_wide():
    v = Vfh(settings=VfhSettings(smoothing_l=0))
    d = v.step(blocking_grid(v, {8, 9, 10, 11, 12}), 0, 0)
    assert d == HOVER and v.wide_count == 0 and v.valley_count == 1 and v.k_n == -1
    d = v.step(blocking_grid(v, {8, 9, 10, 11, 12, 13}), 0, 0)
    assert v.wide_count == 1
    # k_FD = 0: sector 8 is 8 away (cw), 13 is 11 away (ccw) -> k_n = 8, k_f = 13, theta = 10.5 -> 165 deg
    assert (v.k_n, v.k_f) == (8, 13) and d == 16500


def test_no_valley_hovers():
    v = Vfh()
    ring = [(dn, de, 15) for dn in range(-2, 3) for de in range(-2, 3) if max(abs(dn), abs(de)) == 2]
    assert v.step(grid(*ring), 0, 0) == HOVER
    assert v.wide_count == 0 and v.valley_count == 0 and v.blocked
    assert v.direction_cdeg == HOVER


def test_k_n_is_the_border_nearest_the_heading():
    v = Vfh(settings=VfhSettings(smoothing_l=0))
    g = blocking_grid(v, set(range(6, 19)))
    # heading and target inside the wide valley 6..18: clear, kept as it is
    d = v.step(g, 8 * 1500 + 100, 8 * 1500 + 100)
    assert d == 8 * 1500 + 100 and not v.steer and (v.k_fd, v.k_n) == (8, 8)
    # heading inside, target 0 blocked: keep to the target's side of the valley: border 6 (ties
    # with 18 on distance to the target; 6 is nearer the heading), k_f = 11
    d = v.step(g, 0, 8 * 1500 + 100)
    assert v.steer and (v.k_n, v.k_f) == (6, 11) and d == (6 + 11 + 1) * 750
    # heading in sector 2 (blocked): border 6 is 4 away, 18 is 8 away -> k_n = 6, k_f = 11
    d = v.step(g, 0, 2 * 1500)
    assert v.steer and (v.k_n, v.k_f) == (6, 11) and d == (6 + 11 + 1) * 750
    # heading in sector 21: border 18 is 3 away -> k_n = 18, k_f = 13
    d = v.step(g, 0, 21 * 1500)
    assert (v.k_n, v.k_f) == (18, 13) and d == (18 + 13 + 1) * 750


def test_smoothing_is_a_circular_window_sum():
    v = Vfh()
    rng = random.Random(2)
    for _ in range(20):
        g = bytearray(rng.randint(0, 15) if rng.random() < 0.05 else 0 for _ in range(N * N))
        v.step(g, rng.randrange(36000), rng.randrange(36000))
        h = list(v.hist)
        for k in range(24):
            assert v.smooth[k] == sum(h[(k + j) % 24] for j in range(-5, 6))
        # eq. 4.1/4.4 recomputed independently from the grid
        ref = [0] * 24
        for i in range(N * N):
            dn, de = i // N - C, i % N - C
            if g[i] and (dn or de):
                dd = math.isqrt((80 * dn) ** 2 + (80 * de) ** 2)
                ref[cell_sector(dn, de, 24)] += g[i] ** 2 * max(0, 1357 - dd)
        assert h == ref


@hsettings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 575), st.integers(0, 15)), max_size=40),
       st.integers(-10 ** 6, 10 ** 6), st.integers(-10 ** 6, 10 ** 6),
       st.sampled_from(["thesis", "vfh_plus"]))
def test_decision_invariants(cells, target, heading, profile):
    v = Vfh(settings=VfhSettings(profile=profile))
    g = bytearray(N * N)
    for i, c in cells:
        g[i] = c
    d = v.step(g, target, heading)
    assert d == HOVER or 0 <= d < 36000
    assert v.k_target == (target % 36000) // 1500
    if d == HOVER:
        assert v.wide_count == 0 and v.k_n == -1
        return
    assert v.free[v.k_n] and v.wide[v.k_n]
    assert v.vstart[v.k_f] == v.vstart[v.k_n] and v.free[v.k_f]   # k_f in the same valley
    if not v.steer:
        assert d == heading % 36000
    assert max(v.smooth) <= v.max_window_sum


def test_vfh_plus_enlargement_table_and_cost():
    s = VfhSettings(profile="vfh_plus")
    v = Vfh(settings=s)
    # cell 3 north: d = 240, r = 80 -> g = asin(1/3) = 19.47 deg -> bearings -19.5..19.5: sectors 22, 23, 0, 1
    i = idx(3, 0)
    assert (v.enl_lo[i], v.enl_count[i]) == (22, 4)
    # adjacent cell: r >= d -> g = 90 deg -> 180 deg + the edge sector = 13 sectors
    assert v.enl_count[idx(1, 0)] == 13
    d = v.step(grid((3, 0, 15)), 0, 0)
    # free 7..16; candidates 7 + 5/2 sectors = 150 deg and 16 - 5/2 = 210 deg, equal cost
    # 5*15000 + 2*15000 (no previous) -> the first (clockwise side) wins
    assert [k for k in range(24) if v.free[k]] == list(range(7, 17))
    assert d == 15000 and (v.k_n, v.k_f) == (7, 12)
    # heading 200 deg (free) but target 0 (blocked): cost selection, previous direction 150:
    # cost(150) = 75000 + 2*5000 + 0 = 85000; cost(210) = 75000 + 2*1000 + 2*6000 = 89000
    d = v.step(grid((3, 0, 15)), 0, 20000)
    assert d == 15000 and v.steer
    # heading and target 200 deg: clear, kept
    d = v.step(grid((3, 0, 15)), 20000, 20000)
    assert d == 20000 and not v.steer
    # heading 30 deg (sector 2, blocked), previous direction 200 deg:
    # cost(150) = 5*15000 + 2*12000 + 2*5000 = 109000; cost(210) = 75000 + 2*18000 + 2*1000 = 113000
    d = v.step(grid((3, 0, 15)), 0, 3000)
    assert d == 15000 and v.steer
    # heading 345 deg (sector 23), previous 150: cost(150) = 75000 + 2*19500 + 0 = 114000;
    # cost(210) = 75000 + 2*13500 + 2*6000 = 114000: tie -> the first candidate (150)
    d = v.step(grid((3, 0, 15)), 0, 34500)
    assert d == 15000


def test_vfh_plus_hysteresis_keeps_state_between_thresholds():
    s = VfhSettings(profile="vfh_plus", vehicle_radius_cm=0, safety_margin_cm=0, smoothing_l=0,
                    hysteresis_pct=50)
    v = Vfh(settings=s)
    assert v.threshold_low == v.threshold // 2
    k0 = v.sector[idx(3, 0)]
    v.step(grid((3, 0, 15)), 0, 0)          # 251325 >= T: blocked
    assert not v.free[k0]
    v.step(grid((3, 0, 12)), 0, 0)          # 144 * 1117 = 160848: between T/2 and T: stays blocked
    assert not v.free[k0]
    v.step(grid((3, 0, 10)), 0, 0)          # 111700 < T/2: free again
    assert v.free[k0]
    v.step(grid((3, 0, 12)), 0, 0)          # between: stays free
    assert v.free[k0]
    # the thesis profile has one threshold: 12 is free at once
    t = Vfh()
    t.step(grid((3, 0, 15)), 0, 0)
    t.step(grid((3, 0, 12)), 0, 0)
    assert t.free[k0]


def test_bad_input_and_settings():
    v = Vfh()
    for bad in (float("nan"), 1.5, None, True):
        with pytest.raises(ValueError, match="target_cdeg"):
            v.step(bytearray(576), bad, 0)
        with pytest.raises(ValueError, match="heading_cdeg"):
            v.step(bytearray(576), 0, bad)
    with pytest.raises(ValueError, match="576"):
        v.step(bytearray(100), 0, 0)
    for kw, name in [({"sectors": 0}, "vfh.sectors"), ({"sectors": 7}, "vfh.sectors"),
                     ({"sectors": 8, "smoothing_l": 4}, "vfh.smoothing_l"),
                     ({"profile": "vfh_star"}, "vfh.profile"),
                     ({"s_max": 0}, "vfh.s_max"), ({"wide_valley_sectors": 24}, "vfh.wide_valley_sectors")]:
        with pytest.raises(ValueError) as e:
            VfhSettings(**kw)
        assert name in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(ValueError, match="vfh.threshold_distance_cm"):
        Vfh(settings=VfhSettings(threshold_distance_cm=1357))
    with pytest.raises(ValueError, match="vfh.weight_b"):
        Vfh(settings=VfhSettings(weight_b=16))


def test_other_sector_counts():
    v = Vfh(GlobalGridSettings(), VfhSettings(sectors=36, smoothing_l=3))
    d = v.step(grid((3, 0, 15)), 0, 0)
    assert v.sector_cdeg == 1000 and d != HOVER and 0 <= d < 36000 and d % 500 == 0


def test_enlargement_edges_are_exact_or_far_from_a_sector_edge():
    # snap_floor() treats values within 1e-4 sector of an integer as exact edges; for the table to
    # be the same when built in float32 every other edge must be well clear of an integer.
    from shared_algos.vfh import SNAP_SECTORS
    s = VfhSettings(profile="vfh_plus")
    v = Vfh(settings=s)
    r = s.vehicle_radius_cm + s.safety_margin_cm
    closest = 1.0
    exact = 0
    for dn in range(-12, 12):
        for de in range(-12, 12):
            if dn == 0 and de == 0:
                continue
            d = math.hypot(80 * dn, 80 * de)
            if r >= d:
                continue
            beta = math.degrees(math.atan2(de, dn))
            g = math.degrees(math.asin(r / d))
            for x in ((beta - g) / 15.0, (beta + g) / 15.0):
                off = abs(x - round(x))
                if off < SNAP_SECTORS:
                    exact += 1
                else:
                    closest = min(closest, off)
    assert exact > 0            # r = 80 cm = 1 cell: tangents on the axes exist
    assert closest > 1e-3
    # the (1, -9) cell: bearing 270 + atan(1/9), g = asin(1/sqrt(82)) = atan(1/9): edge exactly 270
    i = idx(1, -9)
    assert (v.enl_lo[i], v.enl_count[i]) == (18, 1)


def test_side_hysteresis_keeps_going_round_the_same_side():
    # free sectors 6..10 and 13..18 (two wide valleys once merged? no: 11, 12 blocked): target 0
    v = Vfh(settings=VfhSettings(smoothing_l=0, wide_valley_sectors=3, side_hysteresis_sectors=3))
    g = blocking_grid(v, set(range(4, 9)) | set(range(17, 22)))
    # valleys 4..8 (cw side, 4 from the target) and 17..21 (ccw side, 3 from the target)
    v.step(g, 0, 0)
    assert v.k_n == 21                        # the nearer (ccw) border wins: 3 < 4
    # now the cw valley (2..6) is one sector nearer the target than the committed ccw one: kept
    g2 = blocking_grid(v, set(range(2, 7)) | set(range(17, 22)))
    v.step(g2, 0, 0)
    assert v.k_n == 21
    # without hysteresis the nearer cw border 2 is taken
    w = Vfh(settings=VfhSettings(smoothing_l=0, wide_valley_sectors=3))
    w.step(g, 0, 0)
    w.step(g2, 0, 0)
    assert w.k_n == 2
    # the ccw valley more than 3 sectors farther than the cw one (1 vs 6): the commitment yields
    g3 = blocking_grid(v, {1, 2, 3, 4, 5} | set(range(14, 19)))
    v.step(g3, 0, 0)
    assert v.k_n == 1


@pytest.mark.parametrize("profile", ["thesis", "vfh_plus"])
def test_proximity_sectors_hold_each_sectors_nearest_certain_cell(profile):
    # independent reference: atan2 and hypot over the cell centres (the vehicle at the centre
    # cell's centre), the cell's own sector (no enlargement), certainty >= near_cert_min
    import math
    import random
    from shared_algos.global_grid import GlobalGridSettings
    from shared_algos.vfh import VfhSettings
    gs = GlobalGridSettings()
    vs = VfhSettings(profile=profile, smoothing_l=0, window_cm=480)
    v = Vfh(gs, vs)
    rng = random.Random(5)
    n, c, cell = gs.size, gs.size // 2, gs.cell_cm
    for trial in range(20):
        cert = bytearray(n * n)
        for _ in range(rng.randint(0, 40)):
            cert[rng.randrange(n * n)] = rng.randint(1, 15)
        cert[c * n + c] = 0
        v.step(cert, 0, 0)
        want = [-1] * v.sectors
        for i in range(n * n):
            if cert[i] < vs.near_cert_min:
                continue
            dn, de = i // n - c, i % n - c
            d = math.isqrt((dn * cell) ** 2 + (de * cell) ** 2)
            if d >= v.d_max_cm:
                continue          # weight 0: outside the active window
            k = int(math.floor((math.degrees(math.atan2(de, dn)) % 360.0) / (360.0 / v.sectors) + 1e-9))
            if want[k] < 0 or d < want[k]:
                want[k] = d
        assert list(v.sector_near_cm) == want, trial
        near = [d for d in want if d >= 0]
        assert v.near_cm == (min(near) if near else -1)
