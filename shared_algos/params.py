"""Every setting of the pipeline, in one place (the table behind docs/parameters.md).

    from shared_algos.params import Config
    cfg = Config()                                   # all defaults (the thesis profile)
    cfg = Config({"vfh.profile": "vfh_plus", "strategy.max_roll_deg": 12})
    cfg.vfh.profile                                  # per-stage Settings objects

Each stage module declares its own PARAMS rows (keyword-named ``param(...)`` rows: name, unit,
default, minimum, maximum or choices, thesis section, the value that disables the feature, help);
``Config`` validates overrides against them and ``all_params()`` lists them
for the documentation generator and for ``table_crc`` (sent in HELLO so the host can tell whether
a board runs the same parameter table).
"""
from shared_algos.ahrs import AhrsSettings
from shared_algos.nav import NavSettings
from shared_algos.local_grid import LocalGridSettings
from shared_algos.global_grid import GlobalGridSettings
from shared_algos.vfh import VfhSettings
from shared_algos.fence import FenceSettings
from shared_algos.strategy import StrategySettings
from shared_algos.rc import RcSettings
from shared_algos.ppm import PpmSettings
from shared_algos.pid_settings import PidSettings
from shared_algos.pipeline import PipelineSettings
from shared_algos.obstacle_distance_settings import ObstacleDistanceSettings
from shared_algos.planner_settings import PlannerSettings
from shared_algos.sonar_layout import DEFAULT_LAYOUT
from shared_algos.protocol import crc16

# (attribute on Config, Settings class); the order is the documentation's order.
GROUPS = (
    ("ahrs", AhrsSettings),
    ("rc", RcSettings),
    ("ppm", PpmSettings),
    ("pid", PidSettings),
    ("local_grid", LocalGridSettings),
    ("nav", NavSettings),
    ("global_grid", GlobalGridSettings),
    ("fence", FenceSettings),
    ("vfh", VfhSettings),
    ("strategy", StrategySettings),
    ("pipeline", PipelineSettings),
    ("planner", PlannerSettings),
    ("obstacle_distance", ObstacleDistanceSettings),
)


# Named sets of overrides. Every stage's own defaults (its PARAMS table) are the thesis's method,
# taken literally: "thesis" changes nothing. "project", the default of Config(), switches on the
# improvements the peers use (docs/design.md), each of which has a disable value in the table.
PRESETS = {
    "thesis": {},
    "project": {
        # VFH target from the pilot's yaw stick: the valley nearest the pilot's intent
        "pipeline.target_yaw_gain_pct": 100,
        # a smaller active window (the sonars see 4-7.65 m; a 9.6 m window made walls block from
        # 8 m away)
        "vfh.window_cm": 480,
        # VFH+ obstacle enlargement (vehicle radius + safety margin) instead of smoothing: l = 5
        # of 24 sectors spreads one obstacle over 165 deg and hides 4 m gaps; enlargement widens
        # a cell only by asin(r / d). Two thresholds (VFH+ hysteresis). The selection stays the
        # thesis's (cost weights 0) with the side commitment below. Every free sector is a
        # candidate valley (wide_valley_sectors 0, as in Borenstein & Koren's VFH: a narrow
        # valley is flown through its centre, eq. 4.6 with k_f at its far border): after the
        # enlargement a free sector already clears every cell by radius + margin, and a 4 m gap
        # seen from 4 m is only 2-3 sectors wide. 400 mixed worlds at 1.5 m/s: 91 % success
        # against 82.75 % with wide = 3 (4 sectors)
        "vfh.profile": "vfh_plus",
        "vfh.smoothing_l": 0,
        # enlargement r = 50 cm radius + 20 cm margin (the table's VFH+ default: 30): with the
        # velocity brake the margin no longer has to stand in for braking, and 4 m wall gaps seen
        # at an angle stay open. 400 mixed worlds at 1.5 m/s: 95.75 % against 94 % with 30 cm
        "vfh.safety_margin_cm": 20,
        "vfh.cost_target_mu1": 0,
        "vfh.cost_heading_mu2": 0,
        "vfh.cost_previous_mu3": 0,
        "vfh.wide_valley_sectors": 0,
        # keep going round the same side of an obstacle (stops left/right flip-flops at walls)
        "vfh.side_hysteresis_sectors": 4,
        # a hit needs 40/255 of an echo arc in the cell (thesis 3.2.1 probability): a 60 deg
        # MB1240 arc at 5 m, spread over ~7 cells, no longer paints ghost walls across gaps
        "global_grid.occ_hit_min": 40,
        # the geofence's painted wall stands 1 m inside the box: the board's position drifts
        # with the GPS (NEO-6M 2.5 m CEP) relative to the home fix (ArduPilot FENCE_MARGIN: 2 m)
        "fence.margin_cm": 100,
        # Borenstein's speed control, ArduPilot's lean-away, the pilot's own drift corrections
        # kept under the steering, and the pilot's yaw while hovering (to look around)
        "strategy.slow_pct": 100,
        # half the thesis's steering roll: in angle mode a held roll is a sideways acceleration
        # the board cannot measure (200 mixed worlds at 1.5 m/s: 0.5 % collisions, 10 deg: 5 %)
        "strategy.max_roll_deg": 5,
        # the lean-away brakes on the GPS velocity toward each proximity sector's nearest certain
        # cell (ArduPilot AC_Avoid's sqrt(2 a d) speed limit), not on distance alone: the distance rule leaned
        # back from every gap edge within 2.5 m and kept the vehicle out of 4 m wall gaps. Within
        # 4 m, so that 2.5 m/s can still stop (docs/design.md)
        "strategy.brake_mode": "velocity",
        "strategy.brake_distance_cm": 400,
        # ... also while the pilot passes through: the velocity rule leans only when closing too
        # fast, so it no longer costs the gaps the distance rule cost; it stops the side-swipes
        # of pass-through (corridors 96 % against 82 %) and the head-on collisions at 2.5 m/s
        # (4 % against 12.5 % of mixed worlds)
        "strategy.lean_in_passthrough": True,
        "strategy.roll_blend": "add",
        "strategy.hover_yaw": "pilot",
    },
}


