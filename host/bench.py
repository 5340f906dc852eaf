"""Many generated worlds, flown with the avoidance and with the pilot alone (the baseline).

    summary = run_bench(BenchConfig(kind="mixed", worlds=200, seed=0, workers=2))

World i is ``generator.generate(kind, seed + i)``; its flight seed is the same number, so a
bench is reproducible and a single world can be re-flown with
``python -m host sim --world <file from --save-worlds> --seed N``.

A bench is a campaign (host.campaign): the cartesian product of ``speeds`` x ``presets`` x the
``sweeps``, each cell flying the same worlds, run by an executor (host.executors: local
processes or Dask) and, with ``store``, appended flight by flight to a results store
(host.results_store) that a rerun resumes from.
"""
import contextlib
import time

from host.campaign import TUNING_SEED_LIMIT, build_cells, campaign_jobs, fly_job
from host.executors import make_executor
from host.generator import passage_label
from host.progress import Progress


class BenchConfig:
    """``board_overrides``: the --set values, applied on top of each preset's own values.
    ``speeds`` and ``presets`` default to [speed_mps] and [preset]; ``sweeps``: [(key, [values])]."""

    def __init__(self, kind="mixed", worlds=20, seed=0, workers=1, target="inprocess",
                 profile="realistic", speed_mps=1.5, rate_hz=20.0, baseline=True, board_overrides=None,
                 vehicle=None, pilot=None, preset="project", fence="world", speeds=None, presets=None, goal="world",
                 sweeps=(), executor="local", scheduler=None, store=None, faults=()):
        self.kind = kind
        self.worlds = worlds
        self.seed = seed
        self.workers = workers
        self.target = target
        self.profile = profile
        self.speed_mps = speed_mps
        self.rate_hz = rate_hz
        self.baseline = baseline
        self.board_overrides_extra = dict(board_overrides or {})
        self.vehicle = vehicle or {}
        self.pilot = pilot or {}
        self.preset = preset
        self.fence = fence     # "world" or "off" (host.sim.SimConfig)
        self.goal = goal       # "world" or "off" (host.sim.SimConfig)
        self.speeds = list(speeds) if speeds else [speed_mps]
        self.presets = list(presets) if presets else [preset]
        self.sweeps = list(sweeps)
        self.executor = executor
        self.scheduler = scheduler
        self.store = store     # a host.results_store.ResultsStore, or None
        self.faults = list(faults)   # host.faults spellings: each flown beside the fault-free run

    def cells(self):
        return build_cells(self.speeds, self.presets, self.sweeps, [None] + self.faults)

    def uses_tuning_seeds(self):
        return self.seed < TUNING_SEED_LIMIT


def _run_jobs(cfg, jobs, prog):
    """Fly the jobs the store does not hold yet; returns {flight_id: row} for every job."""
    held = cfg.store.keys() if cfg.store is not None else set()
    wanted = {k for k, _j in jobs}
    rows = {}
    if held:
        rows = {r["flight_id"]: r for r in cfg.store.rows() if r["flight_id"] in wanted}
    todo = [(k, j) for k, j in jobs if k not in rows]
    done0 = len(rows)
    t0 = time.monotonic()
    prog.update(done0, _eta_note(done0, len(jobs), 0, t0))
    try:
        if not todo:
            return rows
        with _executor(cfg) as ex:
            for n, (key, row) in enumerate(ex.run(fly_job, todo), 1):
                if key in rows:
                    continue     # a flight run twice (a worker died after finishing it): kept once
                rows[key] = row
                if cfg.store is not None:
                    cfg.store.append(row)
                prog.update(done0 + n, _eta_note(done0 + n, len(jobs), n, t0))
    finally:
        if cfg.store is not None:
            cfg.store.flush()
        prog.close()
    return rows


def _executor(cfg):
    """cfg.executor: 'local' or 'dask' (opened and closed around this bench), or an executor the
    caller has opened already (kept open: host.campaign_bench reuses one cluster)."""
    if isinstance(cfg.executor, str):
        return make_executor(cfg.executor, cfg.scheduler, cfg.workers)
    return contextlib.nullcontext(cfg.executor)


