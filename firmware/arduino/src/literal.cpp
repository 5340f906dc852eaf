// See literal.h. Line for line shared_algos/literal.py (and the local_grid.py geometry it calls).
#include "literal.h"
#include <math.h>
#include <string.h>
#include "trig.h"
#include "params_gen.h"

using namespace tables;

static const float PI_F = 3.14159265358979323846f;
static const float AREA_EPS_CM2 = 1e-6f;

static float radians(float deg) { return deg * (PI_F / 180.0f); }
static float degrees(float rad) { return rad * (180.0f / PI_F); }

#if TABLES_VFH_ENLARGE
// shared_algos.vfh.snap_floor: floor(x), a value within 1e-4 of an integer counting as it
static int16_t snap_floor(float x)
{
    const float r = floorf(x + 0.5f);
    return (int16_t)(fabsf(x - r) < 1e-4f ? r : floorf(x));
}
#endif

// Keep the part of a convex polygon where ax*y - ay*x >= 0.
static uint8_t clip(const float *px, const float *py, uint8_t n, float ax, float ay, float *ox, float *oy)
{
    uint8_t m = 0;
    for (uint8_t k = 0; k < n; k++) {
        const float x0 = px[k], y0 = py[k];
        const float x1 = px[(k + 1) % n], y1 = py[(k + 1) % n];
        const float dp = ax * y0 - ay * x0;
        const float dq = ax * y1 - ay * x1;
        if (dp >= 0) {
            ox[m] = x0;
            oy[m] = y0;
            m++;
        }
        if ((dp >= 0) != (dq >= 0)) {
            const float t = dp / (dp - dq);
            ox[m] = x0 + t * (x1 - x0);
            oy[m] = y0 + t * (y1 - y0);
            m++;
        }
    }
    return m;
}

uint8_t beam_cell_polygon(int32_t bearing_cdeg, int32_t beam_cdeg, float x0, float x1, float y0, float y1,
                          float *px, float *py)
{
    const float lo = radians((bearing_cdeg - beam_cdeg / 2.0f) / 100.0f);
    const float hi = radians((bearing_cdeg + beam_cdeg / 2.0f) / 100.0f);
    const float sx[4] = { x0, x1, x1, x0 };
    const float sy[4] = { y0, y0, y1, y1 };
    float tx[8], ty[8];
    uint8_t n = clip(sx, sy, 4, cosf(lo), sinf(lo), tx, ty);
    if (n)
        n = clip(tx, ty, n, -cosf(hi), -sinf(hi), px, py);
    return n;
}

float polygon_area(const float *px, const float *py, uint8_t n)
{
    float s = 0.0f;
    for (uint8_t k = 0; k < n; k++) {
        const uint8_t j = (uint8_t)((k + 1) % n);
        s += px[k] * py[j] - px[j] * py[k];
    }
    return fabsf(s) * 0.5f;
}

static float seg_dist(float px, float py, float qx, float qy)
{
    const float dx = qx - px, dy = qy - py;
    const float l2 = dx * dx + dy * dy;
    float t = 0.0f;
    if (l2 > 0) {
        t = -(px * dx + py * dy) / l2;
        if (t < 0)
            t = 0.0f;
        else if (t > 1)
            t = 1.0f;
    }
    const float x = px + t * dx, y = py + t * dy;
    return sqrtf(x * x + y * y);
}

void polygon_range_cm(const float *px, const float *py, uint8_t n, float &rmin, float &rmax)
{
    rmax = 0.0f;
    rmin = 1e30f;
    for (uint8_t k = 0; k < n; k++) {
        const uint8_t j = (uint8_t)((k + 1) % n);
        float d = sqrtf(px[k] * px[k] + py[k] * py[k]);
        if (d > rmax)
            rmax = d;
        d = seg_dist(px[k], py[k], px[j], py[j]);
        if (d < rmin)
            rmin = d;
    }
}

