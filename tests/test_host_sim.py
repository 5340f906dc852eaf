"""Closed-loop flights: a simple world flown on inprocess and on virtual (pty + child process +
pyserial) reaches the goal, byte for byte the same flight; the pilot alone hits the tree; link
corruption is survived and counted; a silent target times out with a reason."""
import time

import pytest

from host.sim import SimConfig, run_sim
from host.world import World

ONE_TREE = {"name": "one-tree", "bounds_m": {"x_min": -5, "x_max": 30, "y_min": -12, "y_max": 12},
            "start": {"x_m": 0, "y_m": 0, "yaw_deg": 0}, "goal": {"x_m": 22, "y_m": 0, "radius_m": 2.0},
            "time_limit_s": 60, "obstacles": [{"kind": "circle", "x_m": 10, "y_m": 0.3, "radius_m": 0.4}]}


# The virtual board runs on its own wall clock; a loaded CI machine may starve it for longer than
# the default 200 ms watchdog, which would (rightly) change the flight. The equality test pins
# the wall-clock timeouts out of reach on both targets so it compares the protocol path only.
NO_WALL_CLOCK = {"pipeline.watchdog_timeout_us": 5000000, "pipeline.sonar_stale_us": 10000000}


def _fly(target, **kw):
    return run_sim(SimConfig(world=World(dict(ONE_TREE)), target=target, seed=1, **kw)).metrics


@pytest.fixture(scope="module")
def inprocess():
    return _fly("inprocess", board_overrides=NO_WALL_CLOCK)


def test_inprocess_reaches_the_goal_around_the_tree(inprocess):
    m = inprocess
    assert m["end_reason"] == "goal" and m["reached_goal"] and m["collisions"] == 0
    assert m["min_clearance_m"] > 0.5
    assert m["modes"]["steer"] > 0                    # the board really steered
    assert m["path_length_m"] > 20.0
    # the board's own count, read through STATUS: PING + FENCE + GOAL + every SENSOR + REQ_GRID + REQ_STATUS
    assert m["board"]["status"]["frames_ok"] == m["steps"] + 5
    assert m["goal"]["sent_s"] is not None and m["goal"]["states"][0]["status"] == "active"
    assert m["board"]["status"]["seq_gaps"] == 0      # one sequence counter for every host frame
    assert m["link"]["commands_lost"] == 0


def test_virtual_flies_the_same_flight_over_the_pty(inprocess):
    m = _fly("virtual", board_overrides=NO_WALL_CLOCK)
    assert m["target"] == "virtual"
    assert m["end_reason"] == "goal" and m["collisions"] == 0
    # same bytes in, same bytes out: the trajectory is identical to the in-process board's
    for k in ("steps", "path_length_m", "min_clearance_m", "modes"):
        assert m[k] == inprocess[k], k
    assert m["link"]["rejected"] == 0 and m["link"]["commands_lost"] == 0


def test_the_pilot_alone_hits_the_tree():
    m = _fly("pilot")
    assert m["end_reason"] == "collision" and m["collisions"] == 1
    assert m["min_clearance_m"] < 0.0
    assert 8.0 < m["path_length_m"] < 10.5            # the tree's face is 9.6 m out


def test_link_errors_on_virtual_are_survived_and_counted():
    m = _fly("virtual", link_error_rate=0.003)
    assert m["end_reason"] not in ("target_timeout", "target_error"), m["failure"]
    link = m["link"]
    assert link["bytes_corrupted"] > 50
    assert link["rejected"] > 0                       # frames the host threw away
    assert sum(link["board_errors"].values()) > 0     # frames the board threw away (ERROR frames)
    assert link["commands_lost"] > 0
    assert m["modes"]["lost"] == link["commands_lost"]


def test_board_watchdog_hovers_when_most_frames_are_lost():
    m = _fly("inprocess", link_error_rate=0.02, max_steps=200)
    link = m["link"]
    assert link["stale_commands"] > 0                 # FLAG_SENSOR_STALE hover COMMANDs arrived
    assert link["commands_lost"] > 100
    assert m["end_reason"] not in ("target_timeout", "target_error")


def test_a_target_that_stops_answering_times_out_with_a_reason():
    t0 = time.monotonic()
    m = run_sim(SimConfig(world=World(dict(ONE_TREE)), target="virtual", stall_timeout_s=1.0,
                          reply_timeout_s=0.5, virtual_args=("--board", "endpoint", "--hang-after", "30"))).metrics
    assert time.monotonic() - t0 < 15.0
    assert m["end_reason"] == "target_timeout"
    assert "stopped answering" in m["failure"] and "virtual" in m["failure"]
    assert m["success"] is False
    assert 20 <= m["steps"] <= 35


def test_a_board_process_that_dies_is_reported():
    m = run_sim(SimConfig(world=World(dict(ONE_TREE)), target="virtual",
                          virtual_args=("--board", "nonsense"))).metrics
    assert m["end_reason"] == "target_error"
    assert "exited with code" in m["failure"]


def _fly_result(target, **kw):
    return run_sim(SimConfig(world=World(dict(ONE_TREE)), target=target, seed=1,
                             board_overrides=NO_WALL_CLOCK, **kw))


def test_the_reference_implementations_fly_the_same_flight_and_are_put_back():
    from host import fast_crc
    from host.part_timer import PARTS
    from shared_algos import protocol as P
    fast = _fly_result("inprocess", max_steps=150)
    ref = _fly_result("inprocess", max_steps=150, reference=True)
    assert ref.metrics["reference"] and not fast.metrics["reference"]
    assert ref.history == fast.history and ref.hits == fast.hits        # every step, every echo
    assert P._frame_crc16 is fast_crc.crc16_c                           # the fast CRC is back
    for m in (fast.metrics, ref.metrics):
        assert sorted(m["loop_us_per_step"]) == sorted(PARTS)
        assert all(v >= 0.0 for v in m["loop_us_per_step"].values()) and m["startup_s"] > 0.0
    # the virtual board takes the reference CRC too (--crc python) and flies the same steps
    virt = _fly_result("virtual", max_steps=40, reference=True)
    assert virt.history["x_m"] == fast.history["x_m"][:40]
    assert virt.metrics["link"]["rejected"] == 0
