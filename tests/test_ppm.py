"""shared_algos.ppm: edge-timing sequences with jitter, missing pulses, glitches, a lost signal,
timestamp wrap-around, 8 and 12 channels, channel-count learning."""
import random
from array import array

import pytest
from hypothesis import given, settings, strategies as st

from shared_algos.ppm import PpmDecoder, PpmSettings

WRAP = 2 ** 30
SYNC_US = 9000          # a typical 22.5 ms frame leaves 6-12 ms of sync


def frame_edges(frames, t0=0, sync_us=SYNC_US, wrap=WRAP, jitter=0, rng=None):
    """Rising-edge timestamps for ``frames`` (lists of channel intervals in us). Each frame is
    len(channels) intervals then a sync gap; one extra trailing sync edge closes the last frame.
    ``jitter``: each edge moves by a seeded uniform integer in [-jitter, jitter]."""
    ideal = []
    t = t0
    for ch in frames:
        for v in ch:
            ideal.append(t)
            t += v
        ideal.append(t)
        t += sync_us
    ideal.append(t)   # start of the next frame: ends the last sync gap
    if jitter:
        ideal = [x + rng.randint(-jitter, jitter) for x in ideal]
    return [x % wrap for x in ideal], ideal


def feed(dec, edges):
    for t in edges:
        dec.edge(t)


def intervals_of_last_frame(ideal, n):
    """Channel intervals of the last complete frame, from the unwrapped edge times."""
    e = ideal[-(n + 2):-1]     # the n+1 edges bounding the last frame's n channels
    return [e[i + 1] - e[i] for i in range(n)]


def test_eight_channels_decoded_exactly_after_first_sync():
    ch = [1000, 1100, 1200, 1500, 1800, 2000, 1010, 2007]
    dec = PpmDecoder()
    edges, _ = frame_edges([ch] * 5)
    feed(dec, edges)
    # frame 1 only synchronises (its start was not preceded by a sync gap); frames 2..5 decode
    assert dec.frames_ok == 4 and dec.frames_bad == 0
    assert dec.channel_count == 8
    assert list(dec.channels_us[:8]) == ch
    assert list(dec.channels_us[8:]) == [0] * 8
    assert dec.signal_lost is False


def test_twelve_channels():
    rng = random.Random(12)
    frames = [[rng.randint(1000, 2000) for _ in range(12)] for _ in range(6)]
    dec = PpmDecoder()
    feed(dec, frame_edges(frames)[0])
    assert dec.frames_ok == 5 and dec.channel_count == 12
    assert list(dec.channels_us[:12]) == frames[-1]


def test_jitter_is_tolerated_and_values_are_stored_as_measured():
    rng = random.Random(7)
    s = PpmSettings(jitter_us=10)
    # nominal values at the very limits: jitter pushes intervals up to 20 us past them
    frames = [[700, 2300, 1500, 700, 2300, 1500, 1000, 2000]] * 20
    edges, ideal = frame_edges(frames, jitter=5, rng=rng)
    dec = PpmDecoder(s)
    feed(dec, edges)
    assert dec.frames_ok == 19 and dec.frames_bad == 0
    assert list(dec.channels_us[:8]) == intervals_of_last_frame(ideal, 8)
    assert max(abs(a - b) for a, b in zip(dec.channels_us[:8], frames[-1])) <= 10


def test_pulse_beyond_the_jitter_band_is_a_bad_frame():
    good = [1500] * 8
    bad = [1500] * 3 + [2311] + [1500] * 4        # 2300 + 10 jitter + 1
    dec = PpmDecoder()
    feed(dec, frame_edges([good, good, bad, good])[0])
    assert dec.frames_ok == 2 and dec.frames_bad == 1 and dec.bad_pulse == 1
    assert list(dec.channels_us[:8]) == good


def test_missing_pulse_merging_two_channels_is_a_count_error_and_keeps_last_valid_frame():
    # a dropped edge merges ch3 and ch4 (1000 + 1000 = 2000 us, a plausible value) -> 7 channels
    first = [1100, 1200, 1300, 1400, 1500, 1600, 1700, 1800]
    merged = [1000, 1000, 2000, 1000, 1000, 1000, 1000]
    dec = PpmDecoder()
    feed(dec, frame_edges([first, first, merged, first])[0])
    assert dec.frames_bad == 1 and dec.bad_count == 1
    assert dec.frames_ok == 2
    assert list(dec.channels_us[:8]) == first


