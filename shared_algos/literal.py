"""The thesis's mapping and VFH as its text describes them, in floats, recomputed every step: the
baseline that table 5.2 (0.093 s mapping, 0.223 s VFH on the ATmega2560) is compared with.

LiteralLocalGrid, LiteralGlobalGrid and LiteralVfh have the constructors, methods and result
attributes of local_grid.LocalGrid, global_grid.GlobalGrid and vfh.Vfh, so a pipeline can swap
them (``use_literal_stages``). Nothing is tabulated:

- local grid (3.2.1): per echoing sonar, the echo arc sampled at the bearings the optimised tables
  use (N = beam / local_grid.arc_step_cdeg), each sample placed by eq. 3.24 (x = d cos(theta) /
  cell, y = d sin(theta) / cell: one cos and one sin per sample); a cell's probability is its
  share of the arc's samples. Only a detected object is marked ("若有偵測到物體", 1.3 B a): a
  sonar with no echo marks nothing, and nothing is marked free;
- global grid (3.2.3): the four corners of the local grid rotated by the yaw, and every global
  cell of their bounding box mapped back to a local cell by the inverse rotation, in floats;
- VFH (4.1): every cell of the global grid (the whole map, 1.3 C and 4.1.2 "全域地圖裡每個網格"),
  every step: beta by atan2 (eq. 4.3), the distance by sqrt, m = c^2 (a - b d) (eq. 4.1) with
  a - b d_max = 0 at the farthest cell (4.1.1, eq. 4.2), sector k = INT(beta / alpha) (eq. 4.3),
  h_k = the sum of its cells' m (eq. 4.4), and the smoothed h'_k = the mean of h_k and the five
  sectors on each side ("取前後各五個數值做平均", 1.3 C b). Those are the thesis profile's
  settings (VfhSettings() defaults) whatever the board's configuration. The valley and direction
  logic (4.1.3-4.1.4, eqs. 4.5-4.6) is vfh.Vfh's own code with the board's settings.

What the thesis leaves open takes the project's default (docs/avr.md lists each choice): the
sonar bearings, the global grid's certainty rule and its following the vehicle, the threshold.
"""
import math

from shared_algos.global_grid import GlobalGrid
from shared_algos.local_grid import LocalGrid, OCC_MAX
from shared_algos.sonar_layout import RANGE_INVALID, RANGE_NO_ECHO
from shared_algos.trig import wrap_cdeg
from shared_algos.vfh import Vfh, VfhSettings

THESIS_VFH = VfhSettings()   # the thesis profile: l = 5 (1.3 C b), the whole grid as window


def _is_int(v):
    return isinstance(v, int) and not isinstance(v, bool)


class LiteralLocalGrid(LocalGrid):
    """Same API as LocalGrid; the tables built by the parent are not used by update(). Also
    ``samples`` and ``marked`` after update (what it computed: host.literal_cost)."""

    def __init__(self, layout=None, settings=None):
        LocalGrid.__init__(self, layout, settings)
        self.arc_counts = [0] * self.size   # samples of one arc per cell
        self.samples = 0                    # arc samples drawn by the last update (eq. 3.24 each)
        self.marked = 0                     # cells the last update's arcs marked (counted per arc)

    def update(self, ranges_cm):
        lay = self.layout
        n = lay.count
        if len(ranges_cm) < n:
            raise ValueError("local grid needs %d ranges, got %d" % (n, len(ranges_cm)))
        occ = self.occ
        seen = self.seen
        for k in range(self.size):
            occ[k] = 0
            seen[k] = 0
        flags = 0
        self.samples = 0
        self.marked = 0
        for i in range(n):
            r = ranges_cm[i]
            if not _is_int(r) or r == RANGE_INVALID:
                flags |= 1 << i
            elif r != RANGE_NO_ECHO:
                if r < lay.min_cm[i] or r > lay.max_cm[i]:
                    flags |= 1 << i
                else:
                    self._mark_arc(r, lay.bearing_cdeg[i], lay.beam_cdeg[i])
        self.flags = flags
        return flags

    def _mark_arc(self, r, bearing, beam):
        """eq. 3.24 at each sample bearing of the beam; each cell gets its share of the samples."""
        cell = float(self.cell_cm)
        half = self.cols // 2
        ns = beam // self.settings.arc_step_cdeg
        if ns < 1:
            ns = 1
        counts = self.arc_counts
        for k in range(self.size):
            counts[k] = 0
        self.samples += ns
        lo = bearing - beam / 2.0
        for k in range(ns):
            th = math.radians((lo + (k + 0.5) * beam / ns) / 100.0)
            x = r * math.cos(th) / cell
            y = r * math.sin(th) / cell + half
            if x < 0 or y < 0 or x >= self.rows or y >= self.cols:
                continue
            counts[int(x) * self.cols + int(y)] += 1
        occ = self.occ
        for idx in range(self.size):
            if counts[idx]:
                self.marked += 1
                share = int(counts[idx] * float(OCC_MAX) / ns + 0.5)
                self.seen[idx] = 1
                if share > occ[idx]:
                    occ[idx] = share


