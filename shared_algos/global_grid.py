"""Global certainty grid that follows the vehicle (thesis 3.2.3, figures 3.8-3.10).

World frame NED (docs/architecture.md): ``cert[row*size + col]``, row = north index, col = east
index; world cell (n, e) = (floor(x_cm / cell), floor(y_cm / cell)) sits at
(row, col) = (n - origin_n, e - origin_e). Each update first recentres the grid by whole-cell
shifts (in place, new cells cleared) so the vehicle's cell is the centre cell (size/2, size/2),
then inverse-maps the local grid (thesis: rotate the local grid's four corners into the global
grid and map every covered global cell back): every global cell inside the bounding box of the
rotated local grid has its centre rotated into the body frame and floored into a local cell.

Combination rule (the thesis gives none): a bounded integer certainty, HIMM-like (Borenstein &
Koren 1991): a local hit (seen, occ >= occ_hit_min) adds hit_increment up to cert_max; a seen free
cell (occ == 0) subtracts free_decrement down to 0; unknown cells and weak hits
(0 < occ < occ_hit_min) leave the cell unchanged.

Integer hot path (bit-exact with the C++ port). The vehicle's offset inside its cell is taken in
Q8 of a cell, fq = (x_cm - n*cell) * 256 // cell (one division per step); a global cell centre
relative to the vehicle is then rel_q8 = (row - centre)*256 + 128 - fq_n (likewise east). With
yaw psi clockwise from north, body forward = n cos(psi) + e sin(psi), right = -n sin(psi) + e cos(psi);
in Q8 x Q14 = Q22 of a local cell the local row is ``fwd >> 22`` and col ``(right + cols/2 << 22) >> 22``,
taken only when non-negative. Per step the row and column terms are precomputed (2 x size
products each), so the per-cell work is two additions, compares and shifts. Ranges: |rel_q8| <=
3300 for the default grid, |term| < 2^26, sums < 2^27: int32 (and MicroPython small ints). The
local and global cells must have the same size. cert values are 4-bit (cert_max <= 15) in bytes.

Change log (for the VFH's incremental histogram, docs/design.md): ``log[0:log_n]`` lists every
cell the last update wrote with its certainty before, ``seq`` counts updates, and ``log_full``
says the log does not cover what changed (a shift of the grid, a reset, a fence paint: any
writer of cert other than update calls ``touch_all``); the VFH then sums the whole grid.
"""
from array import array

from shared_algos._compat import const, floor_div, TABLES_VERSION
from shared_algos._settings import Settings, param
from shared_algos.local_grid import LocalGridSettings
from shared_algos.trig import sin_q14, cos_q14, wrap_cdeg

POSITION_LIMIT_CM = const(16777216)  # |x|, |y| <= 2^24 cm (167 km) keeps every product in int32
_Q = const(22)        # Q8 position x Q14 rotation
_QHALF = const(128)   # half a cell in Q8
_NO_LIMIT = const(64)   # a run bound beyond any grid column (size <= 64)
_FREE_ROW = const(16)  # the transition table's row of a seen free cell (rows 1..15: a hit's increment)

PARAMS = (
    param(name="size", unit="cells", default=24, minimum=8, maximum=64,
          section="3.2.3", disabled_by=None,
          help="Global grid side (24 x 24 in the thesis); even."),
    param(name="cell_cm", unit="cm", default=80, minimum=10, maximum=500,
          section="3.2.3", disabled_by=None,
          help="Global cell side; must equal local_grid.cell_cm."),
    param(name="cert_max", unit="count", default=15, minimum=1, maximum=15,
          section="HIMM (Borenstein)", disabled_by=None,
          help="Certainty upper bound (4-bit)."),
    param(name="hit_increment", unit="count", default=3, minimum=1, maximum=15,
          section="HIMM (Borenstein)", disabled_by=None,
          help="Certainty added by a local hit."),
    param(name="free_decrement", unit="count", default=1, minimum=0, maximum=15,
          section="HIMM (Borenstein)", disabled_by=0,
          help="Certainty removed by a seen free cell; 0 disables forgetting."),
    param(name="hit_scaling", unit="", default="constant", choices=("constant", "share"),
          section="3.2.1 / project", disabled_by=None,
          help="Hit increment: 'constant' = hit_increment for every hit; 'share' = scaled by the cell's "
               "share of the echo arc (thesis 3.2.1 probability), at least 1, so a wide beam's far arc "
               "spread over many cells counts little."),
    param(name="occ_hit_min", unit="1/255", default=25, minimum=1, maximum=255,
          section="project", disabled_by=None,
          help="Local arc share (occ, 0..255) from which a cell counts as a hit (about 10 %; a 60 deg MB1240 "
               "arc at 6 m spreads over ~8 cells of ~12 % each)."),
)


