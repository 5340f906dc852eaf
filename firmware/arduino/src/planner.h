// The goal the planner leads to (mirror of shared_algos/planner.py's goal bookkeeping): set from
// the GOAL message (Pipeline::set_goal), reported in GOAL_STATE. The wavefront itself
// (planner.enabled) is not ported: its 24 x 24 field would not fit the 3 KB static SRAM beside
// the grid, and a step must stay within 5 ms; the build refuses a configuration that enables it.
#pragma once
#include <stdint.h>
#include "params_gen.h"
#include "protocol_gen.h"

static_assert(!params::PLANNER_ENABLED,
              "planner.enabled is not ported to the ATmega2560 (docs/avr.md): build with planner.enabled=false");

struct Planner {
    bool has_goal;
    int32_t north_cm, east_cm;   // the goal from home, cm
    uint16_t radius_cm;
    uint8_t status;              // proto::GOAL_*

    void reset() { clear_goal(); north_cm = east_cm = 0; radius_cm = 0; }
    void set_goal(int32_t n_cm, int32_t e_cm, uint16_t r_cm)
    {
        has_goal = true;
        north_cm = n_cm;
        east_cm = e_cm;
        radius_cm = r_cm;
        status = proto::GOAL_ACTIVE;
    }
    void clear_goal() { has_goal = false; status = proto::GOAL_NONE; }
    // the vehicle at (x_cm, y_cm) is within the goal's radius (|dn|, |de| first: no overflow)
    bool arrived(int32_t x_cm, int32_t y_cm) const
    {
        const int32_t r = radius_cm;
        const int32_t dn = north_cm - x_cm, de = east_cm - y_cm;
        if (dn > r || dn < -r || de > r || de < -r)
            return false;
        return dn * dn + de * de <= r * r;
    }
};
