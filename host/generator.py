"""Seeded world generator: kinds ``forest``, ``wall`` (a wall with a gap), ``corridor``, ``mixed``,
and the harder ``culdesac``, ``offset_gap``, ``staggered``, ``dense_forest``, ``poles``, ``long``
and ``hard`` (one of those six per seed). docs/worlds.md describes each.

Every world it returns has been checked to
1. block the straight line from start to goal (flying it, the vehicle's 0.45 m body would hit
   something), and
2. have a path at least ``path_width_for(kind, seed)`` wide from start to goal (``PATH_WIDTH_M``,
   3 m, for every kind but ``dense_forest``, whose guarantee is ``DENSE_PATH_WIDTH_M``, 2 m): a
   flood fill on a ``CHECK_CELL_M`` grid whose free cells keep half the width from every
   obstacle and from the bounds reaches the goal circle.
A candidate that fails either check is thrown away and the next one drawn from the same seeded
stream, so ``generate(kind, seed)`` is a pure function of its arguments.
"""
import json
import math
import os
import weakref

import numpy as np

from host import native
from host.vehicle import VehicleSettings

from host.world import World

# new kinds go at the end: a kind's index seeds its stream, so the others' worlds never change
KINDS = ("forest", "wall", "corridor", "mixed",
         "culdesac", "offset_gap", "staggered", "dense_forest", "poles", "long", "hard")
HARD_PARTS = ("culdesac", "offset_gap", "staggered", "dense_forest", "poles", "long")
PATH_WIDTH_M = 3.0
DENSE_PATH_WIDTH_M = 2.0  # dense_forest: 0.55 m either side of the 0.45 m body
MIN_PATH_WIDTH_M = DENSE_PATH_WIDTH_M
CHECK_CELL_M = 0.25
VEHICLE_RADIUS_M = VehicleSettings().radius_m   # the simulated body's: what the path checks keep clear
LENGTH_M = 36.0          # start at x=0, goal at x=LENGTH_M (north)
HALF_WIDTH_M = 15.0
LONG_LENGTH_M = 120.0    # the long kind's start-goal distance
KEEP_OUT_M = 2.5         # nothing within this of the start or the goal
MAX_TRIES = 200


def _circle(x, y, r):
    return {"kind": "circle", "x_m": round(float(x), 3), "y_m": round(float(y), 3), "radius_m": round(float(r), 3)}


def _box(x0, y0, x1, y1):
    x0, x1 = sorted((float(x0), float(x1)))
    y0, y1 = sorted((float(y0), float(y1)))
    return {"kind": "polygon", "points_m": [[round(x0, 3), round(y0, 3)], [round(x0, 3), round(y1, 3)],
                                            [round(x1, 3), round(y1, 3)], [round(x1, 3), round(y0, 3)]]}


def _rotated_box(cx, cy, length, width, angle_rad):
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    pts = []
    for dx, dy in ((-length / 2, -width / 2), (-length / 2, width / 2), (length / 2, width / 2), (length / 2, -width / 2)):
        pts.append([round(cx + c * dx - s * dy, 3), round(cy + s * dx + c * dy, 3)])
    return {"kind": "polygon", "points_m": pts}


def _trees(rng, n, x_lo, x_hi, y_lo, y_hi, r_lo=0.15, r_hi=0.45, spacing_m=2.0, existing=()):
    out = []
    pts = [(o["x_m"], o["y_m"]) for o in existing if o["kind"] == "circle"]
    tries = 0
    while len(out) < n and tries < n * 30:
        tries += 1
        x = rng.uniform(x_lo, x_hi)
        y = rng.uniform(y_lo, y_hi)
        if any(math.hypot(x - a, y - b) < spacing_m for a, b in pts):
            continue
        pts.append((x, y))
        out.append(_circle(x, y, rng.uniform(r_lo, r_hi)))
    return out


def _line_blocker(rng, x_lo, x_hi):
    """A tree or pole right on the straight line."""
    return _circle(rng.uniform(x_lo, x_hi), rng.uniform(-0.3, 0.3), rng.uniform(0.2, 0.5))


def _wall_with_gap(rng, x, gap_centre, gap_w, thickness=0.3, y_extent=HALF_WIDTH_M):
    a = gap_centre - gap_w / 2.0
    b = gap_centre + gap_w / 2.0
    out = []
    if a > -y_extent:
        out.append(_box(x, -y_extent, x + thickness, a))
    if b < y_extent:
        out.append(_box(x, b, x + thickness, y_extent))
    return out


