"""Simulator speed: the thesis flight with the host's fast code, its reference code and (optionally)
the code of an earlier revision, in turn.

    python -m host.sim_bench [--world thesis] [--targets inprocess,virtual] [--runs 3]
                             [--baseline REV] [--json]                    (make bench-sim)

Each run flies ``python -m host sim --world W --target T --json`` as its own process, once per
variant, rotating which goes first, so that all see the same machine:

- ``fast``: as it is (host.native's C kernels where they are built);
- ``reference``: with ``--reference`` (the vehicle's Pid objects, the numpy ray cast and sonar
  draws, the pure-Python frame CRC, every obstacle in each world query);
- ``baseline`` (with ``--baseline REV``): the checkout of git revision REV (``git archive`` into
  a temporary folder), flown by the same Python: the previous code, side by side.

Per target and variant it prints the medians over the runs of:

- the real-time factor of the loop alone (``realtime_factor``: simulated time / the loop's wall
  time), the same per CPU second of the loop (``cpu_realtime_factor``: this process's and the
  board process's; what one core does with nothing else to run; "-" for a revision without it)
  and the loop's wall time;
- the start-up: ``startup_s`` (from the Simulator's construction to the loop's start: world,
  sensors, the target opened and answering), the whole process's wall time and its CPU time
  (with the virtual board's, as the kernel accounts finished children);
- each part's mean wall time per control step (``loop_us_per_step``, host/part_timer.py);

and per target the ratio of each other variant's loop time and process CPU time to the fast
one's, run by run (median; the CPU ratio holds best on a busy machine). Every variant must fly the same trajectory: their steps.jsonl (every step's state,
commands and ranges) must be identical line for line, in every run. The run fails (exit 1) when
they differ or a flight fails to run. (A revision without per-part figures shows none.) The board's wall-clock timeouts (BOARD_SETTINGS) are set out of reach,
so that a busy machine delaying the virtual board cannot change its flight.
"""
import io
import json
import os
import resource
import subprocess
import sys
import tarfile
import tempfile
import time

from host.cli_types import EXIT_BAD_INPUT, OneLineParser, number
from host.part_timer import PARTS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VARIANTS = ("fast", "reference")    # and "baseline" with --baseline
# the board's wall-clock timeouts out of reach: a busy machine that delays the virtual board
# must not change its flight (the comparison is about the host's code); no cost of their own
BOARD_SETTINGS = ("pipeline.watchdog_timeout_us=5000000", "pipeline.sonar_stale_us=10000000")


def fly(world, target, reference, out_dir, root=ROOT):
    """One `sim` process of the checkout at ``root``; returns (metrics, process wall s, the
    steps.jsonl step lines)."""
    cmd = [sys.executable, "-m", "host", "sim", "--world", world, "--target", target, "--json",
           "--quiet", "--no-plot", "--out", out_dir] + (["--reference"] if reference else [])
    for kv in BOARD_SETTINGS:
        cmd += ["--set", kv]
    env = dict(os.environ, PYTHONPATH=root)
    t0 = time.monotonic()
    cpu0 = _children_cpu_s()
    r = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True)
    wall = time.monotonic() - t0
    cpu = _children_cpu_s() - cpu0
    try:
        metrics = json.loads(r.stdout)
    except ValueError:
        raise RuntimeError("`%s` printed no metrics (exit %d): %s"
                           % (" ".join(cmd[2:]), r.returncode, (r.stderr.strip() or "?").splitlines()[-1]))
    with open(os.path.join(out_dir, "steps.jsonl")) as f:
        steps = [line for line in f if '"type"' not in line[:12]]
    metrics["process_cpu_s"] = round(cpu, 3)
    return metrics, wall, steps


