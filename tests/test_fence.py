"""Geofence (shared_algos.fence): painted cells against a per-cell reference, the never-close-in
rule, bad fences, the FENCE / FENCE_STATE messages through the endpoint, and the host sending it."""
import pytest
from hypothesis import given, settings, strategies as st

from shared_algos import protocol as P
from shared_algos.endpoint import BoardEndpoint
from shared_algos.fence import Fence, FenceSettings
from shared_algos.global_grid import GlobalGrid
from shared_algos.local_grid import LocalGrid
from shared_algos.params import Config
from shared_algos.sonar_layout import SonarLayout, RANGE_INVALID


def _grid_at(x_cm, y_cm):
    g = GlobalGrid()
    g.reset(x_cm, y_cm)
    return g


def _reference_outside(g, fence, x_cm, y_cm):
    """Per cell, straight from the definition: centre beyond the (margin-inset) box, with each
    side moved out to at least one cell beyond the vehicle."""
    cell = g.cell_cm
    m = fence.margin_cm
    lo_n = min(fence.north_min_cm + m, x_cm - cell)
    hi_n = max(fence.north_max_cm - m, x_cm + cell)
    lo_e = min(fence.east_min_cm + m, y_cm - cell)
    hi_e = max(fence.east_max_cm - m, y_cm + cell)
    out = set()
    for r in range(g.size):
        for c in range(g.size):
            n, e = g.world_cell(r, c)
            cn = n * cell + cell / 2.0
            ce = e * cell + cell / 2.0
            if cn < lo_n or cn > hi_n or ce < lo_e or ce > hi_e:
                out.add((r, c))
    return out


