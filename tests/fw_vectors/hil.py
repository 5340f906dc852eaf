"""HIL scenario: a recorded host session replayed through main.py's HIL loop (fake UART, fake
clock), on CPython and in the MicroPython VM.

Recording format (tests/data/fw_hil_frames.bin): chunks of
    t_us (u32 LE) | n (u16 LE) | n bytes the host sent at t_us
n = 0 marks a quiet moment (the host sent nothing): the board keeps looping.
``make_recording()`` (CPython) writes it from shared_algos.protocol.Encoder; the segments are
listed in SEGMENTS so the tests know what to expect where.
"""
import struct

from shared_algos import protocol as P

FRAME_US = 20000
# (first frame, last frame + 1, what)
SEGMENTS = (
    (0, 300, "steer"),        # switch on, obstacle closing in ahead; garbage, a bad CRC, a truncated frame
    (300, 400, "switch_off"),  # ch5 low: pilot pass-through
    (400, 500, "rc_lost"),     # no RC: failsafe (throttle held 1 s, then low)
    (500, 600, "no_imu"),
    (600, 760, "no_gps"),      # longer than gps_timeout_us (2 s): map hold from frame 700
    (700, 1100, "dead_sonars"),  # A3 never reads; A7 stuck at 250 cm
)
GAP_AFTER = 700        # the host goes quiet for GAP_US before frame 700
GAP_US = 600000
GARBAGE_AT = 100
GARBAGE = b"\x00\xffhello board\r\n\xa5\x00\x13" + bytes(range(20))
BAD_CRC_AT = 150
TRUNCATED_AT = 160
PING_TOKEN = 0x1234ABCD
RC_STICKS = [1500, 1508, 1600, 1508]   # throttle, roll, pitch (forward), yaw
N_FRAMES = 1100
LAT0_E7 = 249680000    # Taoyuan, near NCU
LON0_E7 = 1211950000