def _children_cpu_s():
    """User + system CPU seconds of this process's finished children (and theirs: the sim's
    virtual board), as the kernel accounts them."""
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _median(xs):
    xs = sorted(xs)
    n = len(xs)
    return xs[n // 2] if n % 2 else 0.5 * (xs[n // 2 - 1] + xs[n // 2])


def export_revision(rev, dest):
    """The checkout of git revision ``rev`` under dest (git archive); returns its folder. Raises
    RuntimeError naming the revision when git cannot produce it."""
    r = subprocess.run(["git", "-C", ROOT, "archive", "--format=tar", rev], capture_output=True)
    if r.returncode != 0:
        raise RuntimeError("--baseline %s: git archive failed: %s"
                           % (rev, (r.stderr.decode("utf-8", "replace").strip() or "?").splitlines()[-1]))
    folder = os.path.join(dest, "baseline")
    with tarfile.open(fileobj=io.BytesIO(r.stdout)) as tar:
        tar.extractall(folder)
    return folder


def _figures(m, wall):
    return {"realtime_factor": m["realtime_factor"], "cpu_realtime_factor": m.get("cpu_realtime_factor"),
            "loop_s": m["wall_time_s"],
            "startup_s": m["startup_s"], "process_s": round(wall, 3),
            "process_cpu_s": m.get("process_cpu_s", 0.0), "steps": m["steps"],
            "flight_time_s": m["flight_time_s"], "loop_us_per_step": m.get("loop_us_per_step")}


def run(world, targets, runs, baseline_root=None):
    """{target: {variant: [per-run figures], "loop_ratio": {variant: [...]}, "identical": bool}};
    the variants are VARIANTS, and "baseline" (the checkout at ``baseline_root``) when given."""
    variants = VARIANTS + (("baseline",) if baseline_root else ())
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for target in targets:
            res = {v: [] for v in variants}
            res["loop_ratio"] = {v: [] for v in variants[1:]}
            res["cpu_ratio"] = {v: [] for v in variants[1:]}
            res["identical"] = True
            first_steps = None
            for k in range(runs):
                order = variants[k % len(variants):] + variants[:k % len(variants)]
                got = {}
                for v in order:
                    d = os.path.join(tmp, "%s-%s-%d" % (target, v, k))
                    root = baseline_root if v == "baseline" else ROOT
                    m, wall, steps = fly(world, target, v == "reference", d, root=root)
                    if m["end_reason"] in ("target_timeout", "target_error"):
                        raise RuntimeError("%s %s: %s" % (target, v, m["failure"]))
                    got[v] = m
                    res[v].append(_figures(m, wall))
                    if first_steps is None:
                        first_steps = steps
                    elif steps != first_steps:
                        res["identical"] = False
                for v in variants[1:]:
                    res["loop_ratio"][v].append(got[v]["wall_time_s"] / max(got["fast"]["wall_time_s"], 1e-9))
                    res["cpu_ratio"][v].append(got[v]["process_cpu_s"] / max(got["fast"]["process_cpu_s"], 1e-9))
            out[target] = res
    return out


def summary(res):
    """Medians per target and variant (the figures the table prints)."""
    out = {}
    for target, r in res.items():
        variants = [v for v in r if v not in ("loop_ratio", "cpu_ratio", "identical")]
        t = {"identical": r["identical"], "variants": variants,
             "loop_ratio_over_fast": {v: round(_median(x), 2) for v, x in r["loop_ratio"].items()},
             "process_cpu_ratio_over_fast": {v: round(_median(x), 2) for v, x in r["cpu_ratio"].items()}}
        t["loop_ratio_ref_over_fast"] = t["loop_ratio_over_fast"]["reference"]
        for v in variants:
            rows = r[v]
            t[v] = {k: round(_median([x[k] for x in rows]), 3)
                    for k in ("realtime_factor", "loop_s", "startup_s", "process_s", "process_cpu_s")}
            cpu = [x["cpu_realtime_factor"] for x in rows]
            t[v]["cpu_realtime_factor"] = None if None in cpu else round(_median(cpu), 2)
            t[v]["steps"] = rows[0]["steps"]
            t[v]["flight_time_s"] = rows[0]["flight_time_s"]
            parts = [x["loop_us_per_step"] for x in rows]
            t[v]["loop_us_per_step"] = None if None in parts else {
                p: round(_median([x[p] for x in parts]), 1) for p in PARTS}
        out[target] = t
    return out


def table(world, runs, summ, baseline=None):
    lines = ["%s world, medians of %d runs (the variants take turns within a run)%s"
             % (world, runs, "; baseline = revision %s" % baseline if baseline else ""),
             "%-10s %-9s %7s %7s %7s %8s %9s %7s | per step, us: %s"
             % ("target", "variant", "rt x", "cpu x", "loop s", "start s", "process s", "cpu s",
                " ".join("%8s" % p for p in PARTS))]
    for target, t in summ.items():
        for v in t["variants"]:
            f = t[v]
            parts = f["loop_us_per_step"]
            cpu = f["cpu_realtime_factor"]
            lines.append("%-10s %-9s %7.1f %7s %7.3f %8.3f %9.3f %7.2f |               %s"
                         % (target, v, f["realtime_factor"], "%.1f" % cpu if cpu is not None else "-",
                            f["loop_s"], f["startup_s"], f["process_s"], f["process_cpu_s"],
                            " ".join("%8.1f" % parts[p] for p in PARTS) if parts else "(none)"))
        ratios = ", ".join("%s / fast %.2fx" % (v, x) for v, x in t["loop_ratio_over_fast"].items())
        cpu_ratios = ", ".join("%s / fast %.2fx" % (v, x) for v, x in t["process_cpu_ratio_over_fast"].items())
        lines.append("%-10s loop time %s; process CPU %s; %d steps, %.1f s of flight; trajectories %s"
                     % (target, ratios, cpu_ratios, t["fast"]["steps"], t["fast"]["flight_time_s"],
                        "identical" if t["identical"] else "DIFFER"))
    return "\n".join(lines)


def main(argv=None):
    ap = OneLineParser(prog="python -m host.sim_bench", description=__doc__.split("\n")[0])
    ap.add_argument("--world", default="thesis", help="built-in world or JSON file (default thesis)")
    ap.add_argument("--targets", default="inprocess,virtual",
                    help="comma-separated targets (default inprocess,virtual)")
    ap.add_argument("--runs", type=number(1, 50, integer=True), default=3,
                    help="runs per target, each flying both variants (1..50, default 3)")
    ap.add_argument("--baseline", metavar="REV",
                    help="also fly the code of git revision REV, side by side (default none)")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    a = ap.parse_args(argv)
    targets = [t for t in a.targets.split(",") if t]
    from host.targets import target_names
    from host.world import WorldError, load_world
    for t in targets:
        if t not in target_names():
            sys.stderr.write("error: --targets: unknown target %r (known: %s)\n" % (t, ", ".join(target_names())))
            return EXIT_BAD_INPUT
    try:
        load_world(a.world)
    except WorldError as e:
        sys.stderr.write("error: %s\n" % e)
        return EXIT_BAD_INPUT
    world = os.path.abspath(a.world) if os.path.exists(a.world) else a.world   # a baseline runs elsewhere
    with tempfile.TemporaryDirectory() as tmp:
        try:
            root = export_revision(a.baseline, tmp) if a.baseline else None
        except RuntimeError as e:
            sys.stderr.write("error: %s\n" % e)
            return EXIT_BAD_INPUT
        try:
            summ = summary(run(world, targets, a.runs, root))
        except RuntimeError as e:
            sys.stderr.write("error: %s\n" % e)
            return 1
    print(json.dumps({"world": a.world, "runs": a.runs, "baseline": a.baseline, "targets": summ}) if a.json
          else table(a.world, a.runs, summ, a.baseline))
    return 0 if all(t["identical"] for t in summ.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