uint16_t LiteralLocalGrid::update(const uint16_t *ranges_cm)
{
    memset(occ, 0, sizeof(occ));
    memset(seen, 0, sizeof(seen));
    const float cell = (float)LOCAL_CELL_CM;
    const int8_t half = COLS / 2;
    const uint16_t step = params::LOCAL_GRID_ARC_STEP_CDEG;
    uint16_t fl = 0;
    uint8_t counts[SIZE];
    for (uint8_t i = 0; i < SONAR_COUNT; i++) {
        const uint16_t r = ranges_cm[i];
        const uint16_t min_cm = pgm_read_word(&SONAR_MIN_CM[i]);
        const uint16_t max_cm = pgm_read_word(&SONAR_MAX_CM[i]);
        if (r == RANGE_INVALID || (r != RANGE_NO_ECHO && (r < min_cm || r > max_cm))) {
            fl |= (uint16_t)1 << i;
            continue;
        }
        const float limit = r == RANGE_NO_ECHO ? (float)max_cm + 1.0f : (float)r;
        const int32_t bearing = (int16_t)pgm_read_word(&SONAR_BEARING_CDEG[i]);
        const int32_t beam = pgm_read_word(&SONAR_BEAM_CDEG[i]);
        // free: every cell whose part of the beam lies strictly nearer than the echo
        for (uint8_t row = 0; row < ROWS; row++) {
            for (uint8_t col = 0; col < COLS; col++) {
                float px[8], py[8];
                const uint8_t n = beam_cell_polygon(bearing, beam, row * cell, (row + 1) * cell,
                                                    (col - half) * cell, (col - half + 1) * cell, px, py);
                if (n < 3 || polygon_area(px, py, n) < AREA_EPS_CM2)
                    continue;
                float rmin, rmax;
                polygon_range_cm(px, py, n, rmin, rmax);
                if (rmin < max_cm && rmax < limit)
                    seen[row * COLS + col] = 1;
            }
        }
        if (r == RANGE_NO_ECHO)
            continue;
        // the echo arc, eq. 3.24
        uint16_t ns = beam / step;
        if (ns < 1)
            ns = 1;
        memset(counts, 0, sizeof(counts));
        const float lo = bearing - beam / 2.0f;
        for (uint16_t k = 0; k < ns; k++) {
            const float th = radians((lo + (k + 0.5f) * beam / ns) / 100.0f);
            const float x = r * cosf(th) / cell;
            const float y = r * sinf(th) / cell + half;
            if (x < 0 || y < 0 || x >= ROWS || y >= COLS)
                continue;
            counts[(uint8_t)x * COLS + (uint8_t)y]++;
        }
        for (uint8_t idx = 0; idx < SIZE; idx++) {
            if (!counts[idx])
                continue;
            const uint8_t share = (uint8_t)(counts[idx] * 255.0f / ns + 0.5f);
            seen[idx] = 1;
            if (share > occ[idx])
                occ[idx] = share;
        }
    }
    flags = fl;
    return fl;
}

uint16_t LiteralGlobalGrid::update(const LocalGrid &local, int32_t x_cm, int32_t y_cm, int32_t yaw_cdeg)
{
    const int32_t yaw = wrap_cdeg(yaw_cdeg);
    recentre(x_cm, y_cm);
    const float cell = (float)GLOBAL_CELL_CM;
    const float psi = radians(yaw / 100.0f);
    const float cs = cosf(psi), sn = sinf(psi);
    const uint8_t rows = LocalGrid::ROWS, cols = LocalGrid::COLS;
    const float vn = x_cm / cell - origin_n;
    const float ve = y_cm / cell - origin_e;
    float rmin = 1e30f, rmax = -1e30f, cmin = 1e30f, cmax = -1e30f;
    for (uint8_t a = 0; a < 2; a++) {
        for (uint8_t b = 0; b < 2; b++) {
            const float f = a ? (float)rows : 0.0f;
            const float lat = b ? cols / 2.0f : -cols / 2.0f;
            const float rr = vn + f * cs - lat * sn;
            const float cc = ve + f * sn + lat * cs;
            if (rr < rmin) rmin = rr;
            if (rr > rmax) rmax = rr;
            if (cc < cmin) cmin = cc;
            if (cc > cmax) cmax = cc;
        }
    }
    int16_t rlo = (int16_t)floorf(rmin) - 1, rhi = (int16_t)floorf(rmax) + 1;
    int16_t clo = (int16_t)floorf(cmin) - 1, chi = (int16_t)floorf(cmax) + 1;
    if (rlo < 0) rlo = 0;
    if (clo < 0) clo = 0;
    if (rhi > SIZE - 1) rhi = SIZE - 1;
    if (chi > SIZE - 1) chi = SIZE - 1;
    uint16_t wr = 0;
    for (int16_t r = rlo; r <= rhi; r++) {
        for (int16_t c = clo; c <= chi; c++) {
            const float dn = r + 0.5f - vn;
            const float de = c + 0.5f - ve;
            const float fwd = dn * cs + de * sn;
            const float right = -dn * sn + de * cs;
            const int16_t lr = (int16_t)floorf(fwd);
            const int16_t lc = (int16_t)floorf(right + cols / 2.0f);
            if (lr < 0 || lr >= rows || lc < 0 || lc >= cols)
                continue;
            const uint8_t li = (uint8_t)(lr * cols + lc);
            if (!local.seen[li])
                continue;
            uint8_t &g = cert[r * SIZE + c];
            if (local.occ[li] >= GLOBAL_OCC_HIT_MIN) {
                g = g + GLOBAL_HIT_INCREMENT > GLOBAL_CERT_MAX ? GLOBAL_CERT_MAX : g + GLOBAL_HIT_INCREMENT;
                wr++;
            } else if (local.occ[li] == 0) {
                g = g < GLOBAL_FREE_DECREMENT ? 0 : g - GLOBAL_FREE_DECREMENT;
                wr++;
            }
        }
    }
    written = wr;
    return wr;
}

