"""PPM decoder from rising-edge timestamps in microseconds (thesis 1.2: receiver -> PPM encoder ->
board).

A PPM frame is N channel intervals (rising edge to rising edge, ``min_pulse_us``..``max_pulse_us``,
1000-2000 us nominal) followed by a sync gap of at least ``sync_gap_us``. ``edge(t_us)`` is called
from the pin IRQ on every rising edge; it does integer work only and allocates nothing (register the
bound method once: ``pin.irq(handler=dec.edge)`` binds it a single time). ``poll(now_us)`` runs in
the main loop and declares the signal lost after ``lost_timeout_us`` without a valid frame.

Decisions:

- Timestamps wrap at ``tick_wrap`` (a power of two; MicroPython ``ticks_us`` wraps at 2**30).
  Intervals are ``(t - t_prev) & (tick_wrap - 1)``. On MicroPython keep ``tick_wrap`` <= 2**30 so
  the mask is a small int (2**32 would make the IRQ allocate).
- The first edge after start, and everything up to the first sync gap, only synchronises.
- An interval shorter than ``glitch_us`` is a noise spike: that edge is ignored entirely (the
  previous edge stays the reference), so the next true edge still measures the right interval.
- An interval outside [min_pulse_us - jitter_us, max_pulse_us + jitter_us] (and not a sync gap)
  makes the frame bad: counted in ``bad_pulse`` and ``frames_bad``, and the decoder waits for the
  next sync gap. Accepted values are stored as measured (jitter included, no filtering).
- Channel count: learned from the first valid frame (min_channels..max_channels). A frame with a
  different count is bad (``bad_count``), because a dropped or split pulse shifts every later
  channel. If ``relearn_frames`` consecutive frames agree on a new count, with no bad frame
  between them, that count is learned (receiver re-bound, different model). The learned count
  outlives a signal loss: a pulse missing from every frame, whose two merged channels pass for a
  sync gap, splits each frame into a fragment below min_channels and a shorter tail; the tail is
  never learned, so a later channel (the avoidance switch) cannot land on the throttle.
- ``channels_us`` (array 'H') always holds the last VALID frame; a bad frame never touches it.
  ``copy_channels(out)`` copies it consistently against a concurrent IRQ (retries if a frame
  landed during the copy).
"""
from array import array

from shared_algos._compat import const
from shared_algos._settings import Settings, param

_WAIT_SYNC = const(-1)

PARAMS = (
    param(name="sync_gap_us", unit="us", default=3000, minimum=2000, maximum=30000,
          section="project (PPM)", disabled_by=None,
          help="An interval at least this long ends a frame (frame sync)."),
    param(name="min_pulse_us", unit="us", default=700, minimum=100, maximum=3000,
          section="project (PPM)", disabled_by=None,
          help="Shortest valid channel interval (rising edge to rising edge)."),
    param(name="max_pulse_us", unit="us", default=2300, minimum=500, maximum=5000,
          section="project (PPM)", disabled_by=None,
          help="Longest valid channel interval."),
    param(name="jitter_us", unit="us", default=10, minimum=0, maximum=200,
          section="project (PPM)", disabled_by=0,
          help="Tolerance added to both pulse limits for edge-timing jitter."),
    param(name="glitch_us", unit="us", default=150, minimum=0, maximum=1000,
          section="project (PPM)", disabled_by=0,
          help="An edge this soon after the previous one is a noise spike and is ignored. 0 disables."),
    param(name="min_channels", unit="channels", default=4, minimum=1, maximum=32,
          section="3.1.2 table 3.2", disabled_by=None,
          help="Fewest channels in a valid frame (throttle, roll, pitch, yaw)."),
    param(name="max_channels", unit="channels", default=16, minimum=1, maximum=32,
          section="project (PPM)", disabled_by=None,
          help="Most channels in a valid frame; sizes the channel buffers."),
    param(name="relearn_frames", unit="frames", default=5, minimum=1, maximum=1000,
          section="project", disabled_by=None,
          help="Consecutive frames with one new channel count needed to adopt that count."),
    param(name="lost_timeout_us", unit="us", default=100000, minimum=5000, maximum=10000000,
          section="project", disabled_by=None,
          help="No valid frame for this long = signal lost."),
    param(name="tick_wrap", unit="us", default=2 ** 30, minimum=2 ** 16, maximum=2 ** 32,
          section="project (MicroPython ticks_us)", disabled_by=None,
          help="Timestamp wrap period, a power of two (2**30 for MicroPython ticks_us)."),
)


class PpmSettings(Settings):
    GROUP = "ppm"
    PARAMS = PARAMS

    def check(self):
        if self.min_pulse_us >= self.max_pulse_us:
            raise ValueError("setting ppm.min_pulse_us=%d must be below ppm.max_pulse_us=%d"
                             % (self.min_pulse_us, self.max_pulse_us))
        if self.max_pulse_us + self.jitter_us >= self.sync_gap_us:
            raise ValueError("setting ppm.sync_gap_us=%d must exceed ppm.max_pulse_us + ppm.jitter_us=%d"
                             % (self.sync_gap_us, self.max_pulse_us + self.jitter_us))
        if self.glitch_us >= self.min_pulse_us - self.jitter_us:
            raise ValueError("setting ppm.glitch_us=%d must be below ppm.min_pulse_us - ppm.jitter_us=%d"
                             % (self.glitch_us, self.min_pulse_us - self.jitter_us))
        if self.min_channels > self.max_channels:
            raise ValueError("setting ppm.min_channels=%d must not exceed ppm.max_channels=%d"
                             % (self.min_channels, self.max_channels))
        w = self.tick_wrap
        if w & (w - 1):
            raise ValueError("setting ppm.tick_wrap=%d must be a power of two (masked subtraction)" % w)
        if self.lost_timeout_us <= self.sync_gap_us or self.lost_timeout_us >= w // 2:
            raise ValueError("setting ppm.lost_timeout_us=%d must lie between ppm.sync_gap_us and "
                             "half of ppm.tick_wrap" % self.lost_timeout_us)