class GlobalGridSettings(Settings):
    GROUP = "global_grid"
    PARAMS = PARAMS

    def check(self):
        if self.size % 2:
            raise ValueError("setting global_grid.size=%d must be even (the vehicle sits at cell size/2)" % self.size)


def _check_int(name, v, limit):
    if isinstance(v, bool) or not isinstance(v, int):
        raise ValueError("global grid %s must be an integer, got %r" % (name, v))
    if limit is not None and (v > limit or v < -limit):
        raise ValueError("global grid %s=%d is beyond +-%d cm: reset the grid origin closer" % (name, v, limit))


def _axis_runs(lo, hi, at, first, row_step, dv, vmax, nrows):
    """The column runs of one rotated axis: for the walked rows t = 0..nrows-1, with that axis's
    value v_t + c*dv at column c (v_t = first + t*row_step), the columns where
    0 <= v_t + c*dv <= vmax are lo[at + t] .. hi[at + t] (none when lo > hi). A decreasing axis
    is the increasing one of vmax - v, so one floor-division formula serves every sign."""
    if dv < 0:
        first = vmax - first
        row_step = -row_step
        dv = -dv
    v = first
    for t in range(at, at + nrows):
        if dv:
            # int16: a bound beyond the grid acts as one just outside it (-1 or _NO_LIMIT)
            a = -(v // dv)
            lo[t] = -1 if a < -1 else (_NO_LIMIT if a > _NO_LIMIT else a)
            b = (vmax - v) // dv
            hi[t] = -1 if b < -1 else (_NO_LIMIT if b > _NO_LIMIT else b)
        elif 0 <= v <= vmax:
            lo[t] = -1
            hi[t] = _NO_LIMIT
        else:
            lo[t] = 1
            hi[t] = 0
        v += row_step


class GlobalGrid:
    """cert (bytearray size*size), origin_n/origin_e (world cell of row 0 / col 0),
    vehicle_row = vehicle_col = size/2. ``update(local_grid, x_cm, y_cm, yaw_cdeg)`` -> number of
    global cells written; ``reset(x_cm, y_cm)``."""

    def __init__(self, settings=None, local_settings=None):
        s = settings if settings is not None else GlobalGridSettings()
        ls = local_settings if local_settings is not None else LocalGridSettings()
        s.check()
        ls.check()
        if s.cell_cm != ls.cell_cm:
            raise ValueError("setting global_grid.cell_cm=%d must equal local_grid.cell_cm=%d"
                             % (s.cell_cm, ls.cell_cm))
        if s.hit_increment > s.cert_max:
            raise ValueError("setting global_grid.hit_increment=%d must not exceed global_grid.cert_max=%d"
                             % (s.hit_increment, s.cert_max))
        self.settings = s
        self.size = s.size
        self.cell_cm = s.cell_cm
        self.local_rows = ls.rows
        self.local_cols = ls.cols
        centre = s.size // 2
        # The rotated local grid (radius sqrt(rows^2 + (cols/2)^2) cells) plus the vehicle's offset
        # inside its cell and the 1-cell bounding-box margin must stay inside the grid.
        reach2 = ls.rows * ls.rows + (ls.cols // 2) * (ls.cols // 2)
        if (centre - 2) * (centre - 2) < reach2:
            raise ValueError("setting global_grid.size=%d is too small for a %dx%d local grid (needs size/2 - 2 >= %d cells)"
                             % (s.size, ls.rows, ls.cols, int(reach2 ** 0.5 + 0.999)))
        self.vehicle_row = centre
        self.vehicle_col = centre
        self.cert = bytearray(s.size * s.size)
        self.origin_n = -centre
        self.origin_e = -centre
        # per step: each local cell's row of the transition table (see update)
        self._code = bytearray(ls.rows * ls.cols)
        self._zeros = bytes(s.size * s.size)
        # the tables of the default settings are generated at build time (tables_gen, frozen
        # with the firmware); any other settings build their own
        self.tables_frozen = self._load_frozen_tables()
        if not self.tables_frozen:
            self._build_tables()
        self.x_cm = 0
        self.y_cm = 0
        self.yaw_cdeg = 0
        self.written = 0
        # change log of the last update (the VFH's incremental histogram): log[0:log_n] holds
        # (cell << 4) | old certainty of every cell written (its certainty may be unchanged),
        # each cell at most once (cell < 4096: 16 bits); log_full: anything may have changed (a
        # shift, a reset, a fence paint, more cells than the log holds); seq counts updates and
        # resets. A local cell holds at most 2 global cell centres, so 2 x its cells suffice
        # (at least a row: the overflow test is per row)
        cap = 2 * ls.rows * ls.cols
        self.log = array("H", [0] * (cap if cap > s.size else s.size))
        self.log_n = 0
        self.log_full = True
        self.seq = 0
        # per row of the walked box, the column runs allowed by each axis (see _axis_runs)
        self._run_lo = array("h", [0] * (2 * s.size))
        self._run_hi = array("h", [0] * (2 * s.size))

    def table_key(self):
        """Everything the tables depend on (tables_gen.GRID_KEY holds the generated ones')."""
        s = self.settings
        return (s.cert_max, s.hit_increment, s.free_decrement, s.hit_scaling, s.occ_hit_min)

    def _load_frozen_tables(self):
        try:
            from shared_algos import tables_gen as T
        except ImportError:
            return False
        if getattr(T, "GRID_KEY", None) != self.table_key() or getattr(T, "VERSION", 0) != TABLES_VERSION:
            return False   # generated for other settings, or by an older generator
        self.inc_table = T.GRID_INC_TABLE     # read-only bytes (in flash when frozen)
        self._trans = T.GRID_TRANS
        self._verdict = T.GRID_VERDICT
        return True

    def _build_tables(self):
        s = self.settings
        # built in locals (bytearrays), then kept: the generated tables load as read-only bytes
        # certainty added per local occupancy value (0..255)
        inc = bytearray(256)
        for o in range(s.occ_hit_min, 256):
            if s.hit_scaling == "share":
                v = (o * s.hit_increment * 2 + 255) // 510
                inc[o] = v if v >= 1 else 1
            else:
                inc[o] = s.hit_increment
        # transition table: trans[(row << 4) | v] is the new certainty of a cell at v; rows 1..15
        # add that increment (up to cert_max), _FREE_ROW takes free_decrement off (down to 0)
        trans = bytearray(16 * (_FREE_ROW + 1))
        for v in range(16):
            for n in range(1, 16):
                trans[(n << 4) | v] = v + n if v + n <= s.cert_max else s.cert_max
            trans[(_FREE_ROW << 4) | v] = v - s.free_decrement if v >= s.free_decrement else 0
        # a seen local cell's row of the transition table from its occ: a weak hit 0, a hit its
        # increment, a free cell _FREE_ROW (an unseen cell's is 0)
        verdict = bytearray(256)
        for o in range(256):
            verdict[o] = inc[o] if o >= s.occ_hit_min else (_FREE_ROW if o == 0 else 0)
        self.inc_table = inc
        self._trans = trans
        self._verdict = verdict

    def reset(self, x_cm=0, y_cm=0):
        """Clear the grid and centre it on the vehicle's cell."""
        _check_int("x_cm", x_cm, POSITION_LIMIT_CM)
        _check_int("y_cm", y_cm, POSITION_LIMIT_CM)
        self.cert[:] = self._zeros
        self.touch_all()
        c = self.size // 2
        self.origin_n = floor_div(x_cm, self.cell_cm) - c
        self.origin_e = floor_div(y_cm, self.cell_cm) - c

    def touch_all(self):
        """Anything in cert may have changed (a writer other than update): the next VFH step
        sums the whole grid."""
        self.log_full = True
        self.seq += 1

    def recentre(self, x_cm, y_cm):
        """Shift the grid by whole cells, in place, so the vehicle's cell is the centre cell.
        New cells are cleared. Returns nothing; allocates nothing."""
        c = self.size // 2
        new_n = floor_div(x_cm, self.cell_cm) - c
        new_e = floor_div(y_cm, self.cell_cm) - c
        dn = new_n - self.origin_n
        de = new_e - self.origin_e
        self.origin_n = new_n
        self.origin_e = new_e
        if dn == 0 and de == 0:
            return
        self.log_full = True
        size = self.size
        cert = self.cert
        if dn >= size or dn <= -size or de >= size or de <= -size:
            cert[:] = self._zeros
            return
        # new[r][c] = old[r + dn][c + de]: in the flat array every kept cell moves by the same
        # offset dn*size + de, so one pass carries them all (ascending when the sources lie above
        # the destinations, else descending: each source is read before it is written); then the
        # cells whose source lies outside the old grid are cleared
        off = dn * size + de
        r0 = 0 if dn >= 0 else -dn                   # kept rows r0..r1
        r1 = size - 1 - dn if dn >= 0 else size - 1
        c_lo = -de if de < 0 else 0                  # kept columns c_lo..c_hi-1
        c_hi = size - de if de > 0 else size
        d0 = r0 * size + c_lo
        d1 = r1 * size + c_hi
        if off > 0:
            for i in range(d0, d1):
                cert[i] = cert[i + off]
        else:
            for i in range(d1 - 1, d0 - 1, -1):
                cert[i] = cert[i + off]
        for i in range(r0 * size):
            cert[i] = 0
        for i in range((r1 + 1) * size, size * size):
            cert[i] = 0
        if de:
            for r in range(r0, r1 + 1):
                base = r * size
                for i in range(base, base + c_lo):
                    cert[i] = 0
                for i in range(base + c_hi, base + size):
                    cert[i] = 0

    def update(self, local_grid, x_cm, y_cm, yaw_cdeg):
        """Recentre on (x_cm, y_cm) (NED, cm), then merge ``local_grid`` (occ/seen) rotated by
        yaw_cdeg (clockwise from north). Returns the number of global cells written."""
        _check_int("x_cm", x_cm, POSITION_LIMIT_CM)
        _check_int("y_cm", y_cm, POSITION_LIMIT_CM)
        _check_int("yaw_cdeg", yaw_cdeg, None)
        if local_grid.rows != self.local_rows or local_grid.cols != self.local_cols:
            raise ValueError("global grid was built for a %dx%d local grid, got %dx%d"
                             % (self.local_rows, self.local_cols, local_grid.rows, local_grid.cols))
        yaw = wrap_cdeg(yaw_cdeg)
        self.seq += 1
        self.log_n = 0
        self.log_full = False
        self.recentre(x_cm, y_cm)
        self.x_cm = x_cm
        self.y_cm = y_cm
        self.yaw_cdeg = yaw
        s = self.settings
        size = self.size
        centre = size // 2
        cell = self.cell_cm
        cs = cos_q14(yaw)
        sn = sin_q14(yaw)
        # vehicle offset inside its cell, Q8 of a cell (0..255); operands are non-negative
        fq_n = ((x_cm - floor_div(x_cm, cell) * cell) << 8) // cell
        fq_e = ((y_cm - floor_div(y_cm, cell) * cell) << 8) // cell
        rows = self.local_rows
        cols = self.local_cols
        y_off = (cols // 2) << _Q
        # what each local cell does to the global cells that fall into it: a row of the
        # transition table (0: nothing; a hit: its increment; free: FREE_ROW), once per step;
        # and the local rows lr0..lr1 holding every touched cell (code != 0): the global cells
        # falling outside them are left as they are, so only the cells that fall inside are
        # walked (the same writes as walking the whole local grid)
        code = self._code
        occ = local_grid.occ
        seen = local_grid.seen
        verdict = self._verdict
        last = -1
        for li in range(rows * cols):
            k = verdict[occ[li]] if seen[li] else 0
            code[li] = k
            if k:
                last = li
        if last < 0:
            self.written = 0
            return 0     # nothing touched: no global cell changes
        first = 0
        while not code[first]:
            first += 1
        lr0 = first // cols
        lr1 = last // cols
        # bounding box of the rotated rows lr0..lr1: corners (f, l) in Q8 local cells
        rlo = size
        rhi = -1
        clo = size
        chi = -1
        base_n = (centre << _Q) + (fq_n << 14)
        base_e = (centre << _Q) + (fq_e << 14)
        for k in range(4):   # no tuples: a step allocates nothing
            f = (lr1 + 1) << 8 if k & 1 else lr0 << 8
            lat = (cols >> 1) << 8 if k & 2 else -((cols >> 1) << 8)
            gr = (base_n + f * cs - lat * sn) >> _Q   # non-negative: size check in __init__
            gc = (base_e + f * sn + lat * cs) >> _Q
            if gr < rlo:
                rlo = gr
            if gr > rhi:
                rhi = gr
            if gc < clo:
                clo = gc
            if gc > chi:
                chi = gc
        rlo = rlo - 1 if rlo > 0 else 0
        clo = clo - 1 if clo > 0 else 0
        rhi = rhi + 1 if rhi < size - 1 else size - 1
        chi = chi + 1 if chi < size - 1 else size - 1
        trans = self._trans
        cert = self.cert
        # Rotated terms, exactly linear in the row r and the column c:
        #   fwd(r, c) = rel_n(r)*cs + rel_e(c)*sn,  right(r, c) = -rel_n(r)*sn + rel_e(c)*cs + y_off
        # with rel_n(r) = 256 r + n0, rel_e(c) = 256 c + e0. A cell maps into local rows lr0..lr1
        # when lr0 << Q <= fwd < (lr1 + 1) << Q and 0 <= right < cols << Q: per row one run of
        # columns, found by floor divisions; only the run is walked, two additions per cell.
        n0 = _QHALF - fq_n - (centre << 8)
        e0 = _QHALF - fq_e - (centre << 8)
        df = sn << 8
        dy = cs << 8
        nrows = rhi - rlo + 1
        fa = ((rlo << 8) + n0) * cs + e0 * sn             # fwd at (rlo, column 0)
        ya = -((rlo << 8) + n0) * sn + e0 * cs + y_off   # right at (rlo, column 0)
        lo = self._run_lo
        hi = self._run_hi
        _axis_runs(lo, hi, 0, fa - (lr0 << _Q), dy, df, ((lr1 + 1 - lr0) << _Q) - 1, nrows)
        _axis_runs(lo, hi, nrows, ya, -df, dy, (cols << _Q) - 1, nrows)
        log = self.log
        room = len(log) - size   # a row fits after this many entries
        n = 0
        spilled = 0   # cells written beyond the log (log_full)
        for t in range(nrows):
            a = clo
            b = chi
            if lo[t] > a:
                a = lo[t]
            if lo[nrows + t] > a:
                a = lo[nrows + t]
            if hi[t] < b:
                b = hi[t]
            if hi[nrows + t] < b:
                b = hi[nrows + t]
            if a <= b:
                if n > room:
                    self.log_full = True   # the log overflows: kept for the count only
                    spilled += n
                    n = 0
                f = fa + a * df
                y = ya + a * dy
                base = (rlo + t) * size
                for gi in range(base + a, base + b + 1):
                    k = code[(f >> _Q) * cols + (y >> _Q)]
                    if k:
                        v = cert[gi]
                        cert[gi] = trans[(k << 4) | v]
                        log[n] = (gi << 4) | v
                        n += 1
                    f += df
                    y += dy
            fa += dy     # the next row: rel_n grows by 256
            ya -= df
        self.log_n = n
        self.written = n + spilled
        return n + spilled

    def tables(self):
        """The constants of the integer update (it has no tables of its own: sin/cos come from
        trig.SIN_Q14_DEG), as plain ints for the C++ code generator."""
        s = self.settings
        return {"size": self.size, "cell_cm": self.cell_cm, "centre": self.size // 2,
                "local_rows": self.local_rows, "local_cols": self.local_cols,
                "cert_max": s.cert_max, "hit_increment": s.hit_increment,
                "inc_table": list(self.inc_table),
                "free_decrement": s.free_decrement, "occ_hit_min": s.occ_hit_min,
                "q_shift": _Q, "position_limit_cm": POSITION_LIMIT_CM}

    def world_cell(self, row, col):
        """World cell (n, e) of grid cell (row, col)."""
        return self.origin_n + row, self.origin_e + col
