"""The MicroPython FLIGHT firmware on a virtual board: the peripheral models of host/periph.py
wired to the ``machine`` shim's pins, bus and UARTs, in virtual time.

    board = PinBoard(settings={"ahrs.declination_deg": -4.6})
    board.boot()                                   # main.build() in FLIGHT mode on the Pico pin map
    out = board.step(stimulus, dt_us=50000)        # the world for the next 50 ms -> the board's outputs

MicroPython-safe (it runs inside the VM for the ``micropython-flight`` target, and on CPython in
the tests). The firmware is the one a user flashes (main.py, fwapp, drivers); all it learns comes
through ``machine``:

- time: a ``VirtualClock`` (the shim's FakeClock with an event queue): every sleep of the firmware
  and every wait between loops advances it through the scheduled pin edges and UART bytes, each
  delivered at its own microsecond, so the pin IRQs time them as they would on the board. The
  firmware's computing takes no virtual time;
- sonars: each HC-SR04 answers the falling edge of its group's trigger line with
  ``periph.hcsr04_echo``; the MB1240 answers its RX command with ``periph.mb1240_pulse``;
- IMU: ``periph.Mpu9250Regs`` and ``Ak8963Regs`` on the I2C bus, loaded with the host's sample;
- GPS: each new fix of the host's GPS model becomes ``periph.neo6m_burst`` bytes arriving on the
  GPS UART at 9600 baud 8N1;
- RC: a continuous PPM train of ``periph.ppm_frame``s from the pilot's sticks on the PPM pin;
- outputs: the four servo PWMs read into a ``periph.PwmCapture`` after every loop (what the flight
  controller receives); the TELEM UART's MAVLink bytes and the USB telemetry (COMMAND frames,
  ``telemetry_every`` = 1) are handed back as they were written.

The wiring (which trigger line serves which sonars) is the user's: the Pico pin map of
firmware/micropython/boards/pico.py and the firing groups of shared_algos.sonar_layout.

Stimulus (one dict per step, JSON-friendly; every key optional):
    range_cm [11]   what each sonar would measure now (wire codes: cm, RANGE_NO_ECHO, RANGE_INVALID = dead)
    fresh           bit i clear: sonar i gives no pulse this step (silent)
    gyro, accel, mag [3 each], imu_flags   the host IMU's counts (its full scales in imu_flags)
    gps [lat_e7, lon_e7, fix, sats, speed_cm_s, course_cdeg, seq]   a new seq = a new fix to send
    rc_us [8], rc_lost   the pilot's sticks; rc_lost: no PPM at all
    elec {...}      electrical faults: "i2c": "nack" | "stuck" | "mag-nack" | None,
                    "gps_noise_pm": bytes per mille with a bit flipped, "ppm": "drop" | "extra" | None
                    (one glitched frame in every "ppm_every" = 4), "ppm_extra_us" (700)
Output: {"t_us", "pwm": [4 widths us], "telem": bytes, "usb": bytes, "loops"}
"""
import heapq

import machine
from machine import FakeClock, I2C, Pin, PWM, UART

try:
    from host import periph as M
except ImportError:            # inside the VM: host/periph.py is copied in as a top-level module
    import periph as M

from shared_algos import protocol as P
from shared_algos.mavlink import TELEM_BAUD, TELEM_RATE_HZ
from shared_algos.params import Config
from shared_algos.sonar_layout import SonarLayout, firing_groups, RANGE_INVALID

BOOT_US = 1500000            # the board's clock at main.build: the default boot grace has passed
GPS_FIRST_BYTE_US = 20000    # a fix's first byte leaves the receiver this long after its epoch
UART_CHUNK = 8               # GPS bytes delivered together (the last one's arrival time)


class VirtualClock(FakeClock):
    """FakeClock whose time passes through an event queue: ``at(t_us, fn, arg)`` runs fn(arg)
    with the clock at t_us, when a sleep or an advance crosses it."""

    def __init__(self, start_us=0):
        FakeClock.__init__(self, start_us)
        self._q = []
        self._seq = 0

    def at(self, t_us, fn, arg):
        self._seq += 1
        heapq.heappush(self._q, (t_us, self._seq, fn, arg))

    def advance_to(self, t_us):
        q = self._q
        while q and q[0][0] <= t_us:
            ev = heapq.heappop(q)
            if ev[0] > self.now_us:
                self.now_us = ev[0]
            ev[2](ev[3])
        if t_us > self.now_us:
            self.now_us = t_us

    def advance_us(self, us):
        self.advance_to(self.now_us + us)

    def sleep_us(self, us):
        if us > 0:
            self.advance_to(self.now_us + us)

    def sleep_ms(self, ms):
        if ms > 0:
            self.advance_to(self.now_us + ms * 1000)


def _drive(arg):
    arg[0]._drive(arg[1])


