// See fence.h. Statement for statement shared_algos/fence.py.
#include "fence.h"
#include <string.h>
#include "params_gen.h"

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

static constexpr int32_t CELL = tables::GLOBAL_CELL_CM;
static constexpr uint8_t SIZE = GlobalGrid::SIZE;
static_assert((int32_t)SIZE * CELL <= 0xFFFF, "grid offsets fit 16 bits");

// floor(x / CELL) for 0 <= x < SIZE * CELL: a multiply by the Q22 reciprocal where that is exact
// for every such x (x * (M*CELL - 2^22) < 2^22), else a 16-bit division
static constexpr uint32_t RECIP_M = ((1UL << 22) + CELL - 1) / CELL;
static constexpr bool RECIP_EXACT = RECIP_M <= 0xFFFF &&
    (uint32_t)SIZE * CELL * (RECIP_M * CELL - (1UL << 22)) < (1UL << 22);
static inline uint8_t div_cell(uint16_t x)
{
    if (RECIP_EXACT)   // the product's upper half, shifted by 6: no 32-bit shift loop
        return (uint8_t)((uint16_t)(((uint32_t)x * (uint16_t)RECIP_M) >> 16) >> 6);
    return (uint8_t)(x / (uint16_t)CELL);
}

// The Python's first inside row, r_first = -floor_div(half - lo, cell) - origin, is ceil(d / cell)
// with d = lo - (origin * cell + half), the distance from the grid's first cell centre; clamped
// to [0, SIZE] (rows before it are outside)
static inline uint8_t first_inside(int32_t d)
{
    if (d <= 0)
        return 0;
    if (d > (int32_t)(SIZE - 1) * CELL)
        return SIZE;
    return div_cell((uint16_t)(d + CELL - 1));
}

// and r_last + 1 = floor(d / cell) + 1 with d = hi - (origin * cell + half), clamped to [0, SIZE]
static inline uint8_t past_inside(int32_t d)
{
    if (d < 0)
        return 0;
    if (d >= (int32_t)(SIZE - 1) * CELL)
        return SIZE;
    return (uint8_t)(div_cell((uint16_t)d) + 1);
}

// memset for the painted runs: 8 stores per iteration on the AVR (~2.4 cycles a byte, avr-libc's
// memset takes 6); returns dst + n
static inline uint8_t *fill(uint8_t *dst, uint8_t v, uint16_t n)
{
#if defined(__AVR__)
    static_assert((uint16_t)SIZE * SIZE < 8 * 256, "the block count fits one byte");
    uint8_t blocks = (uint8_t)(n >> 3), rest = (uint8_t)(n & 7);
    __asm__ volatile(
        "    tst  %[b]\n\t"
        "    breq 2f\n\t"
        "1:  st Z+, %[v]\n\tst Z+, %[v]\n\tst Z+, %[v]\n\tst Z+, %[v]\n\t"
        "    st Z+, %[v]\n\tst Z+, %[v]\n\tst Z+, %[v]\n\tst Z+, %[v]\n\t"
        "    dec  %[b]\n\t"
        "    brne 1b\n\t"
        "2:  tst  %[r]\n\t"
        "    breq 4f\n\t"
        "3:  st Z+, %[v]\n\t"
        "    dec  %[r]\n\t"
        "    brne 3b\n\t"
        "4:\n\t"
        : "+z"(dst), [b] "+r"(blocks), [r] "+r"(rest)
        : [v] "r"(v)
        : "memory");
    return dst;
#else
    memset(dst, v, n);
    return dst + n;
#endif
}

uint16_t Fence::paint(GlobalGrid &grid, int32_t x_cm, int32_t y_cm)
{
    painted = 0;
    if (!enabled)
        return 0;
    const int32_t cell = CELL;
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
    // inside cells: lo <= n*cell + half <= hi. Rows [in0, in1) are inside rows, in them columns
    // [0, left) and [right, SIZE) are outside (the Python's r_first, r_last + 1, c_first,
    // c_last + 1, clamped to the grid: the same cells)
    const int32_t n0 = grid.origin_n * cell + half, e0 = grid.origin_e * cell + half;
    const uint8_t in0 = first_inside(lo_n - n0), in1 = past_inside(hi_n - n0);
    const uint8_t left = first_inside(lo_e - e0), right = past_inside(hi_e - e0);
    if (in0 == 0 && in1 == SIZE && left == 0 && right == SIZE)
        return 0;   // the whole grid is inside
    const uint8_t cmax = params::GLOBAL_GRID_CERT_MAX;
    uint8_t *cert = grid.cert;
    constexpr uint16_t total = (uint16_t)SIZE * SIZE;
    uint16_t n;
    if (in1 <= in0) {
        fill(cert, cmax, total);
        n = total;
    } else {
        // counted as the Python counts (outside rows whole, inside rows their two runs) ...
        const uint8_t rows_in = (uint8_t)(in1 - in0);
        n = (uint16_t)(SIZE - rows_in) * SIZE + (uint16_t)rows_in * (uint16_t)(left + (SIZE - right));
        // ... painted as contiguous runs: the rows before the first inside row with its left run,
        // then each inside row's right run with the next row's left run (the last one's with
        // every row after it). Where the runs overlap (left > right) the union is painted.
        uint8_t *p = fill(cert, cmax, (uint16_t)in0 * SIZE + left);
        const int16_t skip = (int16_t)right - left;         // the inside run
        const uint16_t run = (uint16_t)(SIZE - right) + left;
        for (uint8_t r = in0 + 1; r < in1; r++) {
            p += skip;
            p = fill(p, cmax, run);
        }
        p += skip;
        fill(p, cmax, (uint16_t)(cert + total - p));
    }
    painted = n;
    return n;
}