def _forest(rng):
    obs = [_line_blocker(rng, 8.0, LENGTH_M - 8.0)]
    obs += _trees(rng, int(rng.integers(14, 26)), 5.0, LENGTH_M - 4.0, -11.0, 11.0, existing=obs)
    return obs


def _wall(rng):
    x = rng.uniform(12.0, LENGTH_M - 12.0)
    side = rng.choice([-1.0, 1.0])
    gap_w = rng.uniform(3.8, 5.5)
    centre = side * rng.uniform(gap_w / 2 + 0.8, 7.0)
    obs = _wall_with_gap(rng, x, centre, gap_w)
    if rng.random() < 0.4:   # a second wall, gap on the other side
        x2 = x + rng.uniform(7.0, 10.0)
        if x2 < LENGTH_M - 5.0:
            obs += _wall_with_gap(rng, x2, -side * rng.uniform(gap_w / 2 + 0.8, 6.0), rng.uniform(3.8, 5.5))
    return obs


def _corridor(rng):
    half = rng.uniform(3.5, 5.0)
    x0, x1 = 4.0, LENGTH_M - 4.0
    obs = [_box(x0, -half - 0.3, x1, -half), _box(x0, half, x1, half + 0.3)]
    n = int(rng.integers(2, 4))
    xs = np.linspace(x0 + 6.0, x1 - 6.0, n) + rng.uniform(-1.0, 1.0, n)
    side = rng.choice([-1.0, 1.0])
    for i, x in enumerate(xs):
        s = side if i % 2 == 0 else -side
        depth = 2 * half - rng.uniform(3.7, 4.5)     # leaves 3.7-4.5 m beside the box
        if i == 0:
            depth = max(depth, half + 0.6)           # the first one covers the line
        y_wall = s * half
        obs.append(_box(x, y_wall, x + rng.uniform(1.0, 2.5), y_wall - s * depth))
    return obs


def _mixed(rng):
    features = rng.choice(["house", "wall", "trees", "pole"], size=int(rng.integers(2, 4)), replace=True)
    xs = np.sort(rng.uniform(8.0, LENGTH_M - 8.0, len(features)))
    obs = _features(rng, features, xs)
    obs += _trees(rng, int(rng.integers(2, 8)), 5.0, LENGTH_M - 4.0, -12.0, 12.0, existing=obs)
    return obs


def _culdesac(rng):
    """A U open toward the start, its back wall across the line, nothing between the start and
    it; the way on is around it."""
    inner = rng.uniform(6.0, 9.0)            # inside width
    depth = rng.uniform(5.0, 9.0)
    x_back = rng.uniform(16.0, 24.0)
    yc = rng.uniform(-1.0, 1.0)
    t = 0.3
    a, b = yc - inner / 2.0, yc + inner / 2.0
    obs = [_box(x_back, a - t, x_back + t, b + t),           # the back wall
           _box(x_back - depth, a - t, x_back, a),           # west arm
           _box(x_back - depth, b, x_back, b + t)]           # east arm
    trees = _trees(rng, int(rng.integers(0, 6)), 5.0, LENGTH_M - 4.0, -12.0, 12.0, existing=obs)
    approach = (-HALF_WIDTH_M, a - t - 1.5, x_back + t + 1.5, b + t + 1.5)   # the U and the way into it
    return obs + [c for c in trees if not _inside(c, approach)]


def _inside(circle, box):
    x0, y0, x1, y1 = box
    return x0 <= circle["x_m"] <= x1 and y0 <= circle["y_m"] <= y1


def _offset_gap(rng):
    """A wall across the world whose gap's centre is 8-11 m off the straight line."""
    gap_w = rng.uniform(3.8, 5.5)
    centre = rng.choice([-1.0, 1.0]) * rng.uniform(8.0, 11.0)
    obs = _wall_with_gap(rng, rng.uniform(14.0, 22.0), centre, gap_w)
    return obs + _trees(rng, int(rng.integers(0, 6)), 5.0, LENGTH_M - 4.0, -12.0, 12.0, existing=obs)


