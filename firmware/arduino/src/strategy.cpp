#include "strategy.h"
#include "params_gen.h"
#include "trig.h"

using namespace proto;

static int32_t wrap_signed_cdeg(int32_t a) { return wrap_cdeg(a + 18000) - 18000; }

// floor(m * pct / 100) for 0 <= m <= 18000: with m = 100 q + r it is q pct + floor(r pct / 100),
// all 16-bit when r pct (< 100 pct) fits (pct <= 655: every gain in the parameter range but the
// largest), else the plain 32-bit form
static int32_t mul_pct(uint16_t m, uint16_t pct)
{
    if (pct <= 655) {
        const uint16_t q = m / 100, r = m - q * 100;
        return (int32_t)q * pct + (uint16_t)(r * pct) / 100;
    }
    return ((int32_t)m * pct) / 100;
}

static int32_t scale(int32_t e, int32_t pct, int32_t limit)
{
    if (e >= 0) {
        const int32_t v = mul_pct((uint16_t)e, (uint16_t)pct);
        return v < limit ? v : limit;
    }
    const int32_t v = mul_pct((uint16_t)-e, (uint16_t)pct);
    return v < limit ? -v : -limit;
}

// a * q >> shift, truncated toward zero (as C's '/' on the magnitudes)
static int32_t mul_q(int32_t a, int32_t q, uint8_t shift)
{
    const int32_t p = a * q;
    return p >= 0 ? (p >> shift) : -((-p) >> shift);
}

static const int8_t FWD_SIGN = params::STRATEGY_ELEVATOR_FORWARD == params::STRATEGY_ELEVATOR_FORWARD_HIGH ? 1 : -1;

void Strategy::init(const RcCalibration *c)
{
    for (uint8_t k = 0; k < 4; k++) {
        cals[k] = c[k];
        out_us[k] = c[k].centre_us;
    }
    out_us[0] = c[0].min_us;
    mode = MODE_HOVER;
    error_cdeg = roll_cdeg = yaw_stick_cdeg = 0;
    lean_roll_cdeg = lean_pitch_cdeg = 0;
    slow_q8 = 256;
    vn_cm_s = ve_cm_s = 0;
    vel_valid = false;
    approach_cm_s = allowed_cm_s = 0;
}

bool Strategy::plausible(uint16_t pwm_us, uint8_t k) const
{
    const int32_t m = params::STRATEGY_FAILSAFE_MARGIN_US;
    return (int32_t)cals[k].min_us - m <= pwm_us && pwm_us <= (int32_t)cals[k].max_us + m;
}

void Strategy::neutral(uint16_t throttle_us)
{
    out_us[0] = throttle_us;
    out_us[1] = cals[1].centre_us;
    out_us[2] = cals[2].centre_us;
    out_us[3] = cals[3].centre_us;
}

// Speed control (Borenstein & Koren 1991: V = V_max (1 - h_c / h_m), h_m = the threshold): the
// forward-stick factor in Q8 from the heading sector's smoothed density, times cos(e).
int32_t Strategy::slow(const Vfh &vfh, int32_t cos_e_q14) const
{
    const int32_t pct = params::STRATEGY_SLOW_PCT;
    if (!pct)
        return 256;
    const int16_t k = vfh.k_fd;
    const int32_t t = tables::VFH_THRESHOLD;
    if (k < 0 || t <= 0)
        return 256;
    int32_t h = vfh.density[k];
    if (h > t)
        h = t;
    const uint16_t q8 = (uint16_t)((h << 8) / t);                 // <= 256
    const int32_t cut = (uint16_t)(q8 * (uint16_t)pct) / 100;       // <= 25600: 16-bit
    const int32_t f = 256 - cut;
    return (f * (cos_e_q14 >> 6)) >> 8;
}

