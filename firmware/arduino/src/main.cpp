// Arduino entry point. AVOID_MODE_HIL: the board endpoint on Serial (UART0, 115200 baud), sensor
// data from the host's SENSOR frames. AVOID_MODE_FLIGHT: the same pipeline fed by the drivers
// (board_flight.cpp). Both report stage times in CPU cycles from Timer1 (cycle_clock.h).
#if defined(ARDUINO)
#include <Arduino.h>
#include "endpoint.h"
#include "cycle_clock.h"
#include "stack_paint.h"   // the simulator reads the high-water mark (tools/avr_bench.py)

#if !defined(AVOID_MODE_HIL) && !defined(AVOID_MODE_FLIGHT)
#define AVOID_MODE_HIL 1   // PlatformIO's default env builds the HIL board
#endif

#if defined(AVOID_LITERAL)
static const uint8_t BOARD_KIND = proto::BOARD_AVR_LITERAL;
#else
static const uint8_t BOARD_KIND = proto::BOARD_AVR;
#endif

static BoardEndpoint endpoint;

static void serial_put(uint8_t b, void *ctx)
{
    (void)ctx;
    Serial.write(b);
}

#if defined(AVOID_MODE_HIL)
void setup()
{
    Serial.begin(115200);
    cycle_clock_begin();
    endpoint.init(serial_put, nullptr, BOARD_KIND);
    endpoint.timing_unit = proto::TIMING_CYCLES;
    // The host's simulation runs faster or slower than real time: sonar staleness, GPS intervals and
    // the position tracker's velocity must see the simulated sensor clock, as the in-process board
    // does; only the watchdog (is the host still there?) uses micros().
    endpoint.sensor_clock = true;
}

void loop()
{
    uint8_t chunk[16];
    uint8_t n = 0;
    while (n < sizeof(chunk) && Serial.available() > 0)
        chunk[n++] = (uint8_t)Serial.read();
    const uint32_t now_us = micros();
    if (n)
        endpoint.feed(chunk, n, now_us);
    endpoint.tick(now_us);
}
#endif

#if defined(AVOID_MODE_FLIGHT)
#include "board_flight.h"
#include "board_telem.h"
#include "mavlink_gen.h"

static const uint32_t STEP_PERIOD_US = 50000;   // 20 Hz, the host simulator's control rate
static uint32_t last_step_us;
static proto::SensorMsg sensor;

// Cycle stamps for the simulator (avrsim/flight_harness.c): GPIOR0 marks 200..204 publish the
// address in GPIOR2:GPIOR1 of what a debugger would watch, 210 / 211 bracket each step. Three
// I/O writes per mark, no SRAM; on a real board the registers are simply unused.
enum : uint8_t { PROBE_RANGES = 200, PROBE_FRESH, PROBE_OUT_US, PROBE_MODE, PROBE_FLAGS,
                 MARK_STEP_BEGIN = 210, MARK_STEP_END };

static void probe_publish(uint8_t mark, const void *p)
{
    GPIOR1 = (uint8_t)(uintptr_t)p;
    GPIOR2 = (uint8_t)((uintptr_t)p >> 8);
    GPIOR0 = mark;
}

void setup()
{
    Serial.begin(115200);   // telemetry link: PING/REQUEST answered, SENSOR frames ignored
    cycle_clock_begin();
    endpoint.init(serial_put, nullptr, BOARD_KIND);
    endpoint.timing_unit = proto::TIMING_CYCLES;
    endpoint.sensor_frames = false;
    endpoint.timing_every = 0;
    flight_begin(sensor);
    for (uint8_t i = 0; i < mav::SONARS; i++)
        sensor.range_cm[i] = 0xFFFF;   // RANGE_INVALID: TELEM reports "unknown" until the first step
    telem_begin();
    probe_publish(PROBE_RANGES, sensor.range_cm);
    probe_publish(PROBE_FRESH, &sensor.sonar_fresh);
    probe_publish(PROBE_OUT_US, endpoint.pipeline.out.out_us);
    probe_publish(PROBE_MODE, &endpoint.pipeline.out.mode);
    probe_publish(PROBE_FLAGS, &endpoint.pipeline.out.flags);
    last_step_us = micros();
}

void loop()
{
    const uint32_t now_us = micros();
    flight_poll(now_us);
    uint8_t chunk[16];
    uint8_t n = 0;
    while (n < sizeof(chunk) && Serial.available() > 0)
        chunk[n++] = (uint8_t)Serial.read();
    if (n)
        endpoint.feed(chunk, n, now_us);
    if (now_us - last_step_us >= STEP_PERIOD_US) {
        last_step_us += STEP_PERIOD_US;
        GPIOR0 = MARK_STEP_BEGIN;
        flight_sample(sensor, now_us);
        endpoint.pipeline.step(sensor, now_us);
        flight_output(endpoint.pipeline.out.out_us);
        GPIOR0 = MARK_STEP_END;
    }
    telem_poll(sensor.range_cm, micros());
}
#endif
#endif  // ARDUINO
