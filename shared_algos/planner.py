"""Path planner: a wavefront over the board's global grid from the goal, turning the goal into
the VFH's target direction (docs/design.md: why a wavefront). Mirrored in
firmware/arduino/src/planner.cpp, bit-exact; integers only; a step allocates nothing.

    pl = Planner(config.planner, config.global_grid)
    pl.set_goal(north_cm, east_cm, radius_cm)     # from the GOAL message (shared_algos.pipeline)
    pl.step(grid, x_cm, y_cm, plan)               # every pipeline step: plan (records.Plan)

The field ``dist`` (one byte per global cell) holds each cell's cost to the goal; 255 = not
reached or blocked. A cell of certainty >= blocked_cert is blocked. Entering a cell costs
free_cost when the vehicle has flown within visited_radius_cells of it (``visited``, one bit
per cell: the memory of where it has been, shifted with the grid, bounded by it), unknown_cost
otherwise, plus uncertain_cost when it holds any certainty, plus remembered_cost when it was
blocked once (``seen_blocked``, one bit per cell: the grid forgets a wall its sonars miss, the
planner does not); a diagonal move costs 1.5 times that. The goal's cell is the source when it lies in the grid; otherwise every border cell not
blocked is seeded with its octile distance to the goal (less the smallest of those), so cells
beyond the grid count as unknown ground in a straight line.

Incremental: a plan is one seeding step, then up to max_sweeps raster sweeps (forward: each cell
from its W, NW, N and NE neighbours; backward: from E, SE, S and SW) of cells_per_step cells a
step, ending early after the first sweep past the second that changed nothing. Then the vehicle's
cell descends the field for lookahead_cells cells (steepest neighbour, first in N, NE, E, SE, S,
SW, W, NW order on ties) and the bearing to the cell reached is the plan's direction, kept until
the next plan ends. A vehicle cell the field does not reach: the goal is unreachable within the
grid (GOAL_UNREACHABLE) and the pilot's intent leads. When the grid shifts, the field and the
visited bits shift with it (cells coming in: 255 and not visited).

Ranges: octile distances of cells up to 2^24 cm / cell_cm apart stay below 2^21 (small ints);
the arrival test compares |dn|, |de| with the radius before squaring (products < 2^30).
"""
from array import array

from shared_algos._compat import const, floor_div
from shared_algos.goal import GoalKeeper, Plan, DIRECTION_NONE, steering  # noqa: F401
from shared_algos.planner_settings import PlannerSettings
from shared_algos.protocol import GOAL_NONE, GOAL_ACTIVE, GOAL_UNREACHABLE, GOAL_REACHED
from shared_algos.trig import sin_q14, cos_q14

UNREACHED = const(255)
FIELD_MAX = const(254)

def atan2_cdeg(east, north):
    """Bearing of (north, east) clockwise from north in centidegrees, 0..35999, integers only:
    the first-quadrant angle by bisection on sin/cos_q14 (within 1 cdeg), then the quadrant.
    |north|, |east| are halved together until below 2^15; (0, 0) -> 0."""
    ax = north if north >= 0 else -north
    ay = east if east >= 0 else -east
    while ax >= 32768 or ay >= 32768:
        ax >>= 1
        ay >>= 1
    if ax == 0 and ay == 0:
        return 0
    lo = 0
    hi = 9000
    while lo < hi:            # largest a with tan(a) <= ay / ax
        mid = (lo + hi + 1) >> 1
        if sin_q14(mid) * ax <= cos_q14(mid) * ay:
            lo = mid
        else:
            hi = mid - 1
    if north >= 0:
        a = lo if east >= 0 else 36000 - lo
    else:
        a = 18000 - lo if east >= 0 else 18000 + lo
    return a % 36000


def octile(dn, de, straight):
    """Octile distance of (dn, de) cells with ``straight`` per cell, straight*3/2 per diagonal."""
    a = dn if dn >= 0 else -dn
    b = de if de >= 0 else -de
    if a < b:
        a, b = b, a
    return straight * (a - b) + (straight + (straight >> 1)) * b


# the wavefront's tuning (Planner keyword arguments; not board settings while it is off in
# every preset): costs per cell entered, the incremental budget, the look-ahead, the memory
TUNING = {"blocked_cert": 6, "free_cost": 2, "unknown_cost": 3, "uncertain_cost": 2,
          "remembered_cost": 120, "cells_per_step": 192, "max_sweeps": 6, "lookahead_cells": 4,
          "visited_radius_cells": 2, "steer_above_deg": 45, "steer_below_deg": 25}


