"""Many generated worlds, flown with the avoidance and with the pilot alone (the baseline).

    summary = run_bench(BenchConfig(kind="mixed", worlds=200, seed=0, workers=2))

World i is ``generator.generate(kind, seed + i)``; its flight seed is the same number, so a
bench is reproducible and a single world can be re-flown with
``python -m host sim --world <file from --save-worlds> --seed N``.
"""
import multiprocessing as mp
import time

from host.generator import generate, content_label, passage_width_m, passage_label
from host.progress import Progress
from host.sim import SimConfig, run_sim


class BenchConfig:
    def __init__(self, kind="mixed", worlds=20, seed=0, workers=1, target="inprocess",
                 profile="realistic", speed_mps=1.5, rate_hz=20.0, baseline=True, board_overrides=None,
                 vehicle=None, pilot=None, preset="project", fence="world"):
        self.kind = kind
        self.worlds = worlds
        self.seed = seed
        self.workers = workers
        self.target = target
        self.profile = profile
        self.speed_mps = speed_mps
        self.rate_hz = rate_hz
        self.baseline = baseline
        self.board_overrides = board_overrides or {}
        self.vehicle = vehicle or {}
        self.pilot = pilot or {}
        self.preset = preset   # label: board_overrides already hold its values
        self.fence = fence     # "world" or "off" (host.sim.SimConfig)


def _fly(job):
    kind, seed, target, profile, speed, rate_hz, overrides, vehicle, pilot, fence, with_passage = job
    w = generate(kind, seed)
    cfg = SimConfig(world=w, target=target, profile=profile, speed_mps=speed, seed=seed, rate_hz=rate_hz,
                    keep_history=False, board_overrides=overrides, vehicle=vehicle, pilot=pilot, fence=fence)
    m = run_sim(cfg).metrics
    keep = ("world", "target", "seed", "success", "reached_goal", "collisions", "min_clearance_m",
            "path_efficiency", "flight_time_s", "end_reason", "failure", "realtime_factor", "steps",
            "steer_offset_deg_mean", "away_from_goal_s", "modes", "goal_distance_m")
    out = {k: m[k] for k in keep}
    out["content"] = content_label(w)
    if with_passage:
        out["passage_m"] = passage_width_m(w)
    return out


def summarise(rows):
    n = len(rows)
    if n == 0:
        return {"worlds": 0}
    succ = [r for r in rows if r["success"]]
    clears = [r["min_clearance_m"] for r in rows if r["min_clearance_m"] is not None]
    eff = [r["path_efficiency"] for r in succ if r["path_efficiency"] is not None]
    reasons = {}
    for r in rows:
        reasons[r["end_reason"]] = reasons.get(r["end_reason"], 0) + 1
    steps = sum(r["steps"] for r in rows)
    return {"worlds": n, "success_rate": round(len(succ) / n, 4),
            "collision_rate": round(sum(1 for r in rows if r["collisions"]) / n, 4),
            "mean_min_clearance_m": round(sum(clears) / len(clears), 3) if clears else None,
            "mean_path_efficiency": round(sum(eff) / len(eff), 4) if eff else None,
            "end_reasons": reasons, "steps": steps,
            "failed_seeds": [r["seed"] for r in rows if not r["success"]],
            "by_content": _by_group(rows, lambda r: r.get("content", "?")),
            "by_passage": _by_group(rows, lambda r: passage_label(r["passage_m"]) if "passage_m" in r else "?")}


def _by_group(rows, key):
    """Success rate and end reasons per group: world content (host.generator.content_label) or
    the narrowest passage of the world's widest path (host.generator.passage_label)."""
    out = {}
    for r in rows:
        c = out.setdefault(key(r), {"worlds": 0, "success": 0, "end_reasons": {}})
        c["worlds"] += 1
        c["success"] += 1 if r["success"] else 0
        c["end_reasons"][r["end_reason"]] = c["end_reasons"].get(r["end_reason"], 0) + 1
    for c in out.values():
        c["success_rate"] = round(c.pop("success") / c["worlds"], 4)
    return out


