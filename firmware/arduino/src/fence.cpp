// See fence.h. Statement for statement shared_algos/fence.py.
#include "fence.h"
#include <string.h>
#include "params_gen.h"
#include "trig.h"

static_assert(params::FENCE_ENABLED == 0 || params::FENCE_ENABLED == 1, "fence.enabled is 0 or 1");
static_assert(params::FENCE_MARGIN_CM >= 0 && params::FENCE_MARGIN_CM <= 0xFFFF,
              "fence.margin_cm fits the FENCE_STATE field");
static_assert(params::FENCE_NORTH_MAX_CM - params::FENCE_NORTH_MIN_CM > 2 * params::FENCE_MARGIN_CM &&
              params::FENCE_EAST_MAX_CM - params::FENCE_EAST_MIN_CM > 2 * params::FENCE_MARGIN_CM,
              "fence.* settings form a box (shared_algos.fence.check_box)");

void Fence::init()
{
    enabled = params::FENCE_ENABLED;
    north_min_cm = params::FENCE_NORTH_MIN_CM;
    north_max_cm = params::FENCE_NORTH_MAX_CM;
    east_min_cm = params::FENCE_EAST_MIN_CM;
    east_max_cm = params::FENCE_EAST_MAX_CM;
    margin_cm = params::FENCE_MARGIN_CM;
    painted = 0;
}

static inline bool within_limit(int32_t v)
{
    return v <= Fence::POSITION_LIMIT_CM && v >= -Fence::POSITION_LIMIT_CM;
}

bool Fence::set(uint8_t en, int32_t nmin, int32_t nmax, int32_t emin, int32_t emax, int32_t m)
{
    if (en > 1)
        return false;
    // check_box: every value within the position limit, then the margin and the box
    if (!within_limit(nmin) || !within_limit(nmax) || !within_limit(emin) || !within_limit(emax) ||
        !within_limit(m))
        return false;
    if (m < 0)
        return false;
    // |values| <= 2^24: the differences and 2 * margin fit int32
    if (nmax - nmin <= 2 * m || emax - emin <= 2 * m)
        return false;
    enabled = en;
    north_min_cm = nmin;
    north_max_cm = nmax;
    east_min_cm = emin;
    east_max_cm = emax;
    margin_cm = m;
    return true;
}

// Python's floor_div(a, cell) (C's '/' truncates toward zero); 16-bit divisions near home
static inline int32_t fdiv_cell(int32_t a)
{
    int32_t rem;
    return floor_divmod_i32(a, tables::GLOBAL_CELL_CM, rem);
}

uint16_t Fence::paint(GlobalGrid &grid, int32_t x_cm, int32_t y_cm)
{
    painted = 0;
    if (!enabled)
        return 0;
    const int32_t cell = tables::GLOBAL_CELL_CM;
    const int32_t half = cell / 2;
    const int32_t m = margin_cm;
    int32_t lo_n = north_min_cm + m;
    int32_t hi_n = north_max_cm - m;
    int32_t lo_e = east_min_cm + m;
    int32_t hi_e = east_max_cm - m;
    // never close in on the vehicle
    if (lo_n > x_cm - cell)
        lo_n = x_cm - cell;
    if (hi_n < x_cm + cell)
        hi_n = x_cm + cell;
    if (lo_e > y_cm - cell)
        lo_e = y_cm - cell;
    if (hi_e < y_cm + cell)
        hi_e = y_cm + cell;
    constexpr uint8_t size = GlobalGrid::SIZE;
    // the whole grid is inside when its first and last cell centres are (the Python's test
    // r_first <= 0 and r_last >= size - 1 etc. below, without its four divisions)
    const int32_t n0 = grid.origin_n * cell + half, e0 = grid.origin_e * cell + half;
    if (lo_n <= n0 && hi_n >= n0 + (size - 1) * cell && lo_e <= e0 && hi_e >= e0 + (size - 1) * cell)
        return 0;
    // inside cells: lo <= n*cell + half <= hi, as grid rows/cols
    const int32_t r_first = -fdiv_cell(half - lo_n) - grid.origin_n;
    const int32_t r_last = fdiv_cell(hi_n - half) - grid.origin_n;
    const int32_t c_first = -fdiv_cell(half - lo_e) - grid.origin_e;
    const int32_t c_last = fdiv_cell(hi_e - half) - grid.origin_e;
    if (r_first <= 0 && r_last >= size - 1 && c_first <= 0 && c_last >= size - 1)
        return 0;   // the whole grid is inside
    // rows r_in0..r_in1 are inside rows; in them, columns [0, left) and [right, size) are outside
    const uint8_t r_in0 = r_first < 0 ? 0 : (r_first > size ? size : (uint8_t)r_first);
    const uint8_t r_in1 = r_last < 0 ? 0 : (r_last >= size ? size : (uint8_t)(r_last + 1));   // exclusive
    const uint8_t left = c_first < 0 ? 0 : (c_first > size ? size : (uint8_t)c_first);
    const uint8_t right = c_last < 0 ? 0 : (c_last + 1 >= size ? size : (uint8_t)(c_last + 1));
    const uint8_t cmax = params::GLOBAL_GRID_CERT_MAX;
    uint8_t *cert = grid.cert;
    uint16_t n = 0;
    for (uint8_t r = 0; r < size; r++, cert += size) {
        if (r < r_in0 || r >= r_in1) {
            memset(cert, cmax, size);
            n += size;
            continue;
        }
        if (left) {
            memset(cert, cmax, left);
            n += left;
        }
        if (right < size) {
            memset(cert + right, cmax, size - right);
            n += (uint8_t)(size - right);
        }
    }
    painted = n;
    return n;
}