int32_t LiteralVfh::step(const uint8_t *cert, int32_t target_cdeg, int32_t heading_cdeg)
{
    density = smooth_int;
    const int32_t target = wrap_cdeg(target_cdeg);
    const int32_t heading = wrap_cdeg(heading_cdeg);
    histogram(cert);
    smooth_and_threshold();
    valleys();
    return select(target, heading);
}

void LiteralVfh::histogram(const uint8_t *cert)
{
    const uint8_t n = GLOBAL_SIZE, c0 = GLOBAL_SIZE / 2;
    const float cell = (float)GLOBAL_CELL_CM;
    const float alpha = 360.0f / K;
    const float b = VFH_WEIGHT_B;
    const float d_max = c0 * cell * sqrtf(2.0f);   // eq. 4.2
    const float a = b * d_max;                      // a - b d_max = 0
    for (uint8_t k = 0; k < K; k++)
        hist_f[k] = 0.0f;
    for (uint16_t i = 0; i < (uint16_t)n * n; i++) {
        const int16_t row = i / n;
        const int16_t col = i - row * n;
        const int16_t dn = row - c0, de = col - c0;
        if (dn == 0 && de == 0)
            continue;
        const float c = cert[i];
        float beta = degrees(atan2f((float)de, (float)dn));   // eq. 4.3
        if (beta < 0)
            beta += 360.0f;
        const float d = sqrtf((float)(dn * dn + de * de)) * cell;
        float m = c * c * (a - b * d);                          // eq. 4.1
        if (m < 0)
            m = 0.0f;
#if TABLES_VFH_ENLARGE
        // VFH+ enlargement, asin per cell: the sectors overlapping [beta - g, beta + g]
        const float radius = (float)(params::VFH_VEHICLE_RADIUS_CM + params::VFH_SAFETY_MARGIN_CM);
        const float g = radius < d ? degrees(asinf(radius / d)) : 90.0f;
        const int16_t klo = snap_floor((beta - g) / alpha);   // the tables' edge rule
        int16_t khi = snap_floor((beta + g) / alpha);
        if (khi - klo + 1 > (int16_t)K)
            khi = klo + K - 1;
        for (int16_t k = klo; k <= khi; k++)
            hist_f[(k % (int16_t)K + K) % K] += m;
#else
        int16_t k = (int16_t)(beta / alpha);
        hist_f[k < K ? k : K - 1] += m;                         // eq. 4.4
#endif
    }
}

void LiteralVfh::smooth_and_threshold()
{
    const int8_t L = VFH_SMOOTHING_L;
    for (int8_t k = 0; k < (int8_t)K; k++) {
        float acc = 0.0f;
        for (int8_t j = -L; j <= L; j++)
            acc += hist_f[(k + j + K) % K];
        smooth_f[k] = acc / (2 * L + 1);   // the thesis's mean h'_k
        smooth_int[k] = (int32_t)smooth_f[k];
        int32_t bits;
        memcpy(&bits, &smooth_f[k], 4);    // non-negative floats order like their bit patterns
        smooth[k] = bits;
    }
    const float cell = (float)GLOBAL_CELL_CM;
    const float d_max = (GLOBAL_SIZE / 2) * cell * sqrtf(2.0f);
    const float a = VFH_WEIGHT_B * d_max;
    const float t_hi = (float)GLOBAL_CERT_MAX * GLOBAL_CERT_MAX * (a - VFH_WEIGHT_B * (float)params::VFH_THRESHOLD_DISTANCE_CM) / (2 * L + 1);
    const float t_lo = t_hi * (float)VFH_THRESHOLD_LOW / (float)VFH_THRESHOLD;
    for (uint8_t k = 0; k < K; k++) {
        if (smooth_f[k] >= t_hi)
            blocked_state[k] = 1;
        else if (smooth_f[k] < t_lo)
            blocked_state[k] = 0;
        free_[k] = blocked_state[k] ? 0 : 1;
    }
}
