#include "nmea.h"
#include <stdlib.h>
#include <string.h>
#include "protocol_gen.h"

using namespace proto;

void Nmea::reset()
{
    len = 0;
    lat_e7 = lon_e7 = 0;
    fix = GPS_NO_FIX;
    sats = seq = 0;
    rmc_valid = false;
    speed_cm_s = course_cdeg = 0;
}

static int32_t parse_coord_e7(const char *s, uint8_t deg_digits, char hemi)
{
    // ddmm.mmmmm (lat) / dddmm.mmmmm (lon) -> 1e-7 deg, integers only
    int32_t deg = 0;
    for (uint8_t i = 0; i < deg_digits; i++) {
        if (s[i] < '0' || s[i] > '9')
            return 0;
        deg = deg * 10 + (s[i] - '0');
    }
    s += deg_digits;
    int32_t min_e5 = 0;
    uint8_t decimals = 0;
    bool dot = false;
    for (; *s && *s != ','; s++) {
        if (*s == '.') {
            dot = true;
        } else if (*s >= '0' && *s <= '9') {
            if (dot && decimals == 5)
                continue;
            min_e5 = min_e5 * 10 + (*s - '0');
            if (dot)
                decimals++;
        }
    }
    while (decimals++ < 5)
        min_e5 *= 10;
    const int32_t v = deg * 10000000L + (min_e5 * 10) / 6;   // minutes * 1e7 / 60
    return (hemi == 'S' || hemi == 'W') ? -v : v;
}

// the start of field n (0 = the sentence id)
static const char *field(const char *s, uint8_t n)
{
    while (n && *s) {
        if (*s++ == ',')
            n--;
    }
    return s;
}

static inline bool field_end(char c) { return c == ',' || c == '*' || c == 0; }

static inline bool is_digit(char c) { return c >= '0' && c <= '9'; }

bool nmea_decimal_x100(const char *s, int32_t &out)
{
    if (field_end(*s)) {
        out = 0;
        return true;
    }
    const bool neg = *s == '-';
    const char *p = s;
    if (*p == '-' || *p == '+')
        p++;
    int32_t whole = 0;
    uint8_t digits = 0;
    for (; is_digit(*p); p++, digits++)
        if (whole < 10000000L)   // saturates far beyond any NMEA speed or course
            whole = whole * 10 + (*p - '0');
    if (neg)
        whole = -whole;
    int32_t frac = 0;
    if (*p == '.') {
        // "(whole if dot else 0)": no digits before the dot is 0 only without a sign
        if (!digits && p != s)
            return false;
        p++;
        for (uint8_t i = 0; i < 2; i++) {   // two decimals, padded with '0'; the rest ignored
            int8_t d = 0;
            if (!field_end(*p)) {
                if (!is_digit(*p))
                    return false;
                d = (int8_t)(*p - '0');
                p++;
            }
            frac = frac * 10 + d;
        }
        while (!field_end(*p))
            p++;
    } else if (!digits || !field_end(*p)) {
        return false;
    }
    int32_t v = whole * 100 + frac;
    if (neg && whole == 0)
        v = -v;   // "-0.5"
    out = v;
    return true;
}

uint16_t nmea_knots_x100_to_cm_s(int32_t kn_x100)
{
    if (kn_x100 <= 0)
        return 0;   // (0 * 5144 + 5000) // 10000 = 0; NMEA sends no negative speed
    if (kn_x100 > 127400L)
        return 0xFFFF;   // 1274 kn = 65540 cm/s: beyond 16 bits
    return (uint16_t)(((uint32_t)kn_x100 * 5144UL + 5000UL) / 10000UL);
}

void Nmea::gga()
{
    const char *q = field(line, 6);
    const uint8_t quality = (uint8_t)atoi(q);
    sats = (uint8_t)atoi(field(line, 7));
    if (quality == 0) {
        fix = GPS_NO_FIX;
        return;
    }
    lat_e7 = parse_coord_e7(field(line, 2), 2, *field(line, 3));
    lon_e7 = parse_coord_e7(field(line, 4), 3, *field(line, 5));
    fix = GPS_FIX_3D;
    seq++;
}

void Nmea::rmc()
{
    // $xxRMC,hhmmss.ss,A,lat,N,lon,E,speed_kn,course_deg,ddmmyy,magvar,E,mode
    uint8_t commas = 0;
    for (const char *p = line; *p && *p != '*'; p++)
        commas += *p == ',';
    if (commas < 9)
        return;   // fewer than 10 fields
    const char *st = field(line, 2);
    if (st[0] == 'V' && field_end(st[1])) {
        rmc_valid = false;
        return;
    }
    if (st[0] != 'A' || !field_end(st[1]))
        return;
    if (field_end(*field(line, 3)) || field_end(*field(line, 5)))
        return;   // a valid status without a position
    int32_t kn_x100, deg_x100;
    if (!nmea_decimal_x100(field(line, 7), kn_x100) || !nmea_decimal_x100(field(line, 8), deg_x100))
        return;
    // knots -> cm/s: 1 kn = 1852 m / 3600 s = 51.444 cm/s
    speed_cm_s = nmea_knots_x100_to_cm_s(kn_x100);
    int32_t c = deg_x100 % 36000;
    if (c < 0)
        c += 36000;
    course_cdeg = (uint16_t)c;
    rmc_valid = true;
}

void Nmea::end_line()
{
    // checksum: XOR of the characters between '$' and '*'
    const char *star = strchr(line, '*');
    if (line[0] != '$' || !star)
        return;
    uint8_t x = 0;
    for (const char *p = line + 1; p < star; p++)
        x ^= (uint8_t)*p;
    if ((uint8_t)strtoul(star + 1, nullptr, 16) != x)
        return;
    if (strncmp(line + 3, "GGA,", 4) == 0)
        gga();
    else if (strncmp(line + 3, "RMC,", 4) == 0)
        rmc();
}

void Nmea::feed(char c)
{
    if (c == '$')
        len = 0;
    if (c == '\r' || c == '\n') {
        if (len) {
            line[len] = 0;
            end_line();
        }
        len = 0;
    } else if (len < sizeof(line) - 1) {
        line[len++] = c;
    }
}
