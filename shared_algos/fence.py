"""Geofence: a box around home, painted into the global grid as certain obstacles.

The thesis has no notion of where the vehicle may fly: a local method such as VFH follows a wall
round its end, wherever that leads. Both peers have a fence: ArduPilot's AC_Avoid treats the
fence (FENCE_ENABLE, FENCE_MARGIN) like an obstacle and stops or slides along it, PX4 has its
geofence. Here the fence is a box in the board's own frame (north/east from home, cm: the frame
of the dead-reckoned position ``x_cm``/``y_cm``), and each step every global cell whose centre
lies beyond it is set to full certainty after the sonar update and before VFH. VFH then sees the
fence as a wall: it steers along it and the lean-away keeps off it, with the same thresholds as
for a real wall, and nothing downstream needs to know about fences.

- A cell (n, e) is outside when its centre (n*cell + cell/2, e*cell + cell/2) is below
  ``*_min_cm + margin_cm`` or above ``*_max_cm - margin_cm``.
- The fence never closes in on the vehicle: on a side where the vehicle is within one cell of
  the line, or beyond it (a breach, e.g. from GPS drift), that side's line is moved out to one
  cell beyond the vehicle, so the vehicle is pushed back in instead of being boxed in and
  hovering.
- Integer only, no allocation; per step it touches only the painted cells (none while the
  vehicle is more than half the grid from the fence). Bit-exact with the C++ port.

It is set from the ``fence.*`` settings at start, and at run time by the protocol's FENCE
message (a host sends the flight area of a world, a ground station the site's fence).
"""
from shared_algos._compat import floor_div
from shared_algos._settings import Settings, param
from shared_algos.global_grid import POSITION_LIMIT_CM

PARAMS = (
    param(name="enabled", unit="", default=0, minimum=0, maximum=1,
          section="project (ArduPilot FENCE_ENABLE)", disabled_by=0,
          help="1 = cells beyond the fence box count as certain obstacles; 0 = no fence (thesis)."),
    param(name="north_min_cm", unit="cm", default=-10000, minimum=-POSITION_LIMIT_CM, maximum=POSITION_LIMIT_CM,
          section="project", disabled_by=None,
          help="Fence box, south edge: north from home, cm."),
    param(name="north_max_cm", unit="cm", default=10000, minimum=-POSITION_LIMIT_CM, maximum=POSITION_LIMIT_CM,
          section="project", disabled_by=None,
          help="Fence box, north edge: north from home, cm."),
    param(name="east_min_cm", unit="cm", default=-10000, minimum=-POSITION_LIMIT_CM, maximum=POSITION_LIMIT_CM,
          section="project", disabled_by=None,
          help="Fence box, west edge: east from home, cm."),
    param(name="east_max_cm", unit="cm", default=10000, minimum=-POSITION_LIMIT_CM, maximum=POSITION_LIMIT_CM,
          section="project", disabled_by=None,
          help="Fence box, east edge: east from home, cm."),
    param(name="margin_cm", unit="cm", default=0, minimum=0, maximum=10000,
          section="project (ArduPilot FENCE_MARGIN)", disabled_by=None,
          help="The painted wall stands this far inside the fence box."),
)


class FenceSettings(Settings):
    GROUP = "fence"
    PARAMS = PARAMS

    def check(self):
        check_box(self.north_min_cm, self.north_max_cm, self.east_min_cm, self.east_max_cm,
                  self.margin_cm, "setting fence.")


def check_box(north_min_cm, north_max_cm, east_min_cm, east_max_cm, margin_cm, what="fence "):
    """Raise ValueError naming the problem unless the box is well formed."""
    for name, v in (("north_min_cm", north_min_cm), ("north_max_cm", north_max_cm),
                    ("east_min_cm", east_min_cm), ("east_max_cm", east_max_cm), ("margin_cm", margin_cm)):
        if isinstance(v, bool) or not isinstance(v, int):
            raise ValueError("%s%s must be an integer (cm), got %r" % (what, name, v))
        if v > POSITION_LIMIT_CM or v < -POSITION_LIMIT_CM:
            raise ValueError("%s%s=%d is beyond +-%d cm" % (what, name, v, POSITION_LIMIT_CM))
    if margin_cm < 0:
        raise ValueError("%smargin_cm=%d must not be negative" % (what, margin_cm))
    if north_max_cm - north_min_cm <= 2 * margin_cm:
        raise ValueError("%snorth_max_cm=%d must exceed north_min_cm=%d by more than twice margin_cm=%d"
                         % (what, north_max_cm, north_min_cm, margin_cm))
    if east_max_cm - east_min_cm <= 2 * margin_cm:
        raise ValueError("%seast_max_cm=%d must exceed east_min_cm=%d by more than twice margin_cm=%d"
                         % (what, east_max_cm, east_min_cm, margin_cm))