// ArduPilot-style lean away from the nearest certain cell. Distance rule: fraction = 1 - d / brake
// distance; roll = -sin(rel) * fraction * max, pitch (forward +) = -cos(rel) * fraction * max.
// Velocity rule (brake_mode velocity, with a valid GPS velocity): lean = (v - allowed) * gain up to
// max, v = the approach speed toward the cell's sector centre, allowed = isqrt(2 a (d - stop)); no
// lean while v <= allowed.
static_assert(params::PIPELINE_MAX_SPEED_CM_S <= 32767, "GPS velocity components are 16-bit");
// v: |vn cos + ve sin| <= 2 * 32767 * 16384 < 2^31; (v - allowed) * gain <= 65534 * gain
static_assert(params::STRATEGY_BRAKE_GAIN_CDEG_PER_CM_S <= 32767, "velocity brake lean overflows int32");
// 2 a (d - stop) with d < brake distance
static_assert((int64_t)2 * params::STRATEGY_BRAKE_ACCEL_CM_S2 * params::STRATEGY_BRAKE_DISTANCE_CM <= 0x7FFFFFFFL,
              "velocity brake allowed-speed argument overflows int32");

void Strategy::lean(const Vfh &vfh, int32_t yaw_cdeg)
{
    const int32_t dist = params::STRATEGY_BRAKE_DISTANCE_CM;
    const int32_t d = vfh.near_cm;
    if (!dist || !params::STRATEGY_BRAKE_MAX_DEG || d < 0 || d >= dist)
        return;
    const int32_t width = tables::VFH_SECTOR_CDEG;
    const int32_t bearing = vfh.near_sector * width + width / 2;
    int32_t ln;
    if (params::STRATEGY_BRAKE_MODE == params::STRATEGY_BRAKE_MODE_VELOCITY && vel_valid) {
        // approach speed toward the cell (Q14 unit vector) against sqrt(2 a (d - stop)); '>>' on a
        // negative int32 is arithmetic in GCC (sign-extending: floor, as Python's >>)
        const int32_t v = ((int32_t)vn_cm_s * cos_q14(bearing) + (int32_t)ve_cm_s * sin_q14(bearing)) >> 14;
        const int32_t room = d - params::STRATEGY_BRAKE_STOP_CM;
        const int32_t allowed = room > 0 ? (int32_t)isqrt_u32((uint32_t)(2 * params::STRATEGY_BRAKE_ACCEL_CM_S2 * room)) : 0;
        approach_cm_s = v;
        allowed_cm_s = allowed;
        if (v <= allowed)
            return;
        ln = (v - allowed) * params::STRATEGY_BRAKE_GAIN_CDEG_PER_CM_S;
        const int32_t top = params::STRATEGY_BRAKE_MAX_DEG * 100;
        if (ln > top)
            ln = top;
    } else {
        // max_deg * 100 * (dist - d) <= 9000 * 1000 fits 24 bits: a cheaper division
        const uint16_t divisor = (uint16_t)(dist ? dist : 1);   // dist > 0 here; keeps a 0 setting from a warning
        ln = (int32_t)((rc_u24)(uint16_t)(params::STRATEGY_BRAKE_MAX_DEG * 100) * (uint16_t)(dist - d) / divisor);
    }
    const int32_t rel = bearing - yaw_cdeg;
    lean_roll_cdeg = -mul_q(ln, sin_q14(rel), 14);
    lean_pitch_cdeg = -mul_q(ln, cos_q14(rel), 14);
}

// the pilot's roll stick angle when roll_blend is 'add' (keeps the pilot's drift corrections), else 0
int32_t Strategy::pilot_roll_cdeg(const uint16_t *pilot_us) const
{
    if (params::STRATEGY_ROLL_BLEND != params::STRATEGY_ROLL_BLEND_ADD)
        return 0;
    return pwm_to_angle_cdeg(clamp_pwm_us(pilot_us[1], cals[1]), cals[1]);
}