class LiteralGlobalGrid(GlobalGrid):
    """Same API as GlobalGrid; the inverse mapping in floats. Also ``box_cells`` after update."""

    def update(self, local_grid, x_cm, y_cm, yaw_cdeg):
        for name, v in (("x_cm", x_cm), ("y_cm", y_cm), ("yaw_cdeg", yaw_cdeg)):
            if not _is_int(v):
                raise ValueError("global grid %s must be an integer, got %r" % (name, v))
        yaw = wrap_cdeg(yaw_cdeg)
        self.recentre(x_cm, y_cm)
        self.x_cm = x_cm
        self.y_cm = y_cm
        self.yaw_cdeg = yaw
        cell = float(self.cell_cm)
        psi = math.radians(yaw / 100.0)
        cs = math.cos(psi)
        sn = math.sin(psi)
        # vehicle position in grid-cell units (row axis north, col axis east)
        vn = x_cm / cell - self.origin_n
        ve = y_cm / cell - self.origin_e
        rlo, rhi, clo, chi = self._corner_box(vn, ve, cs, sn)
        self.box_cells = (rhi - rlo + 1) * (chi - clo + 1)   # cells mapped back this update
        written = 0
        for r in range(rlo, rhi + 1):
            for c in range(clo, chi + 1):
                written += self._map_back(local_grid, r, c, vn, ve, cs, sn)
        self.written = written
        return written

    def _corner_box(self, vn, ve, cs, sn):
        """Rows and columns covered by the rotated local grid's four corners (3.2.3), one cell of
        margin each side, clipped to the grid."""
        rmin = cmin = 1e30
        rmax = cmax = -1e30
        for f in (0.0, float(self.local_rows)):
            for lat in (-self.local_cols / 2.0, self.local_cols / 2.0):
                rr = vn + f * cs - lat * sn
                cc = ve + f * sn + lat * cs
                rmin = min(rmin, rr)
                rmax = max(rmax, rr)
                cmin = min(cmin, cc)
                cmax = max(cmax, cc)
        top = self.size - 1
        return (max(0, int(math.floor(rmin)) - 1), min(top, int(math.floor(rmax)) + 1),
                max(0, int(math.floor(cmin)) - 1), min(top, int(math.floor(cmax)) + 1))

    def _map_back(self, local_grid, r, c, vn, ve, cs, sn):
        """Global cell (r, c) by the inverse rotation to its local cell; 1 if it was written."""
        dn = r + 0.5 - vn
        de = c + 0.5 - ve
        lr = int(math.floor(dn * cs + de * sn))
        lc = int(math.floor(-dn * sn + de * cs + self.local_cols / 2.0))
        if lr < 0 or lr >= self.local_rows or lc < 0 or lc >= self.local_cols:
            return 0
        li = lr * self.local_cols + lc
        if not local_grid.seen[li]:
            return 0
        s = self.settings
        gi = r * self.size + c
        o = local_grid.occ[li]
        if o >= s.occ_hit_min:
            self.cert[gi] = min(s.cert_max, self.cert[gi] + s.hit_increment)
            return 1
        if o == 0:
            self.cert[gi] = max(0, self.cert[gi] - s.free_decrement)
            return 1
        return 0


