"""What pymavlink makes of a board's own MAVLink TELEM stream, recorded as [(board t_us, bytes)]
chunks by a pin-level target (micropython-flight, avr-flight): its frames, receive errors,
sequence gaps and each message's rate in the board's time. Imports nothing of host.targets, so
every target plug-in may use it."""


def telem_frames(chunks):
    """pymavlink's decode of the board's TELEM bytes, [(board t_us, message)], and its count
    of receive errors (bad CRC, bad length, unknown message)."""
    from pymavlink.dialects.v20 import common as mavlink2
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    out = []
    for t_us, data in chunks:
        for m in mav.parse_buffer(data) or ():
            if m.get_type() != "BAD_DATA":
                out.append((t_us, m))
    return out, mav.total_receive_errors


def _rate_hz(times):
    return round((len(times) - 1) * 1e6 / (times[-1] - times[0]), 3) if len(times) > 1 and times[-1] > times[0] else None


def _median_rate_hz(times):
    gaps = sorted(b - a for a, b in zip(times, times[1:]))
    return round(1e6 / gaps[len(gaps) // 2], 3) if gaps and gaps[len(gaps) // 2] > 0 else None


def telem_summary(chunks):
    """What pymavlink makes of the flight's TELEM stream: frames, receive errors, sequence gaps,
    and each message's rate in the board's time, first to last. A sonar's DISTANCE_SENSOR goes out
    only while it has a reading, so its rate is the one while reporting (from the median
    interval), given as the slowest and the fastest sonar's."""
    frames, errors = telem_frames(chunks)
    by = {}
    gaps = 0
    last = None
    for t, m in frames:
        key = m.get_type() if m.get_type() != "DISTANCE_SENSOR" else "DISTANCE_SENSOR.%d" % m.id
        by.setdefault(key, []).append(t)
        if last is not None and m.get_seq() != (last + 1) & 0xFF:
            gaps += 1
        last = m.get_seq()
    rates = dict((k, _rate_hz(v)) for k, v in sorted(by.items()) if not k.startswith("DISTANCE_SENSOR."))
    ds = [r for r in (_median_rate_hz(v) for k, v in by.items() if k.startswith("DISTANCE_SENSOR.")) if r is not None]
    if ds:
        rates["DISTANCE_SENSOR"] = [min(ds), max(ds)]
    return {"frames": len(frames), "receive_errors": errors, "seq_gaps": gaps, "rate_hz": rates}
