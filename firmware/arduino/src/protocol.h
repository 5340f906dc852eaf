// Serial protocol codec and streaming decoder: the C++ mirror of shared_algos/protocol.py.
// Message ids, lengths and field layouts come from protocol_gen.h (generated from the Python
// field tables). The Decoder keeps the Python one's buffer discipline and reject counters exactly,
// so the same byte stream gives the same counters on every target.
#pragma once
#include <stdint.h>
#include "protocol_gen.h"

namespace proto {

// CRC-16/CCITT-FALSE of data[0..n), continuing from crc (check value of "123456789" is 0x29B1).
uint16_t crc16(const uint8_t *data, uint16_t n, uint16_t crc = 0xFFFF);
inline uint16_t crc16_byte(uint16_t crc, uint8_t b)
{
    return (uint16_t)((crc << 8) ^ pgm_read_word(&CRC_TABLE[(uint8_t)((crc >> 8) ^ b)]));
}

// Bounded streaming decoder. ``accept_mask``: bit per accepted message type, see accept_bit().
// Live bytes are buf[start, end). Counters wrap like the wire fields they feed.
struct Decoder {
    // board side: two of the largest host->board frame (SENSOR). Never MAX_FRAME: that is GRID's,
    // board->host only and streamed by FrameWriter (1168 bytes with 48 cells a side). The FLIGHT
    // build takes no SENSOR frame (its sensors are at its pins, endpoint.cpp's ACCEPT): two of its
    // largest, FENCE, leave the static SRAM budget 122 bytes
#if defined(AVOID_MODE_FLIGHT)
    static constexpr uint16_t CAPACITY_MAX = 2 * (FENCE_LEN + OVERHEAD);
#else
    static constexpr uint16_t CAPACITY_MAX = 2 * (HOST_TO_BOARD_MAX_PAYLOAD + OVERHEAD);
#endif

    uint8_t buf[CAPACITY_MAX];
    uint16_t capacity;
    uint16_t start, end;
    uint16_t max_len;
    uint32_t frames_ok;
    uint16_t bad_crc, bad_version, unknown_type, bad_length, overflow;
    uint16_t seq_gaps;        // frames missing: numbers skipped and not received since
    uint16_t seq_duplicates;  // frames whose number was received already (or older than the window)
    uint16_t seq_reordered;   // frames that came after a later-numbered one and filled its gap
    uint32_t garbage;
    uint8_t last_error;
    uint16_t last_error_detail;
    int16_t last_seq;   // -1 before the first good frame
    uint16_t seq_seen;  // bit i: number last_seq - i was received (i < SEQ_WINDOW)
    bool tail_kept;     // buf[start] is the last byte (a SYNC1) of the last good frame
    const uint8_t *accept;
    uint8_t accept_count;

    // A good frame from poll(): type, seq and the payload (points into buf; valid until feed()).
    uint8_t msg_type, seq;
    uint16_t length;
    const uint8_t *payload;

    void init(const uint8_t *accept_types, uint8_t n_types, uint16_t buffer_len = 0);
    bool accepts(uint8_t t) const;
    void feed(const uint8_t *data, uint16_t n);
    void feed_byte(uint8_t b) { feed(&b, 1); }
    bool poll();   // true: msg_type/seq/length/payload describe the next good frame
    uint16_t pending() const { return end - start; }

private:
    void count_seq(uint8_t s);
};

// Writes one frame through put(byte), computing the CRC on the way (no frame buffer needed).
struct FrameWriter {
    typedef void (*PutFn)(uint8_t b, void *ctx);
    PutFn put;
    void *ctx;
    uint8_t seq;     // per-sender sequence number, +1 per frame
    uint16_t crc;

    void init(PutFn fn, void *c) { put = fn; ctx = c; seq = 0; crc = 0xFFFF; }
    void begin(uint8_t msg_type, uint16_t length);
    void byte(uint8_t b) { crc = crc16_byte(crc, b); put(b, ctx); }
    void bytes(const uint8_t *p, uint16_t n) { for (uint16_t i = 0; i < n; i++) byte(p[i]); }
    void finish();
    void frame(uint8_t msg_type, const uint8_t *payload, uint16_t length)
    {
        begin(msg_type, length);
        bytes(payload, length);
        finish();
    }
};

}  // namespace proto
