#include "imu.h"
#include "platform.h"

// datasheet sensitivities (shared_algos.imu.GYRO_LSB_PER_DPS / ACCEL_LSB_PER_G), in flash
static const float GYRO_LSB_PER_DPS[4] PROGMEM = { 131.0f, 65.5f, 32.8f, 16.4f };
static const float ACCEL_LSB_PER_G[4] PROGMEM = { 16384.0f, 8192.0f, 4096.0f, 2048.0f };
static const float DEG_TO_RAD_F = 3.14159265358979323846f / 180.0f;
static const float MAG_UT_PER_LSB = 0.15f;
static const int16_t MAG_MAX_COUNT = 32760;

void ImuScaler::set_codes(uint8_t gyro_fs_code, uint8_t accel_fs_code)
{
    gyro_rad_s_per_lsb = DEG_TO_RAD_F / pgm_read_float(&GYRO_LSB_PER_DPS[gyro_fs_code & 3]);
    accel_g_per_lsb = 1.0f / pgm_read_float(&ACCEL_LSB_PER_G[accel_fs_code & 3]);
    flags = 0;
}

static bool at_limit(int16_t v) { return v == 32767 || v == -32768; }

uint8_t ImuScaler::convert(const int16_t *raw9, float *out9)
{
    // wire values are int16: always valid (the Python FLAG_RAW_INVALID cannot arise here)
    uint8_t f = 0;
    const float g = gyro_rad_s_per_lsb;
    out9[0] = raw9[0] * g;
    out9[1] = -raw9[1] * g;
    out9[2] = -raw9[2] * g;
    if (at_limit(raw9[0]) || at_limit(raw9[1]) || at_limit(raw9[2]))
        f |= FLAG_GYRO_SATURATED;
    const float a = accel_g_per_lsb;
    out9[3] = raw9[3] * a;
    out9[4] = -raw9[4] * a;
    out9[5] = -raw9[5] * a;
    if (at_limit(raw9[3]) || at_limit(raw9[4]) || at_limit(raw9[5]))
        f |= FLAG_ACCEL_SATURATED;
    const int16_t mx = raw9[6], my = raw9[7], mz = raw9[8];
    out9[6] = my * MAG_UT_PER_LSB;
    out9[7] = -mx * MAG_UT_PER_LSB;
    out9[8] = mz * MAG_UT_PER_LSB;
    if (mx > MAG_MAX_COUNT || mx < -MAG_MAX_COUNT || my > MAG_MAX_COUNT || my < -MAG_MAX_COUNT ||
        mz > MAG_MAX_COUNT || mz < -MAG_MAX_COUNT)
        f |= FLAG_MAG_OVERFLOW;
    flags = f;
    return f;
}
