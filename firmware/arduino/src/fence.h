// Geofence (mirror of shared_algos/fence.py): a box around home (north/east cm, the frame of the
// dead-reckoned position), painted into the global grid as certain obstacles after the sonar
// update and before VFH. A cell is outside when its centre lies below *_min_cm + margin_cm or
// above *_max_cm - margin_cm; a side whose line is within one cell of the vehicle (or behind it:
// a breach) is moved out to one cell beyond the vehicle, so the fence never closes in on it.
// Integer only, bit-exact with the Python (floor division spelled out); no heap.
#pragma once
#include <stdint.h>
#include "global_grid.h"

struct Fence {
    static constexpr int32_t POSITION_LIMIT_CM = 16777216L;   // shared_algos.global_grid (2^24)

    uint8_t enabled;               // 0 / 1
    int32_t north_min_cm, north_max_cm, east_min_cm, east_max_cm;
    int32_t margin_cm;
    uint16_t painted;              // cells painted by the last paint()

    void init();                   // the fence.* settings (params_gen.h)
    // Fence.set: false (and the fence in force kept) where the Python raises ValueError
    bool set(uint8_t enabled, int32_t north_min_cm, int32_t north_max_cm, int32_t east_min_cm,
             int32_t east_max_cm, int32_t margin_cm);
    // every cell of the (recentred) grid beyond the fence -> cert_max; returns the count
    uint16_t paint(GlobalGrid &grid, int32_t x_cm, int32_t y_cm);
};