def _painted(g):
    return {(i // g.size, i % g.size) for i in range(g.size * g.size) if g.cert[i] == g.settings.cert_max}


def test_disabled_fence_paints_nothing():
    g = _grid_at(0, 0)
    f = Fence()
    assert f.enabled == 0
    assert f.paint(g, 0, 0) == 0
    assert not any(g.cert)


def test_far_fence_paints_nothing_and_near_fence_paints_the_rows_beyond():
    f = Fence(FenceSettings(enabled=1, north_min_cm=-5000, north_max_cm=5000, east_min_cm=-5000, east_max_cm=5000))
    g = _grid_at(0, 0)
    assert f.paint(g, 0, 0) == 0
    # 3 m below the north edge: rows whose centre lies beyond 50 m are full walls
    g = _grid_at(4700, 0)
    n = f.paint(g, 4700, 0)
    painted = _painted(g)
    assert n == len(painted) > 0
    rows = sorted({r for r, _c in painted})
    for r in rows:
        assert all((r, c) in painted for c in range(g.size))
        n_world, _e = g.world_cell(r, 0)
        assert n_world * 80 + 40 > 5000
    assert painted == _reference_outside(g, f, 4700, 0)


@settings(max_examples=300, deadline=None)
@given(x=st.integers(-3000, 3000), y=st.integers(-3000, 3000),
       nmin=st.integers(-2500, 0), nspan=st.integers(100, 4000),
       emin=st.integers(-2500, 0), espan=st.integers(100, 4000), margin=st.integers(0, 40))
def test_paint_matches_the_per_cell_reference(x, y, nmin, nspan, emin, espan, margin):
    f = Fence(FenceSettings(enabled=1, north_min_cm=nmin, north_max_cm=nmin + nspan, east_min_cm=emin,
                            east_max_cm=emin + espan, margin_cm=margin))
    g = _grid_at(x, y)
    n = f.paint(g, x, y)
    want = _reference_outside(g, f, x, y)
    assert _painted(g) == want
    assert n == len(want) == f.painted


def test_breach_never_boxes_the_vehicle_in():
    """GPS drift put the vehicle 2 m beyond the east edge: its own cell and every cell back
    toward the inside stay free, the cells farther out are fenced, so VFH steers it back in."""
    f = Fence(FenceSettings(enabled=1, north_min_cm=-1000, north_max_cm=1000, east_min_cm=-1000, east_max_cm=1000))
    x, y = 0, 1200
    g = _grid_at(x, y)
    f.paint(g, x, y)
    c = g.size // 2
    for r in range(g.size):
        n, _e = g.world_cell(r, 0)
        if -1000 <= n * 80 + 40 <= 1000:
            assert not any(g.cert[r * g.size + col] for col in range(c + 1))   # own cell and inward
        assert g.cert[r * g.size + c + 2] == g.settings.cert_max            # farther out: fenced


@pytest.mark.parametrize("kw, word", [
    (dict(north_min_cm=100, north_max_cm=100), "north_max_cm"),
    (dict(east_min_cm=500, east_max_cm=-500), "east_max_cm"),
    (dict(north_min_cm=-300, north_max_cm=300, margin_cm=300), "margin_cm"),
    (dict(north_max_cm=1.5), "north_max_cm"),
])
def test_bad_fence_settings_name_the_field(kw, word):
    with pytest.raises(ValueError, match=word):
        Config(dict(("fence." + k, v) for k, v in kw.items()))


def test_fence_setting_below_position_limit():
    with pytest.raises(ValueError, match="fence.north_min_cm"):
        Config({"fence.north_min_cm": -(1 << 30)})


def _fence_msg(**kw):
    v = dict(enabled=1, margin_cm=100, north_min_cm=-600, north_max_cm=4400, east_min_cm=-1500, east_max_cm=1500)
    v.update(kw)
    return P.Message(P.MSG_FENCE, **v)


def test_endpoint_sets_reports_and_keeps_the_fence():
    ep = BoardEndpoint()
    enc = P.Encoder()
    out = P.decode_all(ep.feed(enc.encode(_fence_msg()), 0))
    assert [m.msg_type for m in out] == [P.MSG_FENCE_STATE]
    assert (out[0].enabled, out[0].margin_cm, out[0].north_max_cm, out[0].east_min_cm) == (1, 100, 4400, -1500)
    f = ep.pipeline.fence
    assert (f.enabled, f.north_min_cm, f.north_max_cm, f.east_min_cm, f.east_max_cm, f.margin_cm) == \
        (1, -600, 4400, -1500, 1500, 100)
    # a bad box is refused with one ERROR naming the message, and the fence in force stays
    out = P.decode_all(ep.feed(enc.encode(_fence_msg(north_min_cm=5000)), 0))
    assert [(m.msg_type, m.code, m.detail) for m in out] == [(P.MSG_ERROR, P.ERR_BAD_PAYLOAD, P.MSG_FENCE)]
    assert ep.pipeline.fence.north_min_cm == -600
    out = P.decode_all(ep.feed(enc.encode(_fence_msg(enabled=2)), 0))
    assert out[0].code == P.ERR_BAD_PAYLOAD and ep.pipeline.fence.enabled == 1
    # RESET clears the map and home, not the fence; REQUEST REQ_FENCE reports it
    ep.feed(enc.encode(P.Message(P.MSG_RESET, what=2)), 0)
    out = P.decode_all(ep.feed(enc.encode(P.Message(P.MSG_REQUEST, what=P.REQ_FENCE)), 0))
    assert out[0].msg_type == P.MSG_FENCE_STATE and out[0].north_min_cm == -600


def test_pipeline_sees_the_fence_as_a_wall():
    """Hovering 1.5 m from the north edge with no sonar data: VFH is blocked ahead (north), and
    the nearest-obstacle report points at the fence, three cells north."""
    cfg = Config({"fence.enabled": 1, "fence.north_max_cm": 1000, "fence.north_min_cm": -1000,
                  "fence.east_min_cm": -1000, "fence.east_max_cm": 1000, "fence.margin_cm": 0})
    from shared_algos.pipeline import Pipeline
    p = Pipeline(cfg)
    p.local.update([RANGE_INVALID] * SonarLayout().count)
    p.grid.update(p.local, 850, 0, 0)
    assert p.fence.paint(p.grid, 850, 0) > 0
    direction = p.vfh.step(p.grid.cert, 0, 0)
    assert p.vfh.blocked
    assert direction != 0
    assert p.vfh.near_sector in (0, p.vfh.sectors - 1)
    assert p.vfh.near_cm == 240      # vehicle cell n=10 (centre 840 cm), first fenced row n=13 (1080 cm)


def test_host_sends_the_world_bounds_as_fence():
    from host.sim import SimConfig, run_sim
    from host.world import load_world
    w = load_world("thesis")
    m = run_sim(SimConfig(world=w, target="inprocess", keep_history=False, max_steps=5)).metrics
    want = {"enabled": 1, "margin_cm": Config().fence.margin_cm,
            "north_min_cm": round((w.x_min - w.start_x_m) * 100), "north_max_cm": round((w.x_max - w.start_x_m) * 100),
            "east_min_cm": round((w.y_min - w.start_y_m) * 100), "east_max_cm": round((w.y_max - w.start_y_m) * 100)}
    assert m["fence"] == want
    off = run_sim(SimConfig(world=w, target="inprocess", keep_history=False, max_steps=5, fence="off")).metrics
    assert off["fence"]["enabled"] == 0


def test_bad_fence_choice_is_rejected():
    from host.sim import SimConfig
    with pytest.raises(ValueError, match="--fence"):
        SimConfig(fence="bounds")


def test_a_board_without_the_fence_message_fails_fast_with_the_reason():
    """Older firmware answers FENCE with ERROR unknown_type: the run fails at once, naming it."""
    import time
    from host.targets import InProcessTarget, TargetError, TargetOptions
    t = InProcessTarget(TargetOptions())
    t.open()
    d = t.endpoint.decoder
    d.accept = tuple(a for a in d.accept if a != P.MSG_FENCE)     # as a board from before FENCE
    t0 = time.monotonic()
    with pytest.raises(TargetError, match="does not know the FENCE message.*--fence off"):
        t.set_fence(1, 100, -600, 4400, -1500, 1500)
    assert time.monotonic() - t0 < 1.0
    t.close()
    # and one that knows it confirms it
    t = InProcessTarget(TargetOptions())
    t.open()
    got = t.set_fence(1, 100, -600, 4400, -1500, 1500)
    assert (got.enabled, got.north_max_cm) == (1, 4400)
    with pytest.raises(TargetError, match="rejected the fence"):
        t.set_fence(1, 100, 600, 400, -1500, 1500)
    t.close()


def test_a_world_narrower_than_twice_the_margin_still_gets_a_valid_fence():
    from host.sim import SimConfig, run_sim
    from host.world import World
    w = World({"name": "slot", "frame": "NED", "bounds_m": {"x_min": -1, "x_max": 30, "y_min": -0.9, "y_max": 0.9},
               "start": {"x_m": 0, "y_m": 0}, "goal": {"x_m": 25, "y_m": 0, "radius_m": 0.8},
               "time_limit_s": 30, "obstacles": []}, source="slot")
    m = run_sim(SimConfig(world=w, target="inprocess", keep_history=False, max_steps=5)).metrics
    assert m["failure"] == "" and m["fence"]["enabled"] == 1
    assert m["fence"]["margin_cm"] == 89 < Config().fence.margin_cm        # (180 - 1) // 2