def test_missing_pulse_that_looks_like_a_sync_gap():
    # 1500 + 1600 = 3100 us >= sync_gap_us: the frame splits into 2 + 5 channels, both rejected
    ch = [1500, 1500, 1600, 1500, 1500, 1500, 1500, 1500]
    split_at = [1500, 1500 + 1600, 1500, 1500, 1500, 1500, 1500]   # "3100" is seen as sync
    dec = PpmDecoder()
    edges, _ = frame_edges([ch, ch, split_at, ch, ch])
    feed(dec, edges)
    assert dec.bad_count == 2      # a 1-channel fragment (< min_channels) and a 5-channel one
    assert dec.frames_ok == 3
    assert list(dec.channels_us[:8]) == ch


def test_glitch_edge_is_ignored():
    ch = [1000, 1200, 1400, 1600, 1800, 2000, 1500, 1500]
    edges, _ = frame_edges([ch] * 3)
    # a noise spike 40 us after the 3rd edge of frame 2 (indices: frame = 9 edges)
    edges.insert(9 + 3, edges[9 + 2] + 40)
    dec = PpmDecoder()
    feed(dec, edges)
    assert dec.glitches == 1
    assert dec.frames_ok == 2 and dec.frames_bad == 0
    assert list(dec.channels_us[:8]) == ch


def test_too_many_and_too_few_channels():
    dec = PpmDecoder()
    feed(dec, frame_edges([[1500] * 17, [1500] * 17])[0])
    assert dec.frames_ok == 0 and dec.bad_count == 1     # the first frame only synchronises
    dec = PpmDecoder()
    feed(dec, frame_edges([[1500] * 3] * 3)[0])
    assert dec.frames_ok == 0 and dec.bad_count == 2
    assert dec.signal_lost is True


def test_lost_signal_and_recovery_with_a_new_channel_count():
    dec = PpmDecoder(PpmSettings(lost_timeout_us=100000))
    assert dec.poll(0) is True                    # nothing received yet
    edges, ideal = frame_edges([[1500] * 8] * 3, t0=1000)
    feed(dec, edges)
    last_ok = ideal[-1]
    assert dec.poll(last_ok + 100000) is False    # exactly the timeout: still fine
    assert dec.poll(last_ok + 100001) is True
    assert dec.signal_lost is True
    # values are kept (callers decide the failsafe); the learned count outlives the loss: a new
    # one needs relearn_frames (5) agreeing frames (the first frame after the loss only syncs)
    assert list(dec.channels_us[:8]) == [1500] * 8
    edges, ideal = frame_edges([[1200] * 6] * 7, t0=last_ok + 500000)
    feed(dec, edges[:5 * 7 + 1])          # frames 2..5 ended: four agreeing frames
    assert dec.signal_lost is True and dec.channel_count == 8
    feed(dec, edges[5 * 7 + 1:])          # the fifth adopts 6 channels, the sixth follows
    assert dec.signal_lost is False and dec.channel_count == 6
    assert dec.frames_ok == 4
    assert dec.poll(ideal[-1] + 1000) is False
    # a frame stamped just after the main loop read its clock is fresh, not 2**30 us old
    assert dec.poll(ideal[-1] - 10) is False


def test_a_pulse_missing_from_every_frame_is_never_learned_as_a_shorter_frame():
    # edge 3 missing from every frame: 1508 + 1508 us passes for a sync gap, each frame splits
    # into a 2-channel fragment (bad) and the 4-channel tail [1900, 1500, 1500, 1500]; learning
    # the tail would put the avoidance switch on ch1 (the throttle)
    ch = [1100, 1508, 1508, 1508, 1900, 1500, 1500, 1500]
    dec = PpmDecoder(PpmSettings(lost_timeout_us=100000))
    edges, ideal = frame_edges([ch] * 3)
    feed(dec, edges)
    assert dec.channel_count == 8 and dec.frames_ok == 2
    t = ideal[-1] + 1000
    for _k in range(40):                  # 40 frames of 22.5 ms with the missing pulse
        rises = [t, t + 1100, t + 2608, t + 5624, t + 7524, t + 9024, t + 10524, t + 12024]
        for r in rises:
            dec.edge(r)
        dec.poll(rises[-1])
        t += 22500
    assert dec.signal_lost is True and dec.channel_count == 8 and dec.frames_ok == 2
    assert list(dec.channels_us[:8]) == ch


