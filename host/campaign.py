"""A bench campaign: the flights of a cartesian product of settings, as jobs an executor runs.

    cells = build_cells(speeds=[1.5, 3.0], presets=["project"], sweeps=[parse_sweep("vfh.safety_margin_cm=20,30")])
    jobs = campaign_jobs(cfg, cells)          # [(flight_id, job), ...]: every cell flies the same worlds
    row = fly_job(job)                        # one flight -> one row of host.results_store.COLUMNS

A job is a plain dict that fixes everything the flight depends on (world kind and seed, speed,
the board settings, target, profile, vehicle, pilot, fence, fault); its flight id is a hash of
it, so a rerun recognises the flights a store already holds. World i of a cell is
``generator.generate(kind, seed + i)`` flown with flight seed ``seed + i``, as in ``bench``.
"""
import functools
import hashlib
import itertools
import json
import os
import subprocess
import time

TUNING_SEED_LIMIT = 1000000   # seeds below it are for tuning; docs report figures from seeds above


class CampaignError(ValueError):
    """A malformed sweep, speed list or preset list."""


class Cell:
    """One point of the product: a speed, a preset and the swept settings on top of it."""

    def __init__(self, speed_mps, preset, settings, fault=None):
        self.speed_mps = speed_mps
        self.preset = preset
        self.settings = dict(settings)
        self.fault = fault

    def label(self):
        parts = [self.preset] + ["%s=%s" % kv for kv in sorted(self.settings.items())]
        if self.fault:
            parts.append("fault=" + self.fault)
        return " ".join(parts)


def parse_sweep(text):
    """'group.name=V1,V2,...' -> ("group.name", [v1, v2, ...]), each value checked against the
    board's parameter table."""
    from shared_algos.params import Config, parse_assignment
    if not isinstance(text, str) or "=" not in text:
        raise CampaignError("--sweep needs GROUP.NAME=V1,V2,..., got %r" % (text,))
    key, values = text.split("=", 1)
    key = key.strip()
    vals = []
    for v in values.split(","):
        if not v.strip():
            raise CampaignError("--sweep %s: an empty value in %r" % (key, values))
        k, val = parse_assignment("%s=%s" % (key, v.strip()))
        try:
            Config({k: val})
        except (TypeError, ValueError) as e:
            raise CampaignError("--sweep %s=%s: %s" % (key, v.strip(), e))
        if val in vals:
            raise CampaignError("--sweep %s: value %s given twice" % (key, v.strip()))
        vals.append(val)
    return key, vals


def parse_speeds(text, check):
    """'1.5,3,5' -> [1.5, 3.0, 5.0]; ``check`` validates one speed (the CLI's --speed-mps rule)."""
    out = []
    for v in text.split(","):
        try:
            out.append(check(v.strip()))
        except Exception as e:   # argparse.ArgumentTypeError or ValueError, one line either way
            raise CampaignError("--speeds: %r %s" % (v.strip(), e))
    if len(set(out)) != len(out):
        raise CampaignError("--speeds: a speed is given twice in %r" % text)
    return out


def parse_presets(text):
    from shared_algos.params import PRESETS
    out = [p.strip() for p in text.split(",")]
    for p in out:
        if p not in PRESETS:
            raise CampaignError("--presets: unknown preset %r (known: %s)" % (p, ", ".join(sorted(PRESETS))))
    if len(set(out)) != len(out):
        raise CampaignError("--presets: a preset is given twice in %r" % text)
    return out


def build_cells(speeds, presets, sweeps=(), faults=(None,)):
    """The cartesian product speeds x presets x sweep values (x faults), in a fixed order."""
    keys = [k for k, _v in sweeps]
    if len(set(keys)) != len(keys):
        raise CampaignError("--sweep: %s swept twice" % ", ".join(sorted(k for k in keys if keys.count(k) > 1)))
    cells = []
    for speed, preset, combo, fault in itertools.product(speeds, presets,
                                                         itertools.product(*[v for _k, v in sweeps]), faults):
        cells.append(Cell(speed, preset, dict(zip(keys, combo)), fault))
    return cells


def parse_fault_list(text):
    """bench --faults: 'all' (host.faults.DEFAULT_FAULTS), or a comma list of kinds (each with its
    default arguments and timing) and full KIND[:ARGS]@START_S[+DURATION_S] spellings."""
    from host.faults import DEFAULT_FAULTS, DEFAULT_PIN_FAULTS, KINDS, FaultError, kinds_text, parse_fault
    if text.strip() == "all":
        return list(DEFAULT_FAULTS)
    defaults = {d.split("@")[0].split(":")[0]: d for d in DEFAULT_FAULTS + DEFAULT_PIN_FAULTS}
    items = []
    for tok in text.split(","):
        tok = tok.strip()
        if items and tok.split(":")[0].split("@")[0] not in KINDS:
            items[-1] += "," + tok        # a sonar list: sonar-blind:4,5,6@5
        else:
            items.append(tok)
    out = []
    for it in items:
        spec = defaults.get(it, it) if "@" not in it else it
        try:
            parse_fault(spec)
        except FaultError as e:
            raise CampaignError("--faults: %s" % str(e).replace("--fault ", ""))
        if spec in out:
            raise CampaignError("--faults: %s given twice" % spec)
        out.append(spec)
    if not out:
        raise CampaignError("--faults: no fault given (kinds: %s, or all)" % kinds_text())
    return out