class Config:
    """All stage settings. ``overrides``: dict of "group.name" -> value, applied over ``preset``
    (a PRESETS name). ``sonar_rows``: the sonar layout table (default
    shared_algos.sonar_layout.DEFAULT_LAYOUT)."""

    def __init__(self, overrides=None, sonar_rows=None, preset="project"):
        if preset not in PRESETS:
            raise ValueError("unknown preset %r (known: %s)" % (preset, ", ".join(sorted(PRESETS))))
        self.preset = preset
        merged = dict(PRESETS[preset])
        if overrides:
            for key in overrides:
                merged[key] = overrides[key]
        overrides = merged
        per = {}
        if overrides:
            for key in overrides:
                if not isinstance(key, str) or key.count(".") != 1:
                    raise ValueError("setting name %r must look like 'group.name' (e.g. 'vfh.profile')" % (key,))
                g, n = key.split(".")
                if g not in [x[0] for x in GROUPS]:
                    raise ValueError("unknown settings group '%s' in %r (known: %s)"
                                     % (g, key, ", ".join([x[0] for x in GROUPS])))
                per.setdefault(g, {})[n] = overrides[key]
        for g, cls in GROUPS:
            setattr(self, g, cls(**per.get(g, {})))
        self.sonar_rows = sonar_rows if sonar_rows is not None else DEFAULT_LAYOUT

    def as_dict(self):
        d = {}
        for g, _cls in GROUPS:
            s = getattr(self, g)
            for k, v in s.as_dict().items():
                d[g + "." + k] = v
        return d


def parse_assignment(text):
    """'group.name=value' -> (key, value): an int, a float, true/false, or else the string.
    (The value is validated by Config against the table.)"""
    if not isinstance(text, str) or "=" not in text:
        raise ValueError("a setting must look like group.name=value, got %r" % (text,))
    i = text.index("=")
    key = text[:i].strip()
    v = text[i + 1:].strip()
    if v in ("true", "false"):
        return key, v == "true"
    for conv in (int, float):
        try:
            return key, conv(v)
        except ValueError:
            pass
    return key, v


def preset_overrides(name):
    """The "group.name" overrides that turn the default preset ("project") into ``name``: what a
    host sends to a board that starts from its defaults."""
    if name not in PRESETS:
        raise ValueError("unknown preset %r (known: %s)" % (name, ", ".join(sorted(PRESETS))))
    out = dict(PRESETS[name])
    table = {}
    for g, row in all_params():
        table[g + "." + row[0]] = row[2]
    for key in PRESETS["project"]:
        if key not in out:
            out[key] = table[key]
    if name == "project":
        return {}
    return out


def all_params():
    """[(group, row), ...] for every setting, in documentation order."""
    out = []
    for g, cls in GROUPS:
        for row in cls.PARAMS:
            out.append((g, row))
    return out


def table_crc():
    """CRC-16 over the names and defaults of every setting (and the sonar layout)."""
    parts = []   # joined once: += on a growing str copies it every time (slow on a board)
    for g, row in all_params():
        parts.append("%s.%s=%s;" % (g, row[0], _canon(row[2])))
    for row in DEFAULT_LAYOUT:
        parts.append(",".join([_canon(v) for v in row]) + ";")
    return crc16("".join(parts).encode())


def board_table_crc():
    """table_crc() as generated at build time (shared_algos/tables_gen.py, frozen with the
    firmware: a board does not walk the table at boot); computed when no current one is there."""
    try:
        from shared_algos import tables_gen as T
        from shared_algos._compat import TABLES_VERSION
        if getattr(T, "VERSION", 0) == TABLES_VERSION and hasattr(T, "PARAMS_CRC"):
            return T.PARAMS_CRC
    except ImportError:
        pass
    return table_crc()


def _canon(v):
    """Platform-independent text of a default (floats in milli-units: float32 boards print
    floats differently)."""
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, float):
        return "%dm" % int(round(v * 1000))
    return str(v)