def sensor_frame(k):
    m = P.Message(P.MSG_SENSOR)
    m.t_us = (k * FRAME_US) & 0xFFFFFFFF
    rng = [0] * P.SONARS
    d = 600 - k * 2 if k < 300 else 200          # an obstacle 6 m ahead, closing at 1 m/s
    if d < 120:
        d = 120
    for i in (4, 5, 6):
        rng[i] = d + (k * 7 + i) % 5             # a little noise
    if k >= 700:
        rng[3] = 0xFFFF
        rng[7] = 250
    m.range_cm = rng
    m.sonar_fresh = 0x7FF if k % 3 == 0 else (1 << 5)
    if 500 <= k < 600:
        m.imu_flags = 3 | (2 << 2)               # full-scale codes but no valid sample
    else:
        m.imu_flags = 3 | (2 << 2) | P.IMU_VALID | P.IMU_MAG_VALID
        m.gyro_raw = [(k % 7) - 3, 2, -1]
        m.accel_raw = [12, -8, 4096]
        m.mag_raw = [1500, 200, -2800]
    if 600 <= k < 760:
        m.gps_fix = P.GPS_NO_FIX
        m.gps_seq = 99
    else:
        m.gps_fix = P.GPS_FIX_3D
        m.gps_sats = 8
        m.gps_seq = (k // 10) & 0xFF            # 5 Hz fixes
        m.lat_e7 = LAT0_E7 + (k // 10) * 18      # ~0.2 m north per fix: 1 m/s
        m.lon_e7 = LON0_E7
        m.gps_vel_valid = 1                      # the receiver's Doppler velocity: 1 m/s north
        m.gps_speed_cm_s = 100
        m.gps_course_cdeg = 0
    if 400 <= k < 500:
        m.rc_us = [0] * P.RC_CHANNELS
        m.rc_flags = P.RC_SIGNAL_LOST
    else:
        sw = 1000 if 300 <= k < 400 else 2000
        m.rc_us = RC_STICKS + [sw, 1500, 0, 0]
        m.rc_flags = 0
    return m


def make_recording():
    enc = P.Encoder()
    chunks = [(0, enc.encode(P.Message(P.MSG_PING, token=PING_TOKEN)))]
    t_gap = 0
    for k in range(N_FRAMES):
        if k == GAP_AFTER:
            t_gap = GAP_US
            for q in range(1, GAP_US // FRAME_US):
                chunks.append((k * FRAME_US + q * FRAME_US - FRAME_US, b""))
        t = k * FRAME_US + t_gap
        f = enc.encode(sensor_frame(k))
        if k == GARBAGE_AT:
            f = GARBAGE + f
        elif k == BAD_CRC_AT:
            b = bytearray(f)
            b[20] ^= 0x40
            f = bytes(b)
        elif k == TRUNCATED_AT:
            f = f[:30]
        chunks.append((t, f))
    t_end = N_FRAMES * FRAME_US + t_gap
    chunks.append((t_end, enc.encode(P.Message(P.MSG_REQUEST, what=P.REQ_STATUS))))
    out = bytearray()
    for t, data in chunks:
        out += struct.pack("<IH", t, len(data)) + data
    return bytes(out)


def read_recording(data):
    chunks = []
    i = 0
    while i < len(data):
        t, n = struct.unpack("<IH", data[i:i + 6])
        chunks.append((t, data[i + 6:i + 6 + n]))
        i += 6 + n
    return chunks


def replay(recording, config=None, max_chunks=None):
    """Feed the recording through main.py's HIL loop; return (app, reply bytes, loops per chunk)."""
    import machine
    import main
    from fwapp.links import UartLink
    clock = machine.set_clock(machine.FakeClock(0))
    uart = machine.UART(0, rxbuf=4096)
    cfg = {"mode": "hil", "hil_wdt_ms": 1000}
    if config:
        for k in config:
            cfg[k] = config[k]
    app = main.build(cfg, link=UartLink(uart), clock=clock)
    loop = app.loop
    replies = bytearray()
    chunks = read_recording(recording)
    if max_chunks is not None:
        chunks = chunks[:max_chunks]
    for t, data in chunks:
        if t > clock.now_us:
            clock.now_us = t
        if data:
            uart._inject(data)
        loop.step()
        while uart.any():
            loop.step()
        replies += uart._take()
    return app, bytes(replies)


def summarise(replies):
    msgs = P.decode_all(replies)
    out = {"counts": {}, "commands": [], "errors": [], "hello": None, "status": None, "timing": 0}
    for m in msgs:
        out["counts"][m.name] = out["counts"].get(m.name, 0) + 1
        if m.msg_type == P.MSG_COMMAND:
            out["commands"].append([m.t_us, list(m.out_us), m.mode, m.flags, m.sonar_dead,
                                    m.direction_cdeg, m.sector, m.roll_cdeg, m.pitch_cdeg, m.yaw_cdeg,
                                    m.x_cm, m.y_cm])
        elif m.msg_type == P.MSG_ERROR:
            out["errors"].append([m.code, m.detail, m.count])
        elif m.msg_type == P.MSG_HELLO:
            out["hello"] = [m.token, m.protocol_version, m.board_kind, m.sonar_count, m.grid_size]
        elif m.msg_type == P.MSG_STATUS:
            out["status"] = m.as_dict()
        elif m.msg_type == P.MSG_TIMING:
            out["timing"] += 1
    return out


def scenario_hil(path="/lib/data/fw_hil_frames.bin"):
    with open(path, "rb") as f:
        rec = f.read()
    app, replies = replay(rec)
    s = summarise(replies)
    d = app.diagnostics()
    s["diag"] = {"loops": d["loops"], "exceptions": d["exceptions"], "last_exception": d["last_exception"],
                 "bytes_in": d["bytes_in"], "link": d["link"], "watchdog_trips": d["watchdog_trips"]}
    s["wdt_feeds"] = app.loop.wdt_feeds
    return s