def _staggered(rng):
    """Two walls 3.5-5 m apart, their gaps on opposite sides of the line: a zig-zag."""
    x = rng.uniform(12.0, 20.0)
    side = rng.choice([-1.0, 1.0])
    obs = []
    for i, dx in enumerate((0.0, rng.uniform(3.5, 5.0))):
        gap_w = rng.uniform(3.8, 5.5)
        s = side if i == 0 else -side
        obs += _wall_with_gap(rng, x + dx, s * rng.uniform(gap_w / 2 + 0.8, 6.0), gap_w)
    return obs


def _dense_forest(rng):
    """Trees packed so that neighbours' trunks leave about 2 m (1.8 m at least) between them."""
    obs = [_line_blocker(rng, 8.0, LENGTH_M - 8.0)]
    return obs + _packed_trees(rng, 260, 5.0, LENGTH_M - 4.0, -13.0, 13.0, gap_m=1.8, existing=obs)


def _packed_trees(rng, n, x_lo, x_hi, y_lo, y_hi, gap_m, existing, r_lo=0.15, r_hi=0.45):
    """Up to n trees, each at least gap_m from every other trunk's surface."""
    placed = [(o["x_m"], o["y_m"], o["radius_m"]) for o in existing if o["kind"] == "circle"]
    out = []
    for _ in range(n * 4):
        if len(out) >= n:
            break
        x, y, r = rng.uniform(x_lo, x_hi), rng.uniform(y_lo, y_hi), rng.uniform(r_lo, r_hi)
        if any(math.hypot(x - a, y - b) < r + c + gap_m for a, b, c in placed):
            continue
        placed.append((x, y, r))
        out.append(_circle(x, y, r))
    return out


def _poles(rng):
    """1-3 fields of thin poles (radius 0.04-0.10 m, 3.2 m apart), one pole on the line."""
    obs = []
    xs = np.sort(rng.uniform(9.0, LENGTH_M - 9.0, int(rng.integers(1, 4))))
    for x in xs:
        obs.append(_circle(rng.uniform(x - 1.0, x + 1.0), rng.uniform(-0.3, 0.3), rng.uniform(0.04, 0.10)))
        obs += _trees(rng, int(rng.integers(8, 20)), x - 4.0, x + 4.0, -9.0, 9.0,
                      r_lo=0.04, r_hi=0.10, spacing_m=3.2, existing=obs)
    return obs


def _features(rng, names, xs):
    """The mixed kind's features (house, wall with a gap, tree cluster, pole) at xs along the way."""
    obs = []
    for f, x in zip(names, xs):
        if f == "house":
            L = rng.uniform(4.0, 8.0)
            W = rng.uniform(4.0, 7.0)
            obs.append(_rotated_box(x, rng.uniform(-2.0, 2.0), L, W, rng.uniform(-0.5, 0.5)))
        elif f == "wall":
            gap_w = rng.uniform(3.8, 5.5)
            side = rng.choice([-1.0, 1.0])
            obs += _wall_with_gap(rng, x, side * rng.uniform(gap_w / 2 + 0.8, 6.0), gap_w, y_extent=rng.uniform(8, 15))
        elif f == "trees":
            obs.append(_line_blocker(rng, x - 1.0, x + 1.0))
            obs += _trees(rng, int(rng.integers(3, 8)), x - 4.0, x + 4.0, -8.0, 8.0, existing=obs)
        else:
            obs.append(_circle(x, rng.uniform(-0.3, 0.3), rng.uniform(0.1, 0.2)))
    return obs


def _long(rng):
    """A 120 m course: 7-9 features 11-15 m apart, at least one wall, one house and one tree
    cluster among them, plus scattered trees."""
    n = int(rng.integers(7, 10))
    names = ["wall", "house", "trees"] + list(rng.choice(["house", "wall", "trees", "pole"], size=n - 3))
    names = [names[i] for i in rng.permutation(n)]
    xs = np.linspace(12.0, LONG_LENGTH_M - 12.0, n) + rng.uniform(-1.5, 1.5, n)
    obs = _features(rng, names, xs)
    return obs + _trees(rng, int(rng.integers(6, 20)), 5.0, LONG_LENGTH_M - 4.0, -12.0, 12.0, existing=obs)


_BUILDERS = {"forest": _forest, "wall": _wall, "corridor": _corridor, "mixed": _mixed,
             "culdesac": _culdesac, "offset_gap": _offset_gap, "staggered": _staggered,
             "dense_forest": _dense_forest, "poles": _poles, "long": _long}
