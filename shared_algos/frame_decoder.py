"""The streaming frame decoder of the serial protocol, loaded on first use by
shared_algos.protocol's ``Decoder``, ``decode_all`` and ``use_frame_crc16``, which pass the
protocol module in as ``spec`` (its tables, constants and the frame CRC in force): a board that
only sends frames (FLIGHT) keeps this code out of its heap, and this module imports nothing of
the protocol's. See protocol's module notes: bounded buffer, resynchronisation, per-reason
reject counters, sequence accounting.
"""


class Decoder:
    """Streaming frame decoder with a bounded buffer and per-reason reject counters.

    ``accept``: message types this side accepts (others count as unknown_type); default all.
    ``buffer_len``: bytes held at most (default two of the largest accepted frame). The buffer is
    one fixed bytearray; live bytes are ``buf[start:end]`` (MicroPython has no slice deletion).
    """

    def __init__(self, spec, accept=None, buffer_len=0):
        P = spec
        self._p = spec
        if accept is None:
            accept = tuple(P.MESSAGES.keys())
        self.accept = accept
        self.max_len = max([P.PAYLOAD_LEN[t] for t in accept])
        if buffer_len <= 0:
            buffer_len = 2 * (self.max_len + P.OVERHEAD)
        if buffer_len < self.max_len + P.OVERHEAD:
            raise ValueError("decoder buffer_len=%d cannot hold one frame of %d bytes"
                             % (buffer_len, self.max_len + P.OVERHEAD))
        self.capacity = buffer_len
        self.buf = bytearray(buffer_len)
        self.start = 0
        self.end = 0
        self.frames_ok = 0
        self.bad_crc = 0
        self.bad_version = 0
        self.unknown_type = 0
        self.bad_length = 0
        self.overflow = 0
        self.garbage = 0
        self.seq_gaps = 0          # frames missing: numbers skipped and not received since
        self.seq_duplicates = 0    # frames whose number was received already (or older than the window)
        self.seq_reordered = 0     # frames that came after a later-numbered one and filled its gap
        self.last_error = 0        # ERR_* of the most recent rejection (the caller may clear it)
        self.last_error_detail = 0
        self._last_seq = -1
        self._seq_seen = 0         # bit i: number _last_seq - i was received (i < SEQ_WINDOW)
        self._tail_kept = False    # buf[start] is the last byte (a SYNC1) of the last good frame

    def __getstate__(self):
        # a host may pickle a decoder (multiprocessing): the protocol module is looked up again
        state = dict(self.__dict__)
        del state["_p"]
        return state

    def __setstate__(self, state):
        import sys
        self.__dict__.update(state)
        self._p = sys.modules["shared_algos.protocol"]

    def counters(self):
        return {"frames_ok": self.frames_ok, "bad_crc": self.bad_crc,
                "bad_version": self.bad_version, "unknown_type": self.unknown_type,
                "bad_length": self.bad_length, "overflow": self.overflow,
                "garbage": self.garbage, "seq_gaps": self.seq_gaps,
                "seq_duplicates": self.seq_duplicates, "seq_reordered": self.seq_reordered}

    def rejected(self):
        """Frames rejected, all reasons (bytes of garbage and overflow not included)."""
        return self.bad_crc + self.bad_version + self.unknown_type + self.bad_length

    def pending(self):
        return self.end - self.start

    def feed(self, data):
        """Append received bytes. If the buffer would overflow, the oldest bytes are dropped
        (counted in ``overflow``); call ``poll`` after each chunk to avoid that."""
        P = self._p
        n = len(data)
        if n == 0:
            return
        cap = self.capacity
        if n >= cap:
            # keep only the newest bytes
            drop = (self.end - self.start) + (n - cap)
            self.overflow += drop
            self._error(P.ERR_OVERFLOW, drop & 0xFFFF)
            self._tail_kept = False
            self.buf[0:cap] = data[n - cap:n]
            self.start = 0
            self.end = cap
            return
        if self.end + n > cap:
            live = self.end - self.start
            if live + n > cap:
                drop = live + n - cap
                self.overflow += drop
                self._error(P.ERR_OVERFLOW, drop & 0xFFFF)
                self._tail_kept = False
                self.start += drop
                live -= drop
            if live:
                self.buf[0:live] = self.buf[self.start:self.end]
            self.start = 0
            self.end = live
        self.buf[self.end:self.end + n] = data
        self.end += n

    def _error(self, code, detail):
        self.last_error = code
        self.last_error_detail = detail

    def poll(self):
        """Return the next good frame as (msg_type, seq, payload bytes), or None."""
        P = self._p
        buf = self.buf
        while True:
            s = self.start
            e = self.end
            n = e - s
            if n < 2:
                if n == 1 and buf[s] != P.SYNC1:
                    self.garbage += 1
                    self.start = self.end = 0
                elif n == 0:
                    self.start = self.end = 0
                return None
            if buf[s] != P.SYNC1 or buf[s + 1] != P.SYNC2:
                if self._tail_kept:
                    # the last frame's final SYNC1 starts no frame: it was no garbage
                    self._tail_kept = False
                    self.start = s + 1
                    continue
                i = buf.find(b"\xa5\x5a", s + 1, e)
                if i < 0:
                    # keep a trailing SYNC1: its SYNC2 may still be on the way
                    keep = 1 if buf[e - 1] == P.SYNC1 else 0
                    self.garbage += n - keep
                    self.start = e - keep
                    return None
                self.garbage += i - s
                self.start = i
                continue
            self._tail_kept = False
            if n < P.HEADER_LEN:
                return None
            version = buf[s + 2]
            msg_type = buf[s + 3]
            length = buf[s + 4] | (buf[s + 5] << 8)
            if version != P.PROTOCOL_VERSION:
                self.bad_version += 1
                self._error(P.ERR_BAD_VERSION, version)
                self.start = s + 1
                continue
            if msg_type not in P.MESSAGES or msg_type not in self.accept:
                self.unknown_type += 1
                self._error(P.ERR_UNKNOWN_TYPE, msg_type)
                self.start = s + 1
                continue
            if length != P.PAYLOAD_LEN[msg_type]:
                self.bad_length += 1
                self._error(P.ERR_BAD_LENGTH, msg_type)
                self.start = s + 1
                continue
            total = P.HEADER_LEN + length + P.CRC_LEN
            if n < total:
                return None
            p = s + P.HEADER_LEN
            got = buf[p + length] | (buf[p + length + 1] << 8)
            if P._frame_crc16(buf, s + 2, p + length) != got:
                self.bad_crc += 1
                self._error(P.ERR_BAD_CRC, msg_type)
                self.start = s + 1
                continue
            seq = buf[s + 6]
            payload = bytes(buf[p:p + length])
            self.start = s + total
            if buf[s + total - 1] == P.SYNC1:
                self._tail_kept = True   # maybe the next frame's SYNC1 (see the module notes)
                self.start -= 1
            self._count_seq(seq)
            self.frames_ok += 1
            return (msg_type, seq, payload)

    def _count_seq(self, seq):
        """Sequence accounting of one good frame. Ahead of the last number by 1..127: the numbers
        skipped count as missing. Behind it by 1..SEQ_WINDOW-1 and not received yet: a late
        (reordered) frame, no longer missing. The same number, one received already or one before
        the first frame: a duplicate. Farther behind (a sender that restarted, or a last number
        that came from a corrupt frame the CRC passed): counted as a duplicate, and the count
        starts again from it."""
        P = self._p
        last = self._last_seq
        if last < 0:
            self._last_seq = seq
            self._seq_seen = P.SEQ_WINDOW_MASK   # nothing before the first frame is missing
            return
        ahead = (seq - last) & 0xFF
        if 0 < ahead < 128:
            self.seq_gaps += ahead - 1
            if ahead < P.SEQ_WINDOW:
                self._seq_seen = ((self._seq_seen << ahead) | 1) & P.SEQ_WINDOW_MASK
            else:
                self._seq_seen = 1
            self._last_seq = seq
            return
        back = (last - seq) & 0xFF   # 0 (the same number) .. 128
        if back >= P.SEQ_WINDOW:
            self.seq_duplicates += 1
            self._last_seq = seq
            self._seq_seen = P.SEQ_WINDOW_MASK
            return
        bit = 1 << back
        if self._seq_seen & bit:
            self.seq_duplicates += 1
        else:
            self._seq_seen |= bit
            self.seq_gaps -= 1
            self.seq_reordered += 1

    def poll_message(self):
        """Next good frame decoded into a Message, or None."""
        P = self._p
        f = self.poll()
        if f is None:
            return None
        m = P.unpack_payload(f[0], f[2])
        m.seq = f[1]
        return m


def decode_all(spec, data, accept=None):
    """Decode every good frame in ``data`` (a convenience for tests and tools): list of Messages."""
    P = spec
    d = Decoder(spec, accept, buffer_len=max(len(data), P.MAX_FRAME) + P.MAX_FRAME)
    d.feed(data)
    out = []
    while True:
        m = d.poll_message()
        if m is None:
            return out
        out.append(m)


def checked_crc16(spec, fn):
    """``fn`` (or protocol.crc16 for None) once it agrees with protocol.crc16 on whole and partial
    buffers; ValueError otherwise."""
    crc16 = spec.crc16
    if fn is None:
        fn = crc16
    for data in (b"", b"123456789", bytes(range(256))):
        buf = bytearray(data)
        n = len(buf)
        if fn(buf) != crc16(buf) or fn(buf, n // 3, n - n // 4) != crc16(buf, n // 3, n - n // 4):
            raise ValueError("frame CRC %r disagrees with protocol.crc16" % (fn,))
    return fn
