// FLIGHT-mode drivers: they fill the same SENSOR message the host sends in HIL.
#pragma once
#include "protocol_gen.h"

void flight_begin(proto::SensorMsg &m);            // m: the message flight_sample fills (ranges as collected)
// latest readings since the previous call (sonar_fresh bits, GPS seq, PPM channels...)
void flight_sample(proto::SensorMsg &m, uint32_t now_us);
void flight_poll(uint32_t now_us);                 // call often: sonar schedule, GPS bytes
void flight_output(const uint16_t *out_us);        // four PWM outputs, us
