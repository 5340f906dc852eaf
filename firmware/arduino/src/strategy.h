// Flight strategy and output (thesis 4.2; mirror of shared_algos/strategy.py): VFH decision ->
// four RC channels (throttle, roll, pitch, yaw). Integer only.
#pragma once
#include <stdint.h>
#include "rc.h"
#include "vfh.h"
#include "protocol_gen.h"   // MODE_* (the same numbers as shared_algos.strategy)

struct Strategy {
    RcCalibration cals[4];
    uint16_t out_us[4];
    uint8_t mode;
    int32_t error_cdeg, roll_cdeg, yaw_stick_cdeg;
    int32_t lean_roll_cdeg, lean_pitch_cdeg;   // lean away (strategy.brake_*)
    int32_t slow_q8;                           // forward-stick factor, Q8 (256 = full)
    // ground velocity (NED, cm/s) for the velocity brake; the pipeline sets them every step.
    // |v| <= PIPELINE_MAX_SPEED_CM_S <= 20000 (nav.max_speed_m_s <= 200): 16 bits
    int16_t vn_cm_s, ve_cm_s;
    bool vel_valid;
    // the velocity brake's last decision (reset by every lean-away): the sector braked against
    // (-1: none) and its approach and allowed speeds (0 when none)
    int32_t approach_cm_s, allowed_cm_s;
    int8_t brake_sector;

    void init(const RcCalibration *c);
    uint8_t step(const uint16_t *pilot_us, int32_t yaw_cdeg, const Vfh &vfh, int32_t direction_cdeg);

  private:
    int32_t slow(const Vfh &vfh, int32_t cos_e_q14) const;
    int32_t pilot_roll_cdeg(const uint16_t *pilot_us) const;
    void lean(const Vfh &vfh, int32_t yaw_cdeg);
    int8_t brake_sector_search(const Vfh &vfh, int32_t &best);
    bool plausible(uint16_t pwm_us, uint8_t k) const;
    void neutral(uint16_t throttle_us);
};