class Fence:
    """``set(enabled, north_min_cm, north_max_cm, east_min_cm, east_max_cm[, margin_cm])``;
    ``paint(grid, x_cm, y_cm)`` -> number of cells painted this step (also in ``painted``)."""

    def __init__(self, settings=None):
        s = settings if settings is not None else FenceSettings()
        self.settings = s
        self.painted = 0
        self._fills = None
        self.set(s.enabled, s.north_min_cm, s.north_max_cm, s.east_min_cm, s.east_max_cm, s.margin_cm)

    def set(self, enabled, north_min_cm, north_max_cm, east_min_cm, east_max_cm, margin_cm=None):
        if margin_cm is None:
            margin_cm = self.settings.margin_cm
        if enabled is True or enabled is False:
            enabled = 1 if enabled else 0
        if not isinstance(enabled, int) or enabled not in (0, 1):
            raise ValueError("fence enabled must be 0 or 1, got %r" % (enabled,))
        check_box(north_min_cm, north_max_cm, east_min_cm, east_max_cm, margin_cm)
        self.enabled = enabled
        self.north_min_cm = north_min_cm
        self.north_max_cm = north_max_cm
        self.east_min_cm = east_min_cm
        self.east_max_cm = east_max_cm
        self.margin_cm = margin_cm

    def paint(self, grid, x_cm, y_cm):
        """Set every cell of ``grid`` (a recentred GlobalGrid) beyond the fence to cert_max."""
        self.painted = 0
        if not self.enabled:
            return 0
        cell = grid.cell_cm
        half = cell // 2
        m = self.margin_cm
        lo_n = self.north_min_cm + m
        hi_n = self.north_max_cm - m
        lo_e = self.east_min_cm + m
        hi_e = self.east_max_cm - m
        # never close in on the vehicle
        if lo_n > x_cm - cell:
            lo_n = x_cm - cell
        if hi_n < x_cm + cell:
            hi_n = x_cm + cell
        if lo_e > y_cm - cell:
            lo_e = y_cm - cell
        if hi_e < y_cm + cell:
            hi_e = y_cm + cell
        # inside cells: lo <= n*cell + half <= hi, as grid rows/cols
        r_first = -floor_div(half - lo_n, cell) - grid.origin_n
        r_last = floor_div(hi_n - half, cell) - grid.origin_n
        c_first = -floor_div(half - lo_e, cell) - grid.origin_e
        c_last = floor_div(hi_e - half, cell) - grid.origin_e
        size = grid.size
        if r_first <= 0 and r_last >= size - 1 and c_first <= 0 and c_last >= size - 1:
            return 0   # the whole grid is inside
        cert = grid.cert
        fills = self._fills_for(size, grid.settings.cert_max)
        n = 0
        left = c_first if c_first < size else size     # row cells 0 .. left-1 are outside
        right = c_last + 1 if c_last >= 0 else 0       # and right .. size-1
        for r in range(size):
            base = r * size
            if r < r_first or r > r_last:
                cert[base:base + size] = fills[size]
                n += size
                continue
            if left > 0:
                cert[base:base + left] = fills[left]
                n += left
            if right < size:
                cert[base + right:base + size] = fills[size - right]
                n += size - right
        self.painted = n
        if n:
            grid.touch_all()   # the VFH sums the whole grid after a paint
        return n

    def _fills_for(self, size, cert_max):
        """Runs of cert_max of every length 0..size, made once per grid shape (a paint then
        writes a run with one slice assignment and allocates nothing)."""
        f = self._fills
        if f is None or len(f) != size + 1 or (size and f[1][0] != cert_max):
            f = self._make_fills(size, cert_max)
        return f

    def _make_fills(self, size, cert_max):
        # (apart from _fills_for: a comprehension's captured names cost a heap cell per call)
        f = [bytes([cert_max]) * k for k in range(size + 1)]
        self._fills = f
        return f
