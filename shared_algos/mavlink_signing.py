"""MAVLink 2 message signing (mavlink.io "Message Signing"): the sender's state and the receiver's check.

A signed frame has incompat_flags bit 0 set (MAVLINK_IFLAG_SIGNED, covered by the CRC) and 13 more
bytes after the checksum:

    offset from the end   size  field
    -13                   1     link id (the sender's channel, 0..255)
    -12                   6     timestamp, little-endian, 10 us units since 2015-01-01 00:00:00 UTC
    -6                    6     signature: the first 6 bytes of SHA-256(secret_key + the frame up to
                                and including the timestamp)

The secret key is 32 bytes, shared by every system on the link. A receiver accepts a signed frame
only when the signature matches and the timestamp is newer than the last one it accepted from the
same (link id, system id, component id) stream; a stream it has not seen yet must not be more than
one minute (NEW_STREAM_WINDOW_10US) behind its own clock. Signing authenticates the sender and
stops replays; it does not encrypt (docs/mavlink.md).

Dependency-free apart from ``hashlib.sha256`` (CPython; MicroPython's rp2, esp32 and unix/wasm
builds) and MicroPython-safe. ``MavlinkSigning`` is handed to ``mavlink.MavlinkEncoder``;
``SignatureChecker`` is what a receiver (host/mavlink_signing.py hooks it into pymavlink) runs on
each signed frame. Timestamps above 2**30 are big integers on MicroPython: a few heap bytes per frame.
"""
from shared_algos._compat import const

try:
    from hashlib import sha256 as _sha256
except ImportError:   # a MicroPython build without hashlib: MavlinkSigning says so when made
    _sha256 = None  # type: ignore[misc]  # mypy: sha256 is a class, not a variable

from shared_algos.mavlink import IFLAG_SIGNED, SIGNATURE_BLOCK_LEN  # noqa: E402,F401  (the frame's format)
SIGNATURE_LEN = const(6)
TIMESTAMP_LEN = const(6)
KEY_LEN = const(32)
TIMESTAMP_MAX = (1 << 48) - 1
EPOCH_UNIX_S = 1420070400             # 2015-01-01 00:00:00 UTC in Unix seconds
NEW_STREAM_WINDOW_10US = 6000000      # 60 s: how far behind our clock a new stream may start

# SignatureChecker.check verdicts (also indices into its ``counts``)
SIG_OK = const(0)
SIG_UNSIGNED = const(1)
SIG_FORGED = const(2)
SIG_REPLAYED = const(3)
VERDICT_NAMES = ("accepted", "unsigned", "forged", "replayed")


def unix_us_to_timestamp(unix_us):
    """Unix time in microseconds -> the signing timestamp (10 us units since 2015-01-01 UTC), >= 0."""
    t = (unix_us - EPOCH_UNIX_S * 1000000) // 10
    return t if t > 0 else 0


def _check_key(secret_key):
    if _sha256 is None:
        raise ValueError("MAVLink signing needs hashlib.sha256, which this MicroPython build lacks")
    try:
        key = bytes(secret_key)
    except TypeError:
        raise ValueError("MAVLink signing key must be 32 bytes, got %r" % (type(secret_key).__name__,))
    if len(key) != KEY_LEN:
        raise ValueError("MAVLink signing key must be 32 bytes, got %d" % len(key))
    return key


def signature_of(key, frame, end):
    """The 6-byte signature (bytes) of frame[:end] (``end`` = the offset just past the timestamp)."""
    h = _sha256(key)
    h.update(memoryview(frame)[:end])
    return h.digest()[:SIGNATURE_LEN]


def _read48(buf, o):
    return (buf[o] | (buf[o + 1] << 8) | (buf[o + 2] << 16) | (buf[o + 3] << 24)
            | (buf[o + 4] << 32) | (buf[o + 5] << 40))