def flight_id(job):
    text = json.dumps(job, sort_keys=True, separators=(",", ":"))
    return hashlib.sha1(text.encode()).hexdigest()[:20]


def campaign_jobs(cfg, cells):
    """[(flight_id, job)]: for each cell every world with the avoidance, and, once per world and
    speed, the pilot-alone baseline (it does not depend on the board's settings)."""
    from shared_algos.params import preset_overrides
    jobs = []
    seen = set()
    for cell in cells:
        overrides = preset_overrides(cell.preset)
        overrides.update(cfg.board_overrides_extra)
        overrides.update(cell.settings)
        for i in range(cfg.worlds):
            s = cfg.seed + i
            common = {"kind": cfg.kind, "seed": s, "speed_mps": cell.speed_mps, "target": cfg.target,
                      "profile": cfg.profile, "rate_hz": cfg.rate_hz, "vehicle": cfg.vehicle,
                      "pilot": cfg.pilot, "fault": cell.fault}
            avoid = dict(common, role="avoid", preset=cell.preset, settings=cell.settings,
                         overrides=overrides, fence=cfg.fence, goal=cfg.goal, cell=cell.label())
            jobs.append((flight_id(avoid), avoid))
            if cfg.baseline:
                base = dict(common, role="baseline", target="pilot", preset="", settings={}, overrides={},
                            fence="off", goal="off", cell="baseline", fault=None)
                k = flight_id(base)
                if k not in seen:
                    seen.add(k)
                    jobs.append((k, base))
    return jobs


@functools.lru_cache(maxsize=None)
def code_rev():
    """The git commit of this checkout ('unknown' outside git): rows of other code are not mixed."""
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() if out.returncode == 0 else "unknown"


@functools.lru_cache(maxsize=4096)
def _world_facts(w):
    """(content label, passage width m) of a generated world."""
    from host.generator import content_label, passage_width_m
    return content_label(w), passage_width_m(w)


def fly_job(job):
    """Fly one job and return its store row. Never raises for a flight that fails: an exception
    inside the simulation becomes a row with end_reason 'exception' and the error's text."""
    from host.generator import generate
    from host.sim import SimConfig, run_sim
    t0 = time.monotonic()
    w = generate(job["kind"], job["seed"])
    try:
        cfg = SimConfig(world=w, target=job["target"], profile=job["profile"], speed_mps=job["speed_mps"],
                        seed=job["seed"], rate_hz=job["rate_hz"], keep_history=False,
                        board_overrides=job["overrides"], vehicle=job["vehicle"], pilot=job["pilot"],
                        fence=job["fence"], goal=job.get("goal", "world"), preset=job["preset"] or "project",
                        faults=(job["fault"],) if job["fault"] else ())
        m = run_sim(cfg).metrics
    except Exception as e:   # a crash is a result of the campaign, counted, not a lost flight
        m = {"success": False, "reached_goal": False, "collisions": 0, "end_reason": "exception",
             "failure": "%s: %s" % (type(e).__name__, e), "steps": 0}
    content, passage = _world_facts(w)   # generate() is deterministic: the world just flown
    return _row(job, m, content, passage, time.monotonic() - t0)


def _row(job, m, content, passage, wall_s):
    chatter = m.get("chatter") or {}
    faults = m.get("faults") or [{}]
    return {
        "flight_id": flight_id(job), "code_rev": code_rev(),
        "role": job["role"], "kind": job["kind"], "world_seed": job["seed"], "seed": job["seed"],
        "speed_mps": float(job["speed_mps"]), "preset": job["preset"],
        "settings": json.dumps(job["settings"], sort_keys=True), "cell": job["cell"],
        "fault": job["fault"] or "", "target": job["target"], "profile": job["profile"],
        "rate_hz": float(job["rate_hz"]), "fence": job["fence"], "goal": job.get("goal", "world"),
        "success": bool(m.get("success")), "reached_goal": bool(m.get("reached_goal")),
        "collisions": int(m.get("collisions") or 0), "end_reason": m.get("end_reason", ""),
        "failure": m.get("failure") or "",
        "min_clearance_m": m.get("min_clearance_m"), "path_efficiency": m.get("path_efficiency"),
        "flight_time_s": m.get("flight_time_s"), "goal_distance_m": m.get("goal_distance_m"),
        "steps": int(m.get("steps") or 0), "steer_offset_deg_mean": m.get("steer_offset_deg_mean"),
        "away_from_goal_s": m.get("away_from_goal_s"),
        "modes": json.dumps(m.get("modes") or {}, sort_keys=True),
        "roll_reversals_per_min": chatter.get("roll_reversals_per_min"),
        "yaw_reversals_per_min": chatter.get("yaw_reversals_per_min"),
        "roll_step_p95_us": chatter.get("roll_step_p95_us"),
        "yaw_step_p95_us": chatter.get("yaw_step_p95_us"),
        "mode_switches_per_min": chatter.get("mode_switches_per_min"),
        "fault_detect_s": faults[0].get("detect_delay_s"),
        "content": content, "passage_m": passage,
        "realtime_factor": m.get("realtime_factor"), "wall_s": round(wall_s, 3),
    }