class _Tuning:
    """planner.enabled (the board setting) and the TUNING values, keyword overrides applied."""

    def __init__(self, settings, kw):
        for k in kw:
            if k not in TUNING:
                raise ValueError("unknown planner tuning '%s' (known: %s)" % (k, ", ".join(sorted(TUNING))))
        t = dict(TUNING)
        t.update(kw)
        self.enabled = settings.enabled
        self.blocked_cert = t["blocked_cert"]
        self.free_cost = t["free_cost"]
        self.unknown_cost = t["unknown_cost"]
        self.uncertain_cost = t["uncertain_cost"]
        self.remembered_cost = t["remembered_cost"]
        self.cells_per_step = t["cells_per_step"]
        self.max_sweeps = t["max_sweeps"]
        self.lookahead_cells = t["lookahead_cells"]
        self.visited_radius_cells = t["visited_radius_cells"]
        self.steer_above_deg = t["steer_above_deg"]
        self.steer_below_deg = t["steer_below_deg"]
        if self.steer_below_deg > self.steer_above_deg:
            raise ValueError("planner steer_below_deg=%d must not exceed steer_above_deg=%d"
                             % (self.steer_below_deg, self.steer_above_deg))


class Planner(GoalKeeper):
    # the plan leads more than steer_above_deg from the pilot's intent: the board steers along it
    # where the pilot's way is clear (so it leaves a dead end), until back within steer_below_deg
    """See the module docstring. State: dist, visited, the goal (north_cm, east_cm, radius_cm,
    has_goal), status (GOAL_*), direction_cdeg (of the last plan, DIRECTION_NONE if none)."""

    def __init__(self, settings=None, grid_settings=None, **tuning):
        from shared_algos.global_grid import GlobalGridSettings
        s = settings if settings is not None else PlannerSettings()
        g = grid_settings if grid_settings is not None else GlobalGridSettings()
        s.check()
        self.settings = _Tuning(s, tuning)
        self.size = g.size
        self.cell_cm = g.cell_cm
        self.ncells = g.size * g.size
        self.dist = bytearray(self.ncells)
        self.plan = Plan()                        # its record (the pipeline reads it)
        self.visited = array("I", [0] * g.size)   # bit c of visited[r]: cell (r, c) visited
        self.seen_blocked = array("I", [0] * g.size)   # bit c: cell (r, c) was blocked once
        self.reset()

    def reset(self):
        """No goal, no plan, nothing visited."""
        GoalKeeper.reset(self)
        self._forget()

    def _forget(self):
        d = self.dist
        for i in range(self.ncells):
            d[i] = UNREACHED
        v = self.visited
        b = self.seen_blocked
        for r in range(self.size):
            v[r] = 0
            b[r] = 0
        self.origin_n = 0
        self.origin_e = 0
        self.aligned = False     # dist and visited follow a grid origin (the first step's)
        self.phase = 0           # 0: seed next; 1: sweeping
        self.sweep = 0
        self.pos = 0
        self.changed = False

    def set_goal(self, north_cm, east_cm, radius_cm):
        """A new goal (cm from home): the next plan starts from it."""
        GoalKeeper.set_goal(self, north_cm, east_cm, radius_cm)
        self.phase = 0

    def clear_goal(self):
        GoalKeeper.clear_goal(self)
        self.phase = 0

    # --- per step -----------------------------------------------------------------------------
    def step(self, grid, x_cm, y_cm, plan):
        """One step on GlobalGrid ``grid`` (already updated this step) with the vehicle at
        (x_cm, y_cm); fills records.Plan ``plan`` (status, direction_cdeg)."""
        if not self.has_goal or not self.settings.enabled:
            plan.status = self.status if self.has_goal else GOAL_NONE
            plan.direction_cdeg = DIRECTION_NONE
            return
        self._follow(grid)
        self._visit()
        if self.status != GOAL_REACHED and self.arrived(x_cm, y_cm):
            self.status = GOAL_REACHED
            self.direction_cdeg = DIRECTION_NONE
        if self.status != GOAL_REACHED:
            if self.phase == 0:
                self._seed(grid.cert)
            else:
                self._relax(grid.cert, self.settings.cells_per_step)
                if self.phase == 0:
                    self._extract(x_cm, y_cm)
        plan.status = self.status
        plan.direction_cdeg = self.direction_cdeg if self.status == GOAL_ACTIVE else DIRECTION_NONE

    def _follow(self, grid):
        """Shift dist and visited with the grid's origin (cells coming in: 255, not visited)."""
        if not self.aligned:
            self.origin_n = grid.origin_n
            self.origin_e = grid.origin_e
            self.aligned = True
            return
        dn = grid.origin_n - self.origin_n
        de = grid.origin_e - self.origin_e
        if dn == 0 and de == 0:
            return
        self.origin_n = grid.origin_n
        self.origin_e = grid.origin_e
        n = self.size
        d = self.dist
        v = self.visited
        b = self.seen_blocked
        for k in range(n):
            r = n - 1 - k if dn < 0 else k      # the order that reads each row before it is overwritten
            src = r + dn
            if src < 0 or src >= n:
                for c in range(n):
                    d[r * n + c] = UNREACHED
                v[r] = 0
                b[r] = 0
                continue
            for j in range(n):
                c = n - 1 - j if de < 0 else j
                sc = c + de
                d[r * n + c] = d[src * n + sc] if 0 <= sc < n else UNREACHED
            v[r] = _shift_bits(v[src], de, n)
            b[r] = _shift_bits(b[src], de, n)

    def _visit(self):
        """Mark the cells within visited_radius_cells of the vehicle's (centre) cell."""
        n = self.size
        c = n >> 1
        rad = self.settings.visited_radius_cells
        bits = ((1 << (2 * rad + 1)) - 1) << (c - rad)
        v = self.visited
        for r in range(c - rad, c + rad + 1):
            v[r] |= bits

    def _seed(self, cert):
        """A new plan: every cell 255, then the goal's cell 0 or the border cells' octile
        distances to it (less their least)."""
        s = self.settings
        n = self.size
        d = self.dist
        for i in range(self.ncells):
            d[i] = UNREACHED
        gn = floor_div(self.north_cm, self.cell_cm) - self.origin_n
        ge = floor_div(self.east_cm, self.cell_cm) - self.origin_e
        self.phase = 1
        self.sweep = 0
        self.pos = 0
        self.changed = False
        if 0 <= gn < n and 0 <= ge < n:
            d[gn * n + ge] = 0
            return
        blocked = s.blocked_cert
        least = -1
        for pass_ in range(2):
            for k in range(4 * (n - 1)):
                i = _border(k, n)
                if cert[i] >= blocked:
                    continue
                h = octile(gn - i // n, ge - i % n, s.free_cost)
                if pass_ == 0:
                    if least < 0 or h < least:
                        least = h
                else:
                    h -= least
                    d[i] = h if h < FIELD_MAX else FIELD_MAX

    def _relax(self, cert, budget):
        """budget cells of the current sweep; the plan ends (phase 0) after its last sweep."""
        s = self.settings
        n = self.size
        total = self.ncells
        d = self.dist
        v = self.visited
        mem = self.seen_blocked
        blocked = s.blocked_cert
        backward = self.sweep & 1
        pos = self.pos
        end = pos + budget
        if end > total:
            end = total
        changed = self.changed
        while pos < end:
            i = total - 1 - pos if backward else pos
            pos += 1
            c = cert[i]
            r = i // n
            col = i - r * n
            if c >= blocked:
                mem[r] |= 1 << col
                continue
            cost = s.free_cost if (v[r] >> col) & 1 else s.unknown_cost
            if c:
                cost += s.uncertain_cost
            if (mem[r] >> col) & 1:
                cost += s.remembered_cost
            diag = cost + (cost >> 1)
            best = d[i]
            if backward:
                if col < n - 1:
                    best = _lower(best, d[i + 1] + cost)
                if r < n - 1:
                    best = _lower(best, d[i + n] + cost)
                    if col < n - 1:
                        best = _lower(best, d[i + n + 1] + diag)
                    if col > 0:
                        best = _lower(best, d[i + n - 1] + diag)
            else:
                if col > 0:
                    best = _lower(best, d[i - 1] + cost)
                if r > 0:
                    best = _lower(best, d[i - n] + cost)
                    if col > 0:
                        best = _lower(best, d[i - n - 1] + diag)
                    if col < n - 1:
                        best = _lower(best, d[i - n + 1] + diag)
            if best < d[i]:
                d[i] = best
                changed = True
        self.changed = changed
        self.pos = pos
        if pos < total:
            return
        self.sweep += 1
        self.pos = 0
        done = self.sweep >= s.max_sweeps or (self.sweep > 2 and not changed)
        self.changed = False
        if done:
            self.phase = 0

    def _extract(self, x_cm, y_cm):
        """The finished field -> direction_cdeg and status (ACTIVE or UNREACHABLE)."""
        n = self.size
        d = self.dist
        c = n >> 1
        cur = c * n + c
        best = d[cur]
        if best == UNREACHED:
            # the vehicle's own cell may hold a false echo: start from its best neighbour
            nb = self._descend(cur, UNREACHED)
            if nb < 0:
                self.status = GOAL_UNREACHABLE
                self.direction_cdeg = DIRECTION_NONE
                return
            cur = nb
        for _ in range(self.settings.lookahead_cells):
            nb = self._descend(cur, d[cur])
            if nb < 0:
                break
            cur = nb
        self.status = GOAL_ACTIVE
        if cur == c * n + c:
            dn = self.north_cm - x_cm     # at the field's bottom: straight for the goal
            de = self.east_cm - y_cm
        else:
            cell = self.cell_cm
            r = cur // n
            dn = (self.origin_n + r) * cell + (cell >> 1) - x_cm
            de = (self.origin_e + cur - r * n) * cell + (cell >> 1) - y_cm
        self.direction_cdeg = atan2_cdeg(de, dn)

    def _descend(self, i, above):
        """The neighbour of cell i with the least field value below ``above`` (ties: the first of
        N, NE, E, SE, S, SW, W, NW), or -1."""
        n = self.size
        d = self.dist
        r = i // n
        col = i - r * n
        pick = -1
        low = above
        for k in range(8):
            dr = _DR[k]
            dc = _DC[k]
            rr = r + dr
            cc = col + dc
            if rr < 0 or rr >= n or cc < 0 or cc >= n:
                continue
            j = rr * n + cc
            if d[j] < low:
                low = d[j]
                pick = j
        return pick


# neighbour order of the descent: N, NE, E, SE, S, SW, W, NW (row = north index)
_DR = (1, 1, 0, -1, -1, -1, 0, 1)
_DC = (0, 1, 1, 1, 0, -1, -1, -1)


def _shift_bits(bits, de, n):
    """A row's bits after the grid's origin moved de cells east (bit c = column c)."""
    if de >= 0:
        return bits >> de if de < n else 0
    return (bits << -de) & ((1 << n) - 1) if -de < n else 0


def _lower(best, cand):
    return cand if cand < best else best


def _border(k, n):
    """Border cell k of 4(n-1), clockwise from (0, 0): row 0, then the last column, the last
    row backwards, the first column upwards."""
    if k < n - 1:
        return k
    k -= n - 1
    if k < n - 1:
        return k * n + n - 1
    k -= n - 1
    if k < n - 1:
        return (n - 1) * n + (n - 1 - k)
    k -= n - 1
    return (n - 1 - k) * n


def _far(x_m):
    """Farther than the pipeline's GPS_FAR_CM (POSITION_LIMIT_CM / 2) from home, or not finite."""
    from shared_algos.global_grid import POSITION_LIMIT_CM
    c = x_m * 100.0
    return not (-(POSITION_LIMIT_CM // 2) <= c <= POSITION_LIMIT_CM // 2)


def set_goal(pl, lat_e7, lon_e7, radius_cm):
    """A goal in 1e-7 deg with its radius in cm for Pipeline ``pl`` (radius 0 clears it): 0, or the protocol ERR_GOAL_* reason the goal is refused for (the
    pipeline ``pl`` then has no goal)."""
    import math
    from shared_algos import protocol as P
    from shared_algos.nav import ned_offset_m, _valid_fix
    pln = keeper(pl)
    if radius_cm == 0:
        pln.clear_goal()
        return 0
    if not _valid_fix(lat_e7, lon_e7) or not (0 < radius_cm <= P.GOAL_RADIUS_MAX_CM):
        pln.clear_goal()
        return P.ERR_GOAL_RANGE
    nav = pl.nav
    if not nav.has_home:
        pln.clear_goal()
        return P.ERR_GOAL_NO_HOME
    n_m, e_m = ned_offset_m(lat_e7, lon_e7, nav.home_lat_e7, nav.home_lon_e7)
    if _far(n_m) or _far(e_m):
        pln.clear_goal()
        return P.ERR_GOAL_RANGE
    pln.set_goal(int(math.floor(n_m * 100.0 + 0.5)), int(math.floor(e_m * 100.0 + 0.5)), radius_cm)
    if pln.arrived(pl.pos.x_cm, pl.pos.y_cm):
        pln.clear_goal()
        return P.ERR_GOAL_AT_VEHICLE
    pl.goal_lat_e7 = lat_e7
    pl.goal_lon_e7 = lon_e7
    return 0


def fill_goal_state(pl, msg):
    """The goal in force and its status into a GOAL_STATE Message."""
    pln = pl.planner
    on = pln is not None and pln.has_goal
    msg.status = pln.status if on else GOAL_NONE
    msg.lat_e7 = pl.goal_lat_e7 if on else 0
    msg.lon_e7 = pl.goal_lon_e7 if on else 0
    msg.radius_cm = pln.radius_cm if on else 0
    msg.north_cm = pln.north_cm if on else 0
    msg.east_cm = pln.east_cm if on else 0
    return msg


def keeper(pl):
    """The pipeline ``pl``'s planner (planner.enabled) or a goal keeper that does not plan,
    made by its first goal."""
    if pl.planner is None:
        c = pl.config
        pl.planner = Planner(c.planner, c.global_grid) if c.planner.enabled else GoalKeeper(c.planner)
    return pl.planner