class MavlinkSigning:
    """The sending side of one link: key, link id and the timestamp of the next frame.

    ``timestamp``: 10 us units since 2015-01-01 UTC (``unix_us_to_timestamp``); each signed frame
    uses it and then adds 1, so no two frames share one. Call ``advance_to(t)`` with the current
    time before sending: the timestamp never goes back. A board without a clock should start from
    the last timestamp it used (or from GPS time): an autopilot rejects a new stream that is more
    than a minute behind its own clock.
    """

    def __init__(self, secret_key, link_id=0, timestamp=0):
        self.key = _check_key(secret_key)
        if isinstance(link_id, bool) or not isinstance(link_id, int) or not 0 <= link_id <= 255:
            raise ValueError("MAVLink signing link id must be 0..255, got %r" % (link_id,))
        if isinstance(timestamp, bool) or not isinstance(timestamp, int) or not 0 <= timestamp <= TIMESTAMP_MAX:
            raise ValueError("MAVLink signing timestamp must be 0..2**48-1, got %r" % (timestamp,))
        self.link_id = link_id
        self.timestamp = timestamp
        self.signed = 0

    def advance_to(self, timestamp):
        """Move the timestamp up to ``timestamp`` (10 us units since 2015); never back."""
        if timestamp > self.timestamp:
            self.timestamp = timestamp if timestamp < TIMESTAMP_MAX else TIMESTAMP_MAX

    def sign(self, buf, n):
        """Append the signature block to the frame buf[:n], whose incompat_flags already has
        IFLAG_SIGNED and whose CRC is written; returns the new length n + 13."""
        buf[n] = self.link_id
        t = self.timestamp
        for i in range(TIMESTAMP_LEN):
            buf[n + 1 + i] = (t >> (8 * i)) & 0xFF
        end = n + 1 + TIMESTAMP_LEN
        buf[end:end + SIGNATURE_LEN] = signature_of(self.key, buf, end)
        if t < TIMESTAMP_MAX:
            self.timestamp = t + 1
        self.signed += 1
        return end + SIGNATURE_LEN


class SignatureChecker:
    """The receiving side: is a (CRC-checked) MAVLink 2 frame signed with our key, and new?

    ``check(frame, now_timestamp)`` returns SIG_OK, SIG_UNSIGNED, SIG_FORGED or SIG_REPLAYED and
    counts it in ``counts`` (indexed by the verdict). The signature is checked before the
    timestamp is believed, so a forged frame cannot move a stream's timestamp (which would lock the
    real sender out). ``now_timestamp``: the receiver's clock in the same units; a stream not seen
    before is a replay if it starts more than NEW_STREAM_WINDOW_10US behind it. ``newest`` is the
    largest timestamp accepted (a sender signing on this link should not go below it).
    """

    def __init__(self, secret_key, new_stream_window_10us=NEW_STREAM_WINDOW_10US):
        self.key = _check_key(secret_key)
        self.window = new_stream_window_10us
        self.last = {}            # (link id, system id, component id) -> last accepted timestamp
        self.counts = [0, 0, 0, 0]
        self.newest = 0

    def check(self, frame, now_timestamp):
        """The verdict for ``frame``; counted, and an accepted timestamp becomes its stream's last."""
        v = self._verdict(frame, now_timestamp)
        self.counts[v] += 1
        return v

    def _verdict(self, frame, now_timestamp):
        n = len(frame)
        if n < 12 + SIGNATURE_BLOCK_LEN or frame[0] != 0xFD or not (frame[2] & IFLAG_SIGNED):
            return SIG_UNSIGNED
        want = signature_of(self.key, frame, n - SIGNATURE_LEN)
        diff = 0
        for i in range(SIGNATURE_LEN):        # no early exit: the time taken tells nothing
            diff |= want[i] ^ frame[n - SIGNATURE_LEN + i]
        if diff:
            return SIG_FORGED
        t = _read48(frame, n - SIGNATURE_LEN - TIMESTAMP_LEN)
        stream = (frame[n - SIGNATURE_BLOCK_LEN], frame[5], frame[6])
        last = self.last.get(stream)
        if last is None:
            if t + self.window < now_timestamp:
                return SIG_REPLAYED
        elif t <= last:
            return SIG_REPLAYED
        self.last[stream] = t
        if t > self.newest:
            self.newest = t
        return SIG_OK

    def rejected(self):
        """Frames refused so far (unsigned + forged + replayed)."""
        c = self.counts
        return c[SIG_UNSIGNED] + c[SIG_FORGED] + c[SIG_REPLAYED]
