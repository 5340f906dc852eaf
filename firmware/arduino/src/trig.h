// Integer trigonometry (mirror of shared_algos/trig.py): Q14 sine/cosine of centidegrees from the
// 1-degree quarter-wave table with linear interpolation, angle wrapping, integer sqrt.
#pragma once
#include <stdint.h>

constexpr int16_t Q14_ONE = 16384;
constexpr int32_t FULL_TURN_CDEG = 36000;

// angle in centidegrees wrapped to [0, 36000) (Python's floor modulo)
static inline int32_t wrap_cdeg(int32_t a)
{
    if (a >= 0 && a < FULL_TURN_CDEG)
        return a;   // the usual case: no 32-bit division
    if (a >= -FULL_TURN_CDEG && a < 0)
        return a + FULL_TURN_CDEG;
    a %= FULL_TURN_CDEG;
    return a < 0 ? a + FULL_TURN_CDEG : a;
}
// angle wrapped to [-18000, 18000) (shared_algos.trig.wrap_signed_cdeg)
static inline int32_t wrap_signed_cdeg(int32_t a) { return wrap_cdeg(a + 18000) - 18000; }
int32_t angle_diff_cdeg(int32_t a_cdeg, int32_t b_cdeg);   // 0..18000
int16_t sin_q14(int32_t angle_cdeg);
static inline int16_t cos_q14(int32_t angle_cdeg) { return sin_q14(angle_cdeg + 9000); }
uint32_t isqrt_u32(uint32_t n);   // floor(sqrt(n))

// floor(a / b) and the non-negative remainder a - b*floor(a/b), for b > 0, one division
static inline int32_t floor_divmod_i32(int32_t a, int32_t b, int32_t &rem)
{
    if (a >= 0 && a <= 0xFFFF && b <= 0xFF) {   // within 655 m of home: a 16-bit division
        const uint16_t q16 = (uint16_t)a / (uint16_t)b;
        rem = (int32_t)((uint16_t)a - q16 * (uint16_t)b);
        return q16;
    }
    if (a < 0 && a >= -65000 && b <= 0xFF) {     // floor(a / b) = -ceil(-a / b)
        const uint16_t q16 = (uint16_t)((uint16_t)(-a) + (uint16_t)(b - 1)) / (uint16_t)b;
        const int32_t q = -(int32_t)q16;
        rem = a - q * b;
        return q;
    }
    int32_t q = a / b;
    int32_t r = a - q * b;
    if (r < 0) {
        q--;
        r += b;
    }
    rem = r;
    return q;
}

// floor(a / b) for b > 0 (C's '/' truncates toward zero; Python's '//' floors)
static inline int32_t floor_div_i32(int32_t a, int32_t b)
{
    int32_t q = a / b;
    if ((a % b) != 0 && a < 0)
        q--;
    return q;
}