def _eta_note(done, total, flown, t0):
    note = "%d/%d flights" % (done, total)
    el = time.monotonic() - t0
    if flown and done < total:
        eta = el / flown * (total - done)
        note += ", ETA %d:%02d" % (eta // 60, eta % 60)
    return note


def run_bench(cfg, show_progress=True):
    cells = cfg.cells()
    jobs = campaign_jobs(cfg, cells)
    prog = Progress(len(jobs), "bench %s x%d" % (cfg.kind, cfg.worlds), enabled=show_progress,
                    unit=None)   # _eta_note counts the flights and gives the time left
    t0 = time.monotonic()
    rows = _run_jobs(cfg, jobs, prog)
    wall = time.monotonic() - t0
    ordered = [rows[k] for k, _j in jobs]
    base_rows = [r for r in ordered if r["role"] == "baseline"]
    out_cells = []
    for cell in cells:
        label = cell.label()
        avoid = [r for r in ordered if r["role"] == "avoid" and r["cell"] == label
                 and r["speed_mps"] == cell.speed_mps]
        base = [r for r in base_rows if r["speed_mps"] == cell.speed_mps]
        out_cells.append({"cell": label, "speed_mps": cell.speed_mps, "preset": cell.preset, "fault": cell.fault,
                          "settings": cell.settings, "avoidance": summarise(avoid),
                          "baseline": summarise(base) if cfg.baseline else None, "runs": avoid})
    sim_s = sum(r["flight_time_s"] or 0.0 for r in ordered)
    first = out_cells[0]
    out = {"kind": cfg.kind, "worlds": cfg.worlds, "seed": cfg.seed, "target": cfg.target,
           "profile": cfg.profile, "preset": first["preset"], "fence": cfg.fence, "goal": cfg.goal,
           "speed_mps": first["speed_mps"], "rate_hz": cfg.rate_hz, "workers": cfg.workers,
           "executor": cfg.executor if isinstance(cfg.executor, str) else cfg.executor.name, "flights": len(jobs), "wall_time_s": round(wall, 2),
           "sim_time_s": round(sim_s, 1), "tuning_seeds": cfg.uses_tuning_seeds(),
           "avoidance": first["avoidance"], "baseline": first["baseline"], "runs": first["runs"]}
    if cfg.faults:
        out["faults"] = fault_table(ordered, cfg.faults)
        out_cells = [c for c in out_cells if c["fault"] is None]
        first = out_cells[0]
    if len(out_cells) > 1:
        out["cells"] = out_cells
    return out


CRASH_REASONS = ("exception", "target_timeout", "target_error")


def fault_table(rows, faults):
    """One entry per fault (the fault-free run first): runs, crashes (an exception, or a board
    that went silent), success rate, collisions, collisions_added (flights that collide with the
    fault and not without it, same world, speed and settings), and the board's detection delay."""
    avoid = [r for r in rows if r["role"] == "avoid"]
    clean = {(r["world_seed"], r["speed_mps"], r["settings"], r["preset"]): r for r in avoid if not r["fault"]}
    out = []
    for fault in [""] + list(faults):
        rs = [r for r in avoid if r["fault"] == fault]
        det = sorted(r["fault_detect_s"] for r in rs if r["fault_detect_s"] is not None)
        added = sum(1 for r in rs if r["collisions"] and not clean[(r["world_seed"], r["speed_mps"], r["settings"],
                                                                     r["preset"])]["collisions"])
        out.append({"fault": fault or "none", "runs": len(rs),
                    "crashes": sum(1 for r in rs if r["end_reason"] in CRASH_REASONS),
                    "success_rate": round(sum(1 for r in rs if r["success"]) / len(rs), 4) if rs else None,
                    "collisions": sum(1 for r in rs if r["collisions"]),
                    "collisions_added": added if fault else 0,
                    "detected": len(det),
                    "detect_s_median": det[len(det) // 2] if det else None,
                    "detect_s_max": det[-1] if det else None})
    return out


def format_fault_table(entries):
    lines = ["%-26s %5s %7s %8s %10s %6s %9s %11s %9s" % ("fault", "runs", "crashes", "success", "collisions",
                                                       "added", "detected", "median s", "max s")]
    for e in entries:
        f = lambda v: "-" if v is None else "%.2f" % v
        lines.append("%-26s %5d %7d %7.1f%% %10d %6d %9s %11s %9s" % (
            e["fault"], e["runs"], e["crashes"], 100 * (e["success_rate"] or 0), e["collisions"],
            e["collisions_added"], "%d/%d" % (e["detected"], e["runs"]) if e["fault"] != "none" else "-",
            f(e["detect_s_median"]), f(e["detect_s_max"])))
    return "\n".join(lines)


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
            "chatter": _mean_chatter(rows),
            "by_content": _by_group(rows, lambda r: r.get("content", "?")),
            "by_passage": _by_group(rows, lambda r: passage_label(r["passage_m"]) if "passage_m" in r else "?")}


CHATTER_KEYS = ("roll_reversals_per_min", "yaw_reversals_per_min", "roll_step_p95_us", "yaw_step_p95_us",
                "mode_switches_per_min")


def _mean_chatter(rows):
    """The mean of each chatter figure (host.chatter) over the flights that have it."""
    out = {}
    for k in CHATTER_KEYS:
        vals = [r[k] for r in rows if r.get(k) is not None]
        out[k] = round(sum(vals) / len(vals), 2) if vals else None
    return out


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


def format_summary(s):
    lines = ["bench: %d %s worlds (seeds %d..%d), %s target, %s profile, %.0f Hz, %d flights on %s, %.1f s wall"
             % (s["worlds"], s["kind"], s["seed"], s["seed"] + s["worlds"] - 1, s["target"], s["profile"],
                s["rate_hz"], s.get("flights", s["worlds"]), s.get("executor", "local"), s["wall_time_s"])]
    cells = s.get("cells") or [{"cell": s["preset"], "speed_mps": s["speed_mps"], "avoidance": s["avoidance"],
                                 "baseline": s["baseline"]}]
    for c in cells:
        lines.append("")
        lines.append("%s at %.1f m/s" % (c["cell"], c["speed_mps"]))
        lines.extend(_format_cell(c["avoidance"], c["baseline"] or {}))
    if s.get("faults"):
        lines.append("")
        lines.append("faults (avoidance, the same worlds and seeds):")
        lines.append(format_fault_table(s["faults"]))
    return "\n".join(lines)


def _format_cell(a, b):
    def f(v, pct=False):
        if v is None:
            return "-"
        return ("%.1f%%" % (100 * v)) if pct else ("%.3f" % v)
    lines = ["%-22s %10s %10s" % ("", "avoidance", "baseline")]
    lines.append("%-22s %10s %10s" % ("success rate", f(a.get("success_rate"), True), f(b.get("success_rate"), True)))
    lines.append("%-22s %10s %10s" % ("collision rate", f(a.get("collision_rate"), True), f(b.get("collision_rate"), True)))
    lines.append("%-22s %10s %10s" % ("mean min clearance m", f(a.get("mean_min_clearance_m")), f(b.get("mean_min_clearance_m"))))
    lines.append("%-22s %10s %10s" % ("mean path efficiency", f(a.get("mean_path_efficiency")), f(b.get("mean_path_efficiency"))))
    ch = a.get("chatter") or {}
    if ch.get("yaw_reversals_per_min") is not None:
        lines.append("chatter (avoidance, mean per flight): yaw %.1f reversals/min, p95 step %.0f us; roll %.1f/min, "
                     "p95 %.0f us; %.1f mode switches/min" % (
                         ch["yaw_reversals_per_min"], ch["yaw_step_p95_us"], ch["roll_reversals_per_min"],
                         ch["roll_step_p95_us"], ch["mode_switches_per_min"]))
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
    return lines