class PpmDecoder:
    """Edge-timestamp PPM decoder. See the module docstring for the rules."""

    def __init__(self, settings=None):
        s = settings if settings is not None else PpmSettings()
        if not isinstance(s, PpmSettings):
            raise ValueError("PpmDecoder settings must be a PpmSettings, got %r" % (s,))
        self.settings = s
        # derived once, read by the IRQ
        self._mask = s.tick_wrap - 1
        self._sync_us = s.sync_gap_us
        self._lo_us = s.min_pulse_us - s.jitter_us
        self._hi_us = s.max_pulse_us + s.jitter_us
        self._glitch_us = s.glitch_us
        self._min_ch = s.min_channels
        self._max_ch = s.max_channels
        self._relearn = s.relearn_frames
        self._lost_us = s.lost_timeout_us
        self._half_wrap = s.tick_wrap // 2
        self._buf = array("H", [0] * s.max_channels)   # frame being collected
        self.channels_us = array("H", [0] * s.max_channels)  # last valid frame
        self.reset()

    def reset(self):
        for i in range(len(self.channels_us)):
            self.channels_us[i] = 0
            self._buf[i] = 0
        self.channel_count = 0
        self.frames_ok = 0
        self.frames_bad = 0
        self.bad_pulse = 0
        self.bad_count = 0
        self.glitches = 0
        self.signal_lost = True
        self._have_last = False
        self._last_t = 0
        self._idx = _WAIT_SYNC
        self._learned = 0        # learned channel count, 0 = accept any
        self._cand = 0           # candidate new count and how many frames in a row had it
        self._cand_n = 0
        self._last_ok_t = 0

    def edge(self, t_us):
        """Rising edge at ``t_us`` (IRQ context: integers only, no allocation)."""
        if not self._have_last:
            self._have_last = True
            self._last_t = t_us
            return
        d = (t_us - self._last_t) & self._mask
        if d < self._glitch_us:
            self.glitches += 1
            return  # spike: keep the previous edge as the reference
        self._last_t = t_us
        idx = self._idx
        if d >= self._sync_us:
            if idx >= 0:
                self._end_frame(idx, t_us)
            self._idx = 0
            return
        if idx < 0:
            return  # waiting for the first sync gap
        if d < self._lo_us or d > self._hi_us:
            self.bad_pulse += 1
            self.frames_bad += 1
            self._cand_n = 0
            self._idx = _WAIT_SYNC
            return
        if idx >= self._max_ch:
            self.bad_count += 1
            self.frames_bad += 1
            self._cand_n = 0
            self._idx = _WAIT_SYNC
            return
        self._buf[idx] = d
        self._idx = idx + 1

    def _end_frame(self, n, t_us):
        if n < self._min_ch:
            self.bad_count += 1
            self.frames_bad += 1
            self._cand_n = 0          # a bad frame breaks a run of agreeing new counts
            return
        learned = self._learned
        if learned and n != learned:
            if n == self._cand:
                self._cand_n += 1
            else:
                self._cand = n
                self._cand_n = 1
            if self._cand_n < self._relearn:
                self.bad_count += 1
                self.frames_bad += 1
                return
        self._learned = n
        self._cand = 0
        self._cand_n = 0
        buf = self._buf
        out = self.channels_us
        for i in range(n):
            out[i] = buf[i]
        for i in range(n, self._max_ch):
            out[i] = 0
        self.channel_count = n
        self._last_ok_t = t_us
        self.signal_lost = False
        self.frames_ok += 1   # last: a reader seeing frames_ok change knows the copy is complete

    def poll(self, now_us):
        """Main-loop check; returns True (and sets signal_lost) when no valid frame arrived within
        lost_timeout_us. After a loss the decoder resyncs; the learned channel count stays."""
        if self.signal_lost:
            return True
        age = (now_us - self._last_ok_t) & self._mask
        # an age over half the wrap is a frame stamped after now_us was read (IRQ race): fresh
        if self._lost_us < age < self._half_wrap:
            self.signal_lost = True
            self._idx = _WAIT_SYNC
            self._have_last = False  # the old reference edge is stale (and may have wrapped)
        return self.signal_lost

    def copy_channels(self, out):
        """Copy the last valid frame into ``out`` (len >= channel_count); returns the count.
        Retries if the IRQ completed a frame during the copy."""
        for _ in range(4):
            seq = self.frames_ok
            n = self.channel_count
            src = self.channels_us
            for i in range(n):
                out[i] = src[i]
            if seq == self.frames_ok:
                return n
        return n