_LENGTH_M = {"long": LONG_LENGTH_M}                       # others: LENGTH_M
_TIME_LIMIT_S = {"long": 400.0, "dense_forest": 200.0}    # others: 150 s
_PATH_WIDTH_M = {"dense_forest": DENSE_PATH_WIDTH_M}      # others: PATH_WIDTH_M


def _candidate(kind, rng, name):
    obs = _BUILDERS[kind](rng)
    length = _LENGTH_M.get(kind, LENGTH_M)
    data = {"name": name, "frame": "NED",
            "bounds_m": {"x_min": -6.0, "x_max": length + 8.0, "y_min": -HALF_WIDTH_M, "y_max": HALF_WIDTH_M},
            "start": {"x_m": 0.0, "y_m": 0.0, "yaw_deg": 0.0},
            "goal": {"x_m": length, "y_m": 0.0, "radius_m": 2.0},
            "time_limit_s": _TIME_LIMIT_S.get(kind, 150.0), "obstacles": obs}
    return data


def _stream(kind, seed):
    """The seeded random stream of (kind, seed), and the kind whose builder draws from it: for
    ``hard``, its first draw picks one of HARD_PARTS."""
    rng = np.random.default_rng([int(seed), KINDS.index(kind)])
    if kind == "hard":
        kind = HARD_PARTS[int(rng.integers(len(HARD_PARTS)))]
    return rng, kind


def built_kind(kind, seed):
    """The kind whose builder makes world (kind, seed): kind itself, or for ``hard`` its part."""
    _check_kind(kind)
    return _stream(kind, seed)[1]


def path_width_for(kind, seed):
    """The path width (m) the generator guarantees for world (kind, seed)."""
    return _PATH_WIDTH_M.get(built_kind(kind, seed), PATH_WIDTH_M)


def content_label(world):
    """What a world holds, for the bench's breakdown: 'wall' (a thin polygon: the generator's
    walls are 0.3 m thick), else 'house' (any other polygon), else 'trees' (circles only)."""
    label = "trees"
    for o in world.to_dict()["obstacles"]:
        if o["kind"] != "polygon":
            continue
        pts = o["points_m"]
        shortest = min(math.hypot(pts[i][0] - pts[i - 1][0], pts[i][1] - pts[i - 1][1]) for i in range(len(pts)))
        if shortest < 0.5:
            return "wall"
        label = "house"
    return label


def straight_line_blocked(world, radius_m=VEHICLE_RADIUS_M):
    return world.segment_clearance_m(world.start_x_m, world.start_y_m, world.goal_x_m, world.goal_y_m) < radius_m


PASSAGE_BINS_M = (3.0, 3.5, 4.0, 5.0)   # by_passage bins: [2, 3), [3, 3.5), [3.5, 4), [4, 5), [5, ...)


def passage_width_m(world, lo_m=PATH_WIDTH_M, hi_m=12.0, tol_m=0.1, cell_m=CHECK_CELL_M):
    """The width of the widest path from start to goal (its narrowest passage): bisection on the
    flood fill of ``wide_path_exists`` (over one clearance grid) between lo_m and hi_m, to tol_m;
    if lo_m has no path, between MIN_PATH_WIDTH_M (the least any kind guarantees) and lo_m.
    Returns MIN_PATH_WIDTH_M if even that has no path, hi_m if hi_m still has one."""
    grid = _room_grid(world, cell_m)
    if not _reaches(grid, lo_m / 2.0):
        if lo_m <= MIN_PATH_WIDTH_M or not _reaches(grid, MIN_PATH_WIDTH_M / 2.0):
            return min(lo_m, MIN_PATH_WIDTH_M)
        lo_m, hi_m = MIN_PATH_WIDTH_M, lo_m
    if _reaches(grid, hi_m / 2.0):
        return hi_m
    while hi_m - lo_m > tol_m:
        mid = 0.5 * (lo_m + hi_m)
        if _reaches(grid, mid / 2.0):
            lo_m = mid
        else:
            hi_m = mid
    return round(lo_m, 2)


def passage_label(width_m):
    """'2-3 m', '3-3.5 m', '3.5-4 m', '4-5 m' or '5+ m' (PASSAGE_BINS_M)."""
    lo = MIN_PATH_WIDTH_M
    for b in PASSAGE_BINS_M:
        if width_m < b:
            return "%g-%g m" % (lo, b)
        lo = b
    return "%g+ m" % lo


