"""CPython micro-benchmark of the core stages: the literal thesis method vs the optimised one.

    python tools/bench_core.py [--json [OUT.json]] [--steps N] [--repeat R]
    make bench-core ARGS=--json

Both implementations run in the same process on the same inputs with the same number of calls:
a seeded flight state (the vehicle moving north through a field of obstacles, the global grid
built up over 300 steps), then per stage R rounds, each N calls of one chain and N calls of the
other, the literal one first in even rounds and the optimised one first in odd rounds, so both
see the same machine load. Reported: the minimum and the median of each, and the ratio of the
minima (the least disturbed figures of each).
"""
import json
import math
import os
import random
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

from host.cli_types import OneLineParser, number  # noqa: E402
from shared_algos import protocol as P  # noqa: E402
from shared_algos.ahrs import Ahrs  # noqa: E402
from shared_algos.global_grid import GlobalGrid  # noqa: E402
from shared_algos.literal import LiteralGlobalGrid, LiteralLocalGrid, LiteralVfh  # noqa: E402
from shared_algos.local_grid import LocalGrid  # noqa: E402
from shared_algos.params import Config  # noqa: E402
from shared_algos.pipeline import Pipeline  # noqa: E402
from shared_algos.sonar_layout import SonarLayout  # noqa: E402
from shared_algos.strategy import Strategy  # noqa: E402
from shared_algos import rc as RC  # noqa: E402
from shared_algos.vfh import Vfh  # noqa: E402

STAGES = ("ahrs", "local_grid", "global_grid", "vfh", "full_step")


def flight_inputs(steps=300, seed=7):
    """(ranges_cm, x_cm, y_cm, yaw_cdeg) per step: the vehicle flies north at 1.5 m/s (25 Hz)
    through seeded circular obstacles; ranges by exact ray-circle intersection on each beam axis."""
    rng = random.Random(seed)
    obstacles = [(rng.uniform(200, 6000), rng.uniform(-500, 500), rng.uniform(20, 80)) for _ in range(40)]
    layout = SonarLayout()
    out = []
    for k in range(steps):
        x = 6.0 * k
        y = 40.0 * math.sin(k / 40.0)
        yaw_cdeg = int(500 * math.sin(k / 30.0)) % 36000
        ranges = []
        for i in range(layout.count):
            b = math.radians(yaw_cdeg / 100.0 + layout.bearing_cdeg[i] / 100.0)
            dx, dy = math.cos(b), math.sin(b)
            best = None
            for (ox, oy, r) in obstacles:
                fx, fy = ox - x, oy - y
                t = fx * dx + fy * dy
                if t <= 0:
                    continue
                d2 = fx * fx + fy * fy - t * t
                if d2 > r * r:
                    continue
                hit = t - math.sqrt(r * r - d2)
                if best is None or hit < best:
                    best = hit
            mx = layout.max_cm[i]
            ranges.append(0 if best is None or best > mx else max(layout.min_cm[i], int(best)))
        out.append((ranges, int(x), int(y), yaw_cdeg))
    return out


def _call_us(fn, n):
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


class LiteralChain:
    """The literal thesis method end to end: float grids and VFH recomputed every step."""

    def __init__(self, cfg):
        self.layout = SonarLayout(cfg.sonar_rows)
        self.local = LiteralLocalGrid(self.layout, cfg.local_grid)
        self.grid = LiteralGlobalGrid(cfg.global_grid, cfg.local_grid)
        self.vfh = LiteralVfh(cfg.global_grid, cfg.vfh)
        self.strategy = Strategy(RC.calibrations_from_settings(cfg.rc, 4), cfg.strategy)
        self.ahrs = Ahrs(cfg.ahrs)

    def step(self, ranges, x, y, yaw, pilot):
        self.ahrs.update(0.01, -0.02, 0.005, 0.02, -0.01, -1.0, 20.0, 3.0, 40.0, 0.04)
        self.local.update(ranges)
        self.grid.update(self.local, x, y, yaw)
        d = self.vfh.step(self.grid.cert, yaw, yaw)
        return self.strategy.step(pilot, yaw, self.vfh, d)


class OptimisedChain(LiteralChain):
    def __init__(self, cfg):
        self.layout = SonarLayout(cfg.sonar_rows)
        self.local = LocalGrid(self.layout, cfg.local_grid)
        self.grid = GlobalGrid(cfg.global_grid, cfg.local_grid)
        self.vfh = Vfh(cfg.global_grid, cfg.vfh)
        self.strategy = Strategy(RC.calibrations_from_settings(cfg.rc, 4), cfg.strategy)
        self.ahrs = Ahrs(cfg.ahrs)