class LiteralVfh(Vfh):
    """Same API as Vfh; eqs. 4.1-4.4 and the mean smoothing in floats over every cell, every step,
    with the thesis profile's window and l; valleys and direction by Vfh's code."""
    INCREMENTAL = False   # every step sums every cell (Vfh.step never uses a grid's change log)

    def __init__(self, grid_settings=None, settings=None):
        Vfh.__init__(self, grid_settings, settings)
        K = self.sectors
        self.hist = [0.0] * K
        self.smooth = [0.0] * K
        gs = self.grid_settings
        self.l = THESIS_VFH.smoothing_l
        self.d_max = (gs.size // 2) * float(gs.cell_cm) * math.sqrt(2.0)   # eq. 4.2: the farthest cell
        b = self.settings.weight_b
        self.a = b * self.d_max                                            # a - b d_max = 0
        # the board's threshold rule (the thesis gives none), as a mean over the 2l + 1 sectors;
        # the low one (VFH+ hysteresis) in the board's ratio
        t = gs.cert_max ** 2 * (self.a - b * self.settings.threshold_distance_cm) / (2 * self.l + 1)
        self.threshold_low = t * self.threshold_low / self.threshold
        self.threshold = t
        for k in range(K):
            self.sector_near_cm[k] = -1   # no proximity sectors: the thesis has none

    def take_state(self, vfh):
        """The previous direction and the per-sector blocked state of ``vfh`` (another Vfh)."""
        self.prev_direction_cdeg = vfh.prev_direction_cdeg
        self._blocked_state[:] = vfh._blocked_state

    def _histogram(self, cert):
        K = self.sectors
        h = self.hist
        for k in range(K):
            h[k] = 0.0   # type: ignore[call-overload]  # a list of floats here, Vfh's array('i') in the base
        n = self.size
        c0 = n // 2
        cell = float(self.grid_settings.cell_cm)
        alpha = 360.0 / K
        b = self.settings.weight_b
        for i in range(self.ncells):
            row = i // n
            dn = row - c0
            de = i - row * n - c0
            if dn == 0 and de == 0:
                continue
            beta = math.degrees(math.atan2(de, dn))             # eq. 4.3
            if beta < 0:
                beta += 360.0
            d = math.sqrt(dn * dn + de * de) * cell
            c = float(cert[i])
            m = c * c * (self.a - b * d)                          # eq. 4.1
            k = int(beta / alpha)                                 # eq. 4.3
            h[k if k < K else K - 1] += m                         # eq. 4.4
        self.near_cm = -1
        self.near_sector = -1

    def _smooth_and_threshold(self):
        K = self.sectors
        L = self.l
        h = self.hist
        sm = self.smooth
        for k in range(K):
            acc = 0.0
            for j in range(-L, L + 1):
                acc += h[(k + j) % K]
            sm[k] = acc / (2 * L + 1)                             # h'_k, the mean (1.3 C b)
        state = self._blocked_state
        for k in range(K):
            if sm[k] >= self.threshold:
                state[k] = 1
            elif sm[k] < self.threshold_low:
                state[k] = 0
            self.free[k] = 0 if state[k] else 1


def use_literal_stages(pipeline):
    """Swap ``pipeline``'s local grid, global grid and VFH for the literal ones (what the
    -DAVOID_LITERAL firmware runs), keeping the map (cert, origin, pose) and the VFH's previous
    direction and per-sector state."""
    cfg = pipeline.config
    old_grid = pipeline.grid
    old_vfh = pipeline.vfh
    pipeline.local = LiteralLocalGrid(pipeline.layout, cfg.local_grid)
    grid = LiteralGlobalGrid(cfg.global_grid, cfg.local_grid)
    grid.cert[:] = old_grid.cert
    grid.origin_n = old_grid.origin_n
    grid.origin_e = old_grid.origin_e
    grid.x_cm = old_grid.x_cm
    grid.y_cm = old_grid.y_cm
    grid.yaw_cdeg = old_grid.yaw_cdeg
    pipeline.grid = grid
    vfh = LiteralVfh(cfg.global_grid, cfg.vfh)
    vfh.take_state(old_vfh)
    pipeline.vfh = vfh
    return pipeline