def run_bench(cfg, show_progress=True):
    jobs = []
    for i in range(cfg.worlds):
        s = cfg.seed + i
        jobs.append(("avoid", (cfg.kind, s, cfg.target, cfg.profile, cfg.speed_mps, cfg.rate_hz,
                               cfg.board_overrides, cfg.vehicle, cfg.pilot, cfg.fence, True)))
        if cfg.baseline:
            jobs.append(("baseline", (cfg.kind, s, "pilot", cfg.profile, cfg.speed_mps, cfg.rate_hz, {},
                                      cfg.vehicle, cfg.pilot, "off", False)))
    prog = Progress(len(jobs), "bench %s x%d" % (cfg.kind, cfg.worlds), enabled=show_progress)
    t0 = time.monotonic()
    results = {"avoid": [], "baseline": []}
    if cfg.workers <= 1:
        for n, (which, job) in enumerate(jobs, 1):
            results[which].append(_fly(job))
            prog.update(n)
    else:
        ctx = mp.get_context("fork")
        with ctx.Pool(cfg.workers) as pool:
            it = pool.imap(_fly, [j for _w, j in jobs], chunksize=1)
            for n, ((which, _j), row) in enumerate(zip(jobs, it), 1):
                results[which].append(row)
                prog.update(n)
    prog.close()
    wall = time.monotonic() - t0
    # the world's passage width, computed once (in its avoidance job), for both summaries
    passage = {r["seed"]: r["passage_m"] for r in results["avoid"]}
    for r in results["baseline"]:
        r["passage_m"] = passage[r["seed"]]
    avoid = summarise(results["avoid"])
    sim_s = sum(r["flight_time_s"] for r in results["avoid"]) + sum(r["flight_time_s"] for r in results["baseline"])
    out = {"kind": cfg.kind, "worlds": cfg.worlds, "seed": cfg.seed, "target": cfg.target,
           "profile": cfg.profile, "preset": cfg.preset, "fence": cfg.fence, "speed_mps": cfg.speed_mps,
           "rate_hz": cfg.rate_hz,
           "workers": cfg.workers, "wall_time_s": round(wall, 2),
           "sim_time_s": round(sim_s, 1), "avoidance": avoid,
           "baseline": summarise(results["baseline"]) if cfg.baseline else None,
           "runs": results["avoid"]}
    return out


def format_summary(s):
    lines = ["bench: %d %s worlds (seeds %d..%d), %s target, %s preset, %s profile, %.1f m/s, %.0f Hz, %.1f s wall"
             % (s["worlds"], s["kind"], s["seed"], s["seed"] + s["worlds"] - 1, s["target"], s["preset"],
                s["profile"], s["speed_mps"], s["rate_hz"], s["wall_time_s"])]
    lines.append("%-22s %10s %10s" % ("", "avoidance", "baseline"))
    a = s["avoidance"]
    b = s["baseline"] or {}

    def f(v, pct=False):
        if v is None:
            return "-"
        return ("%.1f%%" % (100 * v)) if pct else ("%.3f" % v)
    lines.append("%-22s %10s %10s" % ("success rate", f(a.get("success_rate"), True), f(b.get("success_rate"), True)))
    lines.append("%-22s %10s %10s" % ("collision rate", f(a.get("collision_rate"), True), f(b.get("collision_rate"), True)))
    lines.append("%-22s %10s %10s" % ("mean min clearance m", f(a.get("mean_min_clearance_m")), f(b.get("mean_min_clearance_m"))))
    lines.append("%-22s %10s %10s" % ("mean path efficiency", f(a.get("mean_path_efficiency")), f(b.get("mean_path_efficiency"))))
    lines.append("end reasons (avoidance): %s" % ", ".join("%s %d" % kv for kv in sorted(a.get("end_reasons", {}).items())))
    for title, key in (("by content", "by_content"), ("by narrowest passage", "by_passage")):
        groups = a.get(key, {})
        if groups:
            lines.append("%s:" % title)
        for name, c in sorted(groups.items()):
            lines.append("  %-8s %3d worlds: %5.1f%% success (%s)" % (
                name, c["worlds"], 100 * c["success_rate"],
                ", ".join("%s %d" % kv for kv in sorted(c["end_reasons"].items()))))
    if a.get("failed_seeds"):
        fs = a["failed_seeds"]
        lines.append("failed seeds: %s%s" % (" ".join(map(str, fs[:30])), " ..." if len(fs) > 30 else ""))
    return "\n".join(lines)