def stage_calls(chain, inputs):
    """Build up ``chain``'s grid over ``inputs``; returns (stage -> zero-argument call on the last
    input's state, occupied global cells)."""
    pilot = [1500, 1508, 1400, 1508]
    for (r, x, y, yaw) in inputs:
        chain.step(r, x, y, yaw, pilot)
    r, x, y, yaw = inputs[-1]
    calls = {
        "ahrs": lambda: chain.ahrs.update(0.01, -0.02, 0.005, 0.02, -0.01, -1.0, 20.0, 3.0, 40.0, 0.04),
        "local_grid": lambda: chain.local.update(r),
        "global_grid": lambda: chain.grid.update(chain.local, x, y, yaw),
        "vfh": lambda: chain.vfh.step(chain.grid.cert, yaw, yaw),
        "full_step": lambda: chain.step(r, x, y, yaw, pilot),
    }
    return calls, sum(1 for c in chain.grid.cert if c)


def interleaved(calls_a, calls_b, n, repeat):
    """Per stage, ``repeat`` rounds; in each round n calls of chain a and n of chain b (a first in
    even rounds, b first in odd ones), so both see the same machine load. Returns ({stage: [us
    per call, ...]} for a, the same for b)."""
    ta = dict((s, []) for s in STAGES)
    tb = dict((s, []) for s in STAGES)
    for k in range(repeat):
        for s in STAGES:
            if k % 2 == 0:
                ta[s].append(_call_us(calls_a[s], n))
                tb[s].append(_call_us(calls_b[s], n))
            else:
                tb[s].append(_call_us(calls_b[s], n))
                ta[s].append(_call_us(calls_a[s], n))
    return ta, tb


def median(v):
    v = sorted(v)
    m = len(v) // 2
    return v[m] if len(v) % 2 else 0.5 * (v[m - 1] + v[m])


def pipeline_step_us(inputs, n, repeat):
    """The real Pipeline.step (what the endpoint runs) on a SENSOR message, for reference."""
    p = Pipeline(Config())
    m = P.Message(P.MSG_SENSOR)
    m.imu_flags = P.IMU_VALID | 3
    m.accel_raw = [0, 0, 16384]
    m.rc_us = [1500, 1508, 1400, 1508, 2000, 0, 0, 0]
    m.gps_fix = 0
    m.sonar_fresh = 0x7FF
    t = [0]

    def one():
        t[0] += 40000
        m.t_us = t[0] & 0xFFFFFFFF
        p.step(m, t[0])
    for (r, _x, _y, _yaw) in inputs[:50]:
        m.range_cm = list(r)
        one()
    return min(_call_us(one, n) for _ in range(repeat))


def main(argv=None):
    ap = OneLineParser(prog="python tools/bench_core.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", metavar="OUT", nargs="?", const=os.path.join(ROOT, "out", "bench-core.json"),
                    help="also write the figures as JSON (default none; OUT defaults to out/bench-core.json)")
    ap.add_argument("--steps", type=number(1, 100000, integer=True), default=20,
                    help="timed calls per stage, chain and round (default 20)")
    ap.add_argument("--repeat", type=number(1, 1000, integer=True), default=7,
                    help="interleaved rounds, min and median reported (default 7)")
    a = ap.parse_args(argv)
    cfg = Config()
    inputs = flight_inputs()
    lit_calls, lit_occ = stage_calls(LiteralChain(cfg), inputs)
    opt_calls, opt_occ = stage_calls(OptimisedChain(cfg), inputs)
    lit, opt = interleaved(lit_calls, opt_calls, a.steps, a.repeat)
    pipe = pipeline_step_us(inputs, a.steps, a.repeat)
    rows = []
    print("CPython %s, core stages, us per call: %d calls per round, %d rounds, the two chains "
          "interleaved" % (sys.version.split()[0], a.steps, a.repeat))
    print("%-12s %12s %12s %12s %12s %9s" % ("stage", "literal min", "median", "optimised min", "median",
                                             "min ratio"))
    for s in STAGES:
        lmin, omin = min(lit[s]), min(opt[s])
        ratio = lmin / omin if omin > 0 else float("inf")
        rows.append({"stage": s, "literal_us_min": round(lmin, 2), "literal_us_median": round(median(lit[s]), 2),
                     "optimized_us_min": round(omin, 2), "optimized_us_median": round(median(opt[s]), 2),
                     "ratio_of_minima": round(ratio, 2)})
        print("%-12s %12.1f %12.1f %12.1f %12.1f %8.1fx" % (s, lmin, median(lit[s]), omin, median(opt[s]), ratio))
    print("occupied global cells at the timed state: literal %d, optimised %d" % (lit_occ, opt_occ))
    print("Pipeline.step (endpoint's full step incl. sensor handling): %.1f us (min of %d rounds)"
          % (pipe, a.repeat))
    if a.json:
        d = os.path.dirname(os.path.abspath(a.json))
        os.makedirs(d, exist_ok=True)
        with open(a.json, "w") as f:
            json.dump({"python": sys.version.split()[0], "calls_per_round": a.steps, "rounds": a.repeat,
                       "stages": rows, "pipeline_step_us": round(pipe, 2)}, f, indent=2)
        print("wrote", a.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
