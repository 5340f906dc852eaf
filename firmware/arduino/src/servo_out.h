// RC PWM out with Servo.writeMicroseconds. PlatformIO builds pull in the Arduino Servo library
// (platformio.ini lib_deps); the offline Makefile build (Debian's arduino-core-avr ships no
// Servo) uses the same API on hardware PWM: Timer3 (OC3A = D5) and Timer4 (OC4A/B/C = D6/7/8),
// 50 Hz, 0.5 us steps, no interrupt jitter (tests/test_avr_flight.py captures the pulses). Timer0 (millis), Timer1 (cycle clock) are left alone.
#pragma once
#include <Arduino.h>

#if __has_include(<Servo.h>)
#include <Servo.h>
#else
class Servo {
  public:
    uint8_t attach(int pin)
    {
        pin_ = (uint8_t)pin;
        pinMode(pin, OUTPUT);
        if (pin == 5) {
            TCCR3A = _BV(COM3A1) | _BV(WGM31);
            TCCR3B = _BV(WGM33) | _BV(WGM32) | _BV(CS31);   // fast PWM, TOP = ICR3, clk/8
            ICR3 = 40000;                                     // 20 ms
        } else if (pin >= 6 && pin <= 8) {
            // WGM43:0 = 14 (TOP = ICR4): the core's init() left WGM40 set for analogWrite, which
            // with WGM41..43 would be mode 15 (TOP = OCR4A: a 1.5 ms period, no servo pulse)
            TCCR4A = (uint8_t)((TCCR4A & ~_BV(WGM40)) | _BV(WGM41) |
                               (pin == 6 ? _BV(COM4A1) : pin == 7 ? _BV(COM4B1) : _BV(COM4C1)));
            TCCR4B = _BV(WGM43) | _BV(WGM42) | _BV(CS41);
            ICR4 = 40000;
        }
        return 1;
    }
    void writeMicroseconds(int us)
    {
        if (us < 800) us = 800;
        if (us > 2200) us = 2200;
        const uint16_t ticks = (uint16_t)us * 2 - 1;   // fast PWM: high for OCR + 1 ticks of 0.5 us
        switch (pin_) {
        case 5: OCR3A = ticks; break;
        case 6: OCR4A = ticks; break;
        case 7: OCR4B = ticks; break;
        case 8: OCR4C = ticks; break;
        default: break;
        }
    }

  private:
    uint8_t pin_ = 0;
};
#endif
