// NMEA 0183 parser for the NEO-6M (FLIGHT: Serial1 at 9600 baud): GGA for the fix and position,
// RMC for the status (A = valid, V = void), speed and course over ground. Integer only, one
// character at a time; portable (the vector runner tests it on the host and in simavr against
// the MicroPython driver, firmware/micropython/drivers/neo6m.py).
//   GGA: checksum checked; quality 0 -> GPS_NO_FIX, else the position in integer 1e-7 deg,
//        GPS_FIX_3D and seq + 1.
//   RMC: status 'A' -> rmc_valid, speed (knots x 100 -> cm/s: (kn_x100 * 5144 + 5000) / 10000,
//        as neo6m.py) and course (deg x 100 -> cdeg, modulo 36000); 'V' -> not rmc_valid; any
//        other status, fewer than 10 fields or a field that does not parse: the sentence is
//        dropped and the last values kept.
#pragma once
#include <stdint.h>

struct Nmea {
    static constexpr uint8_t MAX_LINE = 96;   // NMEA: at most 82 characters

    char line[MAX_LINE];
    uint8_t len;
    int32_t lat_e7, lon_e7;
    uint8_t fix, sats, seq;
    bool rmc_valid;            // the latest RMC said 'A' (false until the first one)
    uint16_t speed_cm_s;       // of the latest valid RMC
    uint16_t course_cdeg;      // of the latest valid RMC, 0..35999

    void reset();
    void feed(char c);

  private:
    void end_line();
    void gga();
    void rmc();
};

// NMEA decimal with two decimals kept (truncated), as neo6m.py's _decimal_x100: "12.345" -> 1234,
// "" -> 0, "7" -> 700, "-0.5" -> -50. The field ends at ',' or NUL. False when it does not parse.
bool nmea_decimal_x100(const char *s, int32_t &out);
// knots x 100 -> cm/s, rounded as neo6m.py ((kn_x100 * 5144 + 5000) // 10000), saturated to 16 bits
uint16_t nmea_knots_x100_to_cm_s(int32_t kn_x100);
