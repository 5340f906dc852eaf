#include "ppm.h"

using namespace params;

static const uint32_t MASK = (uint32_t)(PPM_TICK_WRAP - 1);   // micros() wraps at 2^32: any power of two works
static const int8_t WAIT_SYNC = -1;

void PpmDecoder::reset()
{
    for (uint8_t i = 0; i < MAX_CH; i++)
        channels_us[i] = buf[i] = 0;
    channel_count = 0;
    frames_ok = frames_bad = bad_pulse = bad_count = glitches = 0;
    signal_lost = true;
    have_last = false;
    last_t = 0;
    idx = WAIT_SYNC;
    learned = cand = cand_n = 0;
    last_ok_t = 0;
}

void PpmDecoder::edge(uint32_t t_us)
{
    if (!have_last) {
        have_last = true;
        last_t = t_us;
        return;
    }
    const uint32_t d = (t_us - last_t) & MASK;
    if (d < (uint32_t)PPM_GLITCH_US) {
        glitches++;
        return;   // spike: keep the previous edge as the reference
    }
    last_t = t_us;
    if (d >= (uint32_t)PPM_SYNC_GAP_US) {
        if (idx >= 0)
            end_frame((uint8_t)idx, t_us);
        idx = 0;
        return;
    }
    if (idx < 0)
        return;   // waiting for the first sync gap
    if (d < (uint32_t)(PPM_MIN_PULSE_US - PPM_JITTER_US) || d > (uint32_t)(PPM_MAX_PULSE_US + PPM_JITTER_US)) {
        bad_pulse++;
        frames_bad++;
        cand_n = 0;
        idx = WAIT_SYNC;
        return;
    }
    if (idx >= MAX_CH) {
        bad_count++;
        frames_bad++;
        cand_n = 0;
        idx = WAIT_SYNC;
        return;
    }
    buf[idx] = (uint16_t)d;
    idx++;
}

void PpmDecoder::end_frame(uint8_t n, uint32_t t_us)
{
    if (n < PPM_MIN_CHANNELS) {
        bad_count++;
        frames_bad++;
        cand_n = 0;   // a bad frame breaks a run of agreeing new counts
        return;
    }
    if (learned && n != learned) {
        if (n == cand) {
            cand_n++;
        } else {
            cand = n;
            cand_n = 1;
        }
        if (cand_n < PPM_RELEARN_FRAMES) {
            bad_count++;
            frames_bad++;
            return;
        }
    }
    learned = n;
    cand = cand_n = 0;
    for (uint8_t i = 0; i < n; i++)
        channels_us[i] = buf[i];
    for (uint8_t i = n; i < MAX_CH; i++)
        channels_us[i] = 0;
    channel_count = n;
    last_ok_t = t_us;
    signal_lost = false;
    frames_ok++;   // last: a reader seeing frames_ok change knows the copy is complete
}

bool PpmDecoder::poll(uint32_t now_us)
{
    if (signal_lost)
        return true;
    const uint32_t age = (now_us - last_ok_t) & MASK;
    // an age over half the wrap is a frame stamped after now_us was read (IRQ race): fresh
    if ((uint32_t)PPM_LOST_TIMEOUT_US < age && age < (MASK >> 1) + 1) {
        signal_lost = true;   // the learned count stays (ppm.py)
        idx = WAIT_SYNC;
        have_last = false;
    }
    return signal_lost;
}

uint8_t PpmDecoder::copy_channels(uint16_t *out)
{
    uint8_t n = 0;
    for (uint8_t attempt = 0; attempt < 4; attempt++) {
        const uint16_t seq = frames_ok;
        n = channel_count;
        for (uint8_t i = 0; i < n; i++)
            out[i] = channels_us[i];
        if (seq == frames_ok)
            return n;
    }
    return n;
}