def test_new_channel_count_is_adopted_after_relearn_frames():
    dec = PpmDecoder(PpmSettings(relearn_frames=5))
    edges, _ = frame_edges([[1500] * 8] * 3 + [[1300] * 10] * 6)
    feed(dec, edges)
    # 2 good 8-channel frames, then 10-channel frames: 4 rejected, the 5th and 6th adopted
    assert dec.bad_count == 4
    assert dec.frames_ok == 2 + 2
    assert dec.channel_count == 10 and list(dec.channels_us[:10]) == [1300] * 10


@pytest.mark.parametrize("wrap,timeout_us", [(2 ** 16, 30000), (2 ** 30, 100000), (2 ** 32, 100000)])
def test_timestamps_wrapping_around(wrap, timeout_us):
    rng = random.Random(wrap)
    frames = [[rng.randint(1000, 2000) for _ in range(8)] for _ in range(10)]
    dec = PpmDecoder(PpmSettings(tick_wrap=wrap, lost_timeout_us=timeout_us))
    # start 30 ms before the wrap so frames straddle it (several times for a 16-bit timer)
    edges, _ = frame_edges(frames, t0=wrap - 30000, wrap=wrap)
    assert min(edges) < 30000 < wrap - 30000 <= max(edges)
    feed(dec, edges)
    assert dec.frames_ok == 9 and dec.frames_bad == 0
    assert list(dec.channels_us[:8]) == frames[-1]
    # poll across the wrap as well
    t_last = edges[-1]
    assert dec.poll((t_last + timeout_us - 1000) % wrap) is False
    assert dec.poll((t_last + timeout_us + 1000) % wrap) is True


@settings(max_examples=60, deadline=None)
@given(st.integers(4, 16), st.integers(0, WRAP - 1),
       st.lists(st.integers(700, 2300), min_size=16 * 3, max_size=16 * 3))
def test_any_valid_stream_decodes_exactly(n, t0, values):
    frames = [values[i * 16:i * 16 + n] for i in range(3)]
    dec = PpmDecoder()
    feed(dec, frame_edges(frames, t0=t0)[0])
    assert dec.frames_ok == 2 and dec.frames_bad == 0
    assert dec.channel_count == n
    assert list(dec.channels_us[:n]) == frames[-1]


def test_copy_channels():
    dec = PpmDecoder()
    feed(dec, frame_edges([[1111, 1222, 1333, 1444, 1555]] * 2)[0])
    out = array("H", [9] * 8)
    assert dec.copy_channels(out) == 5
    assert list(out) == [1111, 1222, 1333, 1444, 1555, 9, 9, 9]
    lst = [0] * 16
    assert dec.copy_channels(lst) == 5 and lst[:5] == [1111, 1222, 1333, 1444, 1555]


def test_channel_buffers_are_preallocated_unsigned_16_bit():
    dec = PpmDecoder(PpmSettings(max_channels=12))
    assert isinstance(dec.channels_us, array) and dec.channels_us.typecode == "H"
    assert len(dec.channels_us) == 12
    buf = dec.channels_us
    feed(dec, frame_edges([[1500] * 12] * 3)[0])
    assert dec.channels_us is buf     # filled in place, never replaced


def test_reset():
    dec = PpmDecoder()
    feed(dec, frame_edges([[1500] * 8] * 3)[0])
    dec.reset()
    assert (dec.frames_ok, dec.frames_bad, dec.channel_count, dec.signal_lost) == (0, 0, 0, True)
    assert list(dec.channels_us) == [0] * 16


@pytest.mark.parametrize("kwargs,match", [
    (dict(tick_wrap=1000000), "power of two"),
    (dict(min_pulse_us=2000, max_pulse_us=1500), "min_pulse_us"),
    (dict(sync_gap_us=2305), "sync_gap_us"),
    (dict(min_channels=8, max_channels=6), "min_channels"),
    (dict(glitch_us=700), "glitch_us"),
    (dict(lost_timeout_us=2500), "lost_timeout_us"),
    (dict(max_channels=0), "max_channels"),
])
def test_impossible_settings_are_one_line_value_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PpmSettings(**kwargs)


def test_decoder_rejects_wrong_settings_type():
    with pytest.raises(ValueError, match="PpmSettings"):
        PpmDecoder(settings={"sync_gap_us": 3000})