def wide_path_exists(world, width_m=PATH_WIDTH_M, cell_m=CHECK_CELL_M):
    """Flood fill from the start over cells keeping width/2 from obstacles and bounds; True if it
    reaches the goal circle."""
    return _reaches(_room_grid(world, cell_m), width_m / 2.0)


def _room_grid(world, cell_m):
    """(room, goal, start) on a cell_m grid: room = each cell centre's distance to the nearest
    obstacle or bound, goal = the cells in the goal circle, start = the start's cell index.
    Kept per world while it lives (its geometry never changes), so the generator's check and
    passage_width_m share one; callers must not change the arrays."""
    cache = _ROOM_GRIDS.setdefault(world, {})
    if cell_m not in cache:
        cache[cell_m] = _compute_room_grid(world, cell_m)
    return cache[cell_m]


_ROOM_GRIDS = weakref.WeakKeyDictionary()   # World -> {cell_m: (room, goal, start)}


def _compute_room_grid(world, cell_m):
    xs = np.arange(world.x_min + cell_m / 2, world.x_max, cell_m)
    ys = np.arange(world.y_min + cell_m / 2, world.y_max, cell_m)
    clear = world.clearance_grid(xs, ys)
    px, py = np.meshgrid(xs, ys, indexing="ij")
    edge = np.minimum.reduce([px - world.x_min, world.x_max - px, py - world.y_min, world.y_max - py])
    goal = np.hypot(px - world.goal_x_m, py - world.goal_y_m) <= world.goal_radius_m
    start = (int(np.argmin(np.abs(xs - world.start_x_m))), int(np.argmin(np.abs(ys - world.start_y_m))))
    return np.minimum(clear, edge), goal, start


def _reaches(grid, half_m):
    """True if the cells with at least half_m of room connect the start to the goal circle
    (4-connected): by the C kernel sk_reaches where host.native has it, else by numpy."""
    room, goal, start = grid
    free = room >= half_m
    k = native.kernels()
    if k is not None and free.ndim == 2:
        free_u8 = np.ascontiguousarray(free, dtype=np.uint8)    # held while C reads them
        goal_u8 = np.ascontiguousarray(goal, dtype=np.uint8)
        got = k.sk_reaches(free_u8.ctypes.data, goal_u8.ctypes.data, free.shape[0], free.shape[1],
                           start[0] * free.shape[1] + start[1])
        if got >= 0:
            return bool(got)
    return _reaches_numpy(free, goal, start)


def _reaches_numpy(free, goal, start):
    """_reaches by growing the reached cells one neighbour at a time (numpy)."""
    if not free[start]:
        return False
    reach = np.zeros_like(free)
    reach[start] = True
    while True:
        grow = reach.copy()
        grow[1:, :] |= reach[:-1, :]
        grow[:-1, :] |= reach[1:, :]
        grow[:, 1:] |= reach[:, :-1]
        grow[:, :-1] |= reach[:, 1:]
        grow &= free
        if (grow & goal).any():
            return True
        if (grow == reach).all():
            return False
        reach = grow


def _check_kind(kind):
    if kind not in KINDS:
        raise ValueError("unknown world kind '%s' (known: %s)" % (kind, ", ".join(KINDS)))


def generate(kind, seed):
    """A checked World of ``kind`` for ``seed`` (deterministic)."""
    _check_kind(kind)
    rng, part = _stream(kind, seed)
    width = _PATH_WIDTH_M.get(part, PATH_WIDTH_M)
    name = "%s-%d" % (kind, seed)
    for _ in range(MAX_TRIES):
        data = _candidate(part, rng, name)
        w = World(data, source=name)
        if w.clearance_m(w.start_x_m, w.start_y_m) < KEEP_OUT_M:
            continue
        if w.clearance_m(w.goal_x_m, w.goal_y_m) < KEEP_OUT_M:
            continue
        if not straight_line_blocked(w):
            continue
        if not wide_path_exists(w, width_m=width):
            continue
        return w
    raise RuntimeError("no valid %s world for seed %d in %d tries" % (kind, seed, MAX_TRIES))


def write_worlds(kind, seed, count, out_dir):
    """Generate ``count`` worlds (seeds seed..seed+count-1) as JSON files; returns the paths."""
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for s in range(seed, seed + count):
        w = generate(kind, s)
        p = os.path.join(out_dir, "%s.json" % w.name)
        w.save(p)
        paths.append(p)
    return paths