uint8_t Strategy::step(const uint16_t *pilot_us, int32_t yaw_cdeg, const Vfh &vfh, int32_t direction_cdeg)
{
    error_cdeg = roll_cdeg = yaw_stick_cdeg = 0;
    bool ok = true;
    for (uint8_t k = 0; k < 4; k++)
        if (!plausible(pilot_us[k], k))
            ok = false;
    if (ok && direction_cdeg != VFH_HOVER && !(0 <= direction_cdeg && direction_cdeg < 36000))
        ok = false;
    if (!ok) {
        uint16_t thr = cals[0].centre_us;
        if (plausible(pilot_us[0], 0))
            thr = clamp_pwm_us(pilot_us[0], cals[0]);
        neutral(thr);
        return mode = MODE_FAILSAFE;
    }
    lean_roll_cdeg = lean_pitch_cdeg = 0;
    slow_q8 = 256;
    if (direction_cdeg == VFH_HOVER) {
        neutral(clamp_pwm_us(pilot_us[0], cals[0]));
        if (params::STRATEGY_HOVER_YAW == params::STRATEGY_HOVER_YAW_PILOT)
            out_us[3] = clamp_pwm_us(pilot_us[3], cals[3]);
        lean(vfh, yaw_cdeg);
        const int32_t base = pilot_roll_cdeg(pilot_us);
        if (lean_roll_cdeg || base)
            out_us[1] = angle_cdeg_to_pwm_us(base + lean_roll_cdeg, cals[1]);
        if (lean_pitch_cdeg)
            out_us[2] = angle_cdeg_to_pwm_us(FWD_SIGN * lean_pitch_cdeg, cals[2]);
        return mode = MODE_HOVER;
    }
    const bool clear = params::STRATEGY_CLEAR_WHEN == params::STRATEGY_CLEAR_WHEN_TARGET_FREE ? !vfh.blocked : !vfh.steer;
    if (clear) {
        for (uint8_t k = 0; k < 4; k++)
            out_us[k] = clamp_pwm_us(pilot_us[k], cals[k]);
        const int32_t sl = slow(vfh, 16384);
        if (params::STRATEGY_LEAN_IN_PASSTHROUGH)
            lean(vfh, yaw_cdeg);
        if (sl < 256 || lean_pitch_cdeg) {
            int32_t fwd = FWD_SIGN * pwm_to_angle_cdeg(out_us[2], cals[2]);
            if (fwd > 0)
                fwd = mul_q(fwd, sl, 8);
            out_us[2] = angle_cdeg_to_pwm_us(FWD_SIGN * (fwd + lean_pitch_cdeg), cals[2]);
        }
        if (lean_roll_cdeg)
            out_us[1] = angle_cdeg_to_pwm_us(pwm_to_angle_cdeg(out_us[1], cals[1]) + lean_roll_cdeg, cals[1]);
        return mode = MODE_PASSTHROUGH;
    }
    const int32_t e = wrap_signed_cdeg(direction_cdeg - yaw_cdeg);
    int32_t roll = scale(e, params::STRATEGY_ROLL_GAIN_PCT, params::STRATEGY_MAX_ROLL_DEG * 100);
    const int32_t yaw = scale(e, params::STRATEGY_YAW_GAIN_PCT, params::STRATEGY_MAX_YAW_DEG * 100);
    error_cdeg = e;
    roll_cdeg = roll;
    yaw_stick_cdeg = yaw;
    out_us[0] = clamp_pwm_us(pilot_us[0], cals[0]);
    out_us[3] = angle_cdeg_to_pwm_us(yaw, cals[3]);   // eq. 4.7
    uint16_t p_us = clamp_pwm_us(pilot_us[2], cals[2]);
    const int32_t c = cos_q14(e);
    const int32_t sl = slow(vfh, c > 0 ? c : 0);
    lean(vfh, yaw_cdeg);
    if (sl < 256 || lean_roll_cdeg || lean_pitch_cdeg) {
        int32_t fwd = FWD_SIGN * pwm_to_angle_cdeg(p_us, cals[2]);
        if (fwd > 0)
            fwd = mul_q(fwd, sl, 8);
        p_us = angle_cdeg_to_pwm_us(FWD_SIGN * (fwd + lean_pitch_cdeg), cals[2]);
        roll += lean_roll_cdeg;
    }
    roll += pilot_roll_cdeg(pilot_us);
    out_us[1] = angle_cdeg_to_pwm_us(roll, cals[1]);   // eq. 4.7
    out_us[2] = p_us;
    return mode = MODE_STEER;
}