class _Usb:
    """The USB CDC the FLIGHT telemetry frames go to."""

    def __init__(self):
        self.buf = bytearray()

    def write(self, data):
        self.buf.extend(data)


class PinBoard:
    def __init__(self, settings=None, config=None, absent=(), seed=1):
        """``settings``: shared_algos.params overrides (config.json "settings"); ``config``: other
        config.json fields; ``absent``: peripherals not fitted ("imu", "mag", "gps", "ppm",
        "sonars"), or "i2c-stuck": the I2C bus held low from power-on."""
        self.settings = dict(settings or {})
        self.config = dict(config or {})
        self.absent = tuple(absent)
        self.rng = M.Xorshift32(seed)
        self.clock = None
        self.app = None
        self.capture = M.PwmCapture()
        self.usb = _Usb()
        self.range_cm = [RANGE_INVALID] * P.SONARS
        self.fresh = 0
        self.rc_us = [0] * M.PPM_CHANNELS
        self.rc_lost = True
        self.elec = {}
        self._gps_seq = -1
        self._ppm_frames = 0
        self.stats = {"echoes": 0, "mb1240": 0, "ppm_frames": 0, "ppm_glitches": 0, "gps_bytes": 0,
                      "gps_hit": 0, "triggers": 0}
        self.build_us = 0

    # -------------------------------------------------------------------------------- boot

    def boot(self):
        """main.build() in FLIGHT mode with every model attached; returns the app."""
        clock = machine.set_clock(VirtualClock(BOOT_US))
        self.clock = clock
        Pin._watch = None
        I2C.detach_all()
        self.mpu = M.Mpu9250Regs()
        self.ak = M.Ak8963Regs(self.mpu, now_us=self._now)
        self.mpu.stuck = self.ak.stuck = "i2c-stuck" in self.absent   # SDA held low from power-on
        if "imu" not in self.absent:
            I2C.attach(M.MPU_ADDR, self.mpu)
            if "mag" not in self.absent:
                I2C.attach(M.AK_ADDR, self.ak)
        cfg = {"mode": "flight", "board": "pico", "telemetry_every": 1, "telem_baud": TELEM_BAUD,
               "telem_rate_hz": TELEM_RATE_HZ, "settings": self.settings}
        for k in self.config:
            cfg[k] = self.config[k]
        import main
        t0 = clock.now_us
        self.app = main.build(cfg, clock=clock, telemetry=self.usb)
        self.build_us = clock.now_us - t0
        if self.app.mode != "flight":
            raise RuntimeError("FLIGHT refused: " + "; ".join(self.app.errors))
        self._wire(cfg)
        clock.at(clock.now_us, self._ppm_frame, None)
        return self.app

    def _now(self):
        return self.clock.now_us

    def _wire(self, cfg):
        pins = self.app.pins
        conf = Config(self.settings)
        layout = SonarLayout(conf.sonar_rows)
        self.models = layout.models
        groups = firing_groups(layout, cfg.get("sonar_guard_deg", 0))
        self.echo_pins = [Pin.get(p) for p in pins["sonar_pins"]]
        self.sonars_of_trig = {}
        t = 0
        for g in groups:
            hc = [i for i in g if layout.models[i] != "MB1240"]
            if hc:
                self.sonars_of_trig[pins["sonar_trig"][t]] = hc
                t += 1
        self.mb1240 = [i for i in range(layout.count) if layout.models[i] == "MB1240"]
        self.mb1240_rx = pins["mb1240_rx"]
        self.ppm_pin = Pin.get(pins["ppm"])
        self.gps_uart = UART.get(pins["gps_uart_id"])
        self.telem_uart = UART.get(pins["telem_uart_id"]) if cfg["telem_baud"] else None
        self.pwm = [PWM.get(p) for p in pins["pwm"]]
        self._rise = {}
        Pin._watch = self._output_edge

    # ---------------------------------------------------------------------- the models' side

    def _output_edge(self, pin, level):
        """A firmware output changed: a trigger line or the MB1240's RX command."""
        pid = pin.id
        now = self.clock.now_us
        if level:
            self._rise[pid] = now
            return
        width = now - self._rise.get(pid, now)
        if pid in self.sonars_of_trig:
            self.stats["triggers"] += 1
            if "sonars" in self.absent:
                return
            for i in self.sonars_of_trig[pid]:
                self._pulse(i, M.hcsr04_echo(self._code(i), now, width))
        elif pid == self.mb1240_rx and "sonars" not in self.absent:
            for i in self.mb1240:
                self._pulse(i, M.mb1240_pulse(self._code(i), self._rise.get(pid, now), width))

    def _code(self, i):
        return self.range_cm[i] if self.fresh >> i & 1 else RANGE_INVALID

    def _pulse(self, i, p):
        if p is None:
            return
        rise, width = p
        pin = self.echo_pins[i]
        self.clock.at(rise, _drive, (pin, 1))
        self.clock.at(rise + width, _drive, (pin, 0))
        self.stats["echoes" if self.models[i] != "MB1240" else "mb1240"] += 1

    def _ppm_frame(self, _arg):
        """Schedule one PPM frame from the current sticks, and the next frame after it."""
        t = self.clock.now_us
        e = self.elec
        if self.rc_lost or "ppm" in self.absent:
            self.clock.at(t + M.PPM_FRAME_US, self._ppm_frame, None)
            return
        self._ppm_frames += 1
        drop = -1
        extra = 0
        glitch = e.get("ppm")
        if glitch and self._ppm_frames % e.get("ppm_every", 4) == 0:
            self.stats["ppm_glitches"] += 1
            if glitch == "drop":
                drop = 4
            else:
                extra = e.get("ppm_extra_us", 700)
        edges, length = M.ppm_frame(self.rc_us, t, drop, extra)
        pin = self.ppm_pin
        for te, lv in edges:
            self.clock.at(te, _drive, (pin, lv))
        self.stats["ppm_frames"] += 1
        self.clock.at(t + length, self._ppm_frame, None)

    def _gps_burst(self, fix):
        if "gps" in self.absent:
            return
        t0 = self.clock.now_us + GPS_FIRST_BYTE_US
        data = M.neo6m_burst(fix, (t0 // 1000) % 86400000)
        noise = self.elec.get("gps_noise_pm", 0)
        if noise:
            data, hit = M.corrupt_bytes(data, noise, self.rng)
            self.stats["gps_hit"] += hit
        baud = self.gps_uart.baudrate
        for k in range(0, len(data), UART_CHUNK):
            end = min(len(data), k + UART_CHUNK)
            self.clock.at(M.uart_arrival_us(end - 1, t0, baud), self.gps_uart._inject, data[k:end])
        self.stats["gps_bytes"] += len(data)

    def _inputs(self, s):
        if "range_cm" in s:
            self.range_cm = list(s["range_cm"])
        self.fresh = s.get("fresh", (1 << P.SONARS) - 1)
        if "rc_us" in s:
            self.rc_us = [int(v) for v in s["rc_us"][0:M.PPM_CHANNELS]]
        self.rc_lost = bool(s.get("rc_lost", 0))
        self.elec = s.get("elec") or {}
        e = self.elec.get("i2c")
        self.mpu.nack = e == "nack"
        self.mpu.stuck = e == "stuck" or "i2c-stuck" in self.absent
        self.ak.nack = e == "mag-nack"
        if "gyro" in s:
            f = s.get("imu_flags", P.IMU_VALID | P.IMU_MAG_VALID | 3 | (2 << P.IMU_ACCEL_FS_SHIFT))
            self.mpu.set_sample(s["gyro"], s["accel"], f & P.IMU_GYRO_FS_MASK,
                                (f >> P.IMU_ACCEL_FS_SHIFT) & 3)
            self.ak.set_field(s["mag"])
            if not f & P.IMU_VALID:
                self.mpu.nack = True          # a chip that gives no valid sample: not answering
            if not f & P.IMU_MAG_VALID:
                self.ak.nack = True
        g = s.get("gps")
        if g is not None and g[6] != self._gps_seq:
            self._gps_seq = g[6]
            self._gps_burst(M.GpsFix(g[0], g[1], g[2], g[3], g[4], g[5]))

    # ------------------------------------------------------------------------------- a step

    def step(self, stimulus, dt_us=50000):
        """The world for the next ``dt_us``: the firmware's loop runs (FlightLoop.run, its own
        schedule) until the virtual clock has passed it. Returns the outputs (module docstring)."""
        self._inputs(stimulus)
        clock = self.clock
        t_end = clock.now_us + dt_us
        loop = self.app.loop
        loops0 = loop.loops
        loop.run(should_stop=lambda: clock.now_us >= t_end)
        clock.advance_to(t_end)
        for ch in range(4):
            p = self.pwm[ch]
            self.capture.set(ch, clock.now_us, p.freq(), p.duty_ns())
        usb = bytes(self.usb.buf)
        self.usb.buf = bytearray()
        telem = self.telem_uart._take() if self.telem_uart is not None else b""
        return {"t_us": clock.now_us, "pwm": list(self.capture.width_us), "telem": telem, "usb": usb,
                "loops": loop.loops - loops0}

    def close(self):
        """Unhook the models from the shim (it is shared by everything in this interpreter)."""
        if Pin._watch == self._output_edge:
            Pin._watch = None
        I2C.detach_all()

    def diagnostics(self):
        d = self.app.diagnostics()
        d["models"] = dict(self.stats)
        d["build_us"] = self.build_us
        return d
