#include "trig.h"
#include "tables_gen.h"

// floor(x / 100) for x < 43699 by a multiply and a shift (exact in that range; no division call)
static inline uint16_t div100(uint16_t x)
{
    return (uint16_t)(((uint32_t)x * 5243UL) >> 19);
}

static int16_t sin_q1(uint16_t a)   // a in [0, 9000]
{
    uint8_t d = (uint8_t)div100(a);
    uint8_t f = (uint8_t)(a - d * 100);
    int16_t lo = (int16_t)pgm_read_word(&tables::SIN_Q14_DEG[d]);
    if (f == 0)
        return lo;
    int16_t hi = (int16_t)pgm_read_word(&tables::SIN_Q14_DEG[d + 1]);
    // (hi - lo) <= 286, f <= 99: the numerator stays below 28400
    return (int16_t)(lo + div100((uint16_t)(hi - lo) * (uint16_t)f + 50));
}

int16_t sin_q14(int32_t angle_cdeg)
{
    uint16_t a = (uint16_t)wrap_cdeg(angle_cdeg);
    if (a < 9000)
        return sin_q1(a);
    if (a < 18000)
        return sin_q1(18000 - a);
    if (a < 27000)
        return (int16_t)-sin_q1(a - 18000);
    return (int16_t)-sin_q1(36000 - a);
}

int32_t angle_diff_cdeg(int32_t a_cdeg, int32_t b_cdeg)
{
    int32_t d = wrap_cdeg(a_cdeg - b_cdeg);
    return d > 18000 ? FULL_TURN_CDEG - d : d;
}

// floor(sqrt(n)), the same integer as shared_algos.trig.isqrt (Newton's method there; here digit by
// digit: shifts, compares and subtractions, no 32-bit division)
uint32_t isqrt_u32(uint32_t n)
{
    uint32_t res = 0;
    uint32_t bit = 1UL << 30;
    while (bit > n)
        bit >>= 2;
    while (bit) {
        if (n >= res + bit) {
            n -= res + bit;
            res = (res >> 1) + bit;
        } else {
            res >>= 1;
        }
        bit >>= 2;
    }
    return res;
}
