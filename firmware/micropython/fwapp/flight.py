"""FLIGHT mode: real sensors in, real PWM out, on a fixed schedule.

Every ``loop_period_us`` (50 ms by default; the PWM hardware repeats the pulses at 50 Hz), in
this order, each stage timed against its budget (fwapp.timing):

    rc     PPM decoder poll (the pin IRQ collected the edges): channels, signal lost
    sonar  the firing-group slot machine (fwapp.sonars): collect a finished group, fire the next
    imu    MPU-9250 + AK8963 read, when due (``imu_period_us``)
    gps    NMEA bytes from the UART, at most ``gps_budget_bytes`` per loop
    avoid  one shared_algos pipeline step on the SENSOR message built from the above
    pwm    the four outputs to the flight controller
    (then the MAVLink TELEM frames that are due, when a TELEM UART is configured: fwapp.links)

Safety, here and in the pipeline (docs/safety.md):
- the pipeline owns the rules (switch off -> pass-through; RC lost -> neutral sticks, throttle held
  failsafe_hold_us then failsafe_throttle_us; dead sonars unknown; no IMU / GPS degrade);
- if the pipeline step raises, this loop still writes safe outputs (pilot pass-through while the
  RC link is good, else the pipeline's failsafe) and counts it; the watchdog is fed only while
  steps keep succeeding, so a loop that hangs or keeps failing resets the board.
"""
from shared_algos import protocol as P
from shared_algos.rc import clamp_pwm_us

from fwapp.timing import StageTimer, ST_RC, ST_SONAR, ST_IMU, ST_GPS, ST_AVOID, ST_PWM, ST_LOOP

TYPE_CHECKING = False   # true for mypy (make check-firmware-api): types of the port's objects; never runs
if TYPE_CHECKING:
    from typing import Optional
    from machine import Pin, UART, WDT


IMU_REINIT_PERIOD_US = 1000000  # at most one IMU re-initialisation attempt per second


class Hardware:
    """What FLIGHT mode drives. Any sensor may be None (absent: the pipeline degrades)."""

    def __init__(self, ring=None, imu=None, gps=None, gps_uart=None, ppm=None, pwm=None, led=None):
        self.ring = ring
        self.imu = imu
        self.gps = gps
        self.gps_uart = gps_uart  # type: Optional[UART]
        self.ppm = ppm
        self.pwm = pwm
        self.led = led  # type: Optional[Pin]
        self.telem = None               # fwapp.links.MavlinkTelem, or None (off)


class FlightLoop:
    def __init__(self, hw, pipeline, clock, cfg, telemetry=None, wdt=None,
                 max_consecutive_exceptions=25):
        self.hw = hw
        self.pipeline = pipeline          # shared_algos.pipeline.Pipeline
        self._encoder = None              # telemetry frames, made on first use
        self.clock = clock
        self.wdt = wdt  # type: Optional[WDT]
        self.telemetry = telemetry
        self.telemetry_every = cfg["telemetry_every"]
        self.period_us = cfg["loop_period_us"]
        self.imu_period_us = cfg["imu_period_us"]
        self.gps_budget = cfg["gps_budget_bytes"]
        self.max_consecutive_exceptions = max_consecutive_exceptions
        self.timer = StageTimer(clock)
        self.timer.budget_us[ST_LOOP] = self.period_us
        self.msg = P.Message(P.MSG_SENSOR)
        self.msg.range_cm = [0xFFFF] * P.SONARS   # RANGE_INVALID until each sonar has fired
        self._rc = [0] * 32               # a whole PPM frame (ppm.max_channels <= 32); ch1..ch8 go on the wire
        self.now_us = 0
        self._last_ticks = clock.ticks_us()
        self._next_imu_us = 0
        self._next_imu_reinit_us = 0
        self.imu_reinit_failures = 0
        self.loops = 0
        self.overruns = 0              # loops that took longer than the period
        self.exceptions = 0
        self.consecutive_exceptions = 0
        self.last_exception = ""
        self.imu_reads = 0
        self.gps_fixes = 0
        self.goal_pending = cfg["goal"] if cfg.get("goal") else None   # [lat_e7, lon_e7, radius_cm]
        self.goal_error = ""              # why the pipeline refused the config's goal (ERR name)

    def _now(self):
        t = self.clock.ticks_us()
        self.now_us += self.clock.ticks_diff(t, self._last_ticks)
        self._last_ticks = t
        return self.now_us

    def step(self):
        hw = self.hw
        m = self.msg
        tm = self.timer
        tm.start()
        now = self._now()
        m.t_us = now & 0xFFFFFFFF
        # rc
        rc = self._rc
        lost = True
        if hw.ppm is not None:
            dec = hw.ppm.decoder
            lost = hw.ppm.poll(self.clock.ticks_us())
            n = dec.copy_channels(rc) if not lost else 0
            for i in range(n, P.RC_CHANNELS):
                rc[i] = 0                     # channel absent (a 6-channel receiver: ch7, ch8 = 0)
        for i in range(P.RC_CHANNELS):
            m.rc_us[i] = rc[i] if not lost else 0
        m.rc_flags = P.RC_SIGNAL_LOST if lost else 0
        tm.lap(ST_RC)
        # sonar
        ring = hw.ring
        if ring is not None:
            ring.service(now)
            fresh = ring.take_fresh()
            r = ring.ranges_cm
            for i in range(len(r)):
                m.range_cm[i] = r[i]
            m.sonar_fresh = fresh
        else:
            m.sonar_fresh = 0
        tm.lap(ST_SONAR)
        # imu
        imu = hw.imu
        if imu is None:
            m.imu_flags = 0
        elif now >= self._next_imu_us:
            self._next_imu_us = now + self.imu_period_us
            if imu.needs_reinit and now >= self._next_imu_reinit_us:
                # a run of bus errors: the sensor may have browned out and lost its setup
                self._next_imu_reinit_us = now + IMU_REINIT_PERIOD_US
                try:
                    imu.reinit()
                except OSError:
                    self.imu_reinit_failures += 1
            ok = imu.read()
            self.imu_reads += 1
            f = imu.imu_flags_fs
            if ok:
                f |= P.IMU_VALID
                g = imu.gyro
                a = imu.accel
                for i in range(3):
                    m.gyro_raw[i] = g[i]
                    m.accel_raw[i] = a[i]
                if imu.mag_valid:
                    f |= P.IMU_MAG_VALID
                    mg = imu.mag
                    for i in range(3):
                        m.mag_raw[i] = mg[i]
            m.imu_flags = f
        tm.lap(ST_IMU)
        # gps
        gps = hw.gps
        if gps is not None and hw.gps_uart is not None:
            self.gps_fixes += gps.poll(hw.gps_uart, self.gps_budget)
            m.lat_e7 = gps.lat_e7
            m.lon_e7 = gps.lon_e7
            m.gps_fix = gps.fix
            m.gps_sats = gps.sats if gps.sats < 255 else 255
            m.gps_seq = gps.seq
            # RMC's speed and course over ground (the receiver's Doppler velocity)
            m.gps_vel_valid = 1 if gps.rmc_valid else 0
            m.gps_speed_cm_s = gps.speed_cm_s if gps.speed_cm_s < 65535 else 65535
            m.gps_course_cdeg = gps.course_cdeg
        else:
            m.gps_fix = P.GPS_NO_FIX
            m.gps_vel_valid = 0
        tm.lap(ST_GPS)
        # avoid
        p = self.pipeline
        try:
            p.step(m, now)
            self.consecutive_exceptions = 0
            out = p.out_us
            g = self.goal_pending
            if g is not None and p.nav.has_home:   # the config's goal, placed from the home fix
                self.goal_pending = None
                from shared_algos.planner import set_goal
                self.goal_error = P.ERR_NAMES[set_goal(p, g[0], g[1], g[2])]   # "" = taken
        except Exception as e:   # noqa: BLE001 - outputs must still be written
            self.exceptions += 1
            self.consecutive_exceptions += 1
            self.last_exception = "%s: %s" % (type(e).__name__, e)
            out = self._fallback(m, lost)
        tm.lap(ST_AVOID)
        # pwm
        if hw.pwm is not None:
            hw.pwm.write(out)
        tm.lap(ST_PWM)
        if self.wdt is not None and self.consecutive_exceptions < self.max_consecutive_exceptions:
            self.wdt.feed()
        self.loops += 1
        if self.telemetry is not None and self.telemetry_every and self.loops % self.telemetry_every == 0:
            self._send_telemetry(m)
        if hw.telem is not None:
            self._send_telem(m, now)
        if hw.led is not None:
            hw.led.value((self.loops >> 4) & 1)   # heartbeat: 16 loops on, 16 off
        tm.total(ST_LOOP)
        return out

    def _fallback(self, m, lost):
        """Outputs when the pipeline step failed: the pilot's sticks if the RC link is good,
        otherwise neutral sticks with the failsafe throttle."""
        p = self.pipeline
        o = p.out_us
        if not lost:
            for ch in range(4):
                o[ch] = clamp_pwm_us(m.rc_us[ch], p.cals[ch])
        else:
            st = p.strategy
            st.neutral(p.settings.failsafe_throttle_us)
            for ch in range(4):
                o[ch] = st.out_us[ch]
        return o

    def _step_failed(self, e):
        """A stage outside the avoidance step raised: count it, write safe outputs (the pilot's
        last sticks if the RC link was good, else failsafe). The watchdog is not fed here, so a
        fault on every loop resets the board after wdt_ms."""
        self.exceptions += 1
        self.consecutive_exceptions += 1
        self.last_exception = "%s: %s" % (type(e).__name__, e)
        self.loops += 1
        m = self.msg
        try:
            out = self._fallback(m, bool(m.rc_flags & P.RC_SIGNAL_LOST) or m.rc_us[0] == 0)
            if self.hw.pwm is not None:
                self.hw.pwm.write(out)
        except Exception:   # noqa: BLE001
            pass

    def _send_telemetry(self, m):
        """COMMAND and TIMING frames, as the board endpoint would send them in HIL."""
        p = self.pipeline
        try:
            if self._encoder is None:
                self._encoder = P.Encoder()
                self._command = P.Message(P.MSG_COMMAND)
                self._timing = P.Message(P.MSG_TIMING, unit=P.TIMING_US)
            t = self._timing
            t.loops = p.loops & 0xFFFFFFFF
            t.stage = [v & 0xFFFFFFFF for v in p.timing_us]
            data = self._encoder.encode(p.fill_command(self._command, m.t_us))
            data += self._encoder.encode(t)
            self.telemetry.write(data)
        except Exception as e:   # noqa: BLE001 - telemetry is best effort
            self.last_exception = "telemetry %s: %s" % (type(e).__name__, e)

    def _send_telem(self, m, now):
        """MAVLink to the autopilot, best effort: a failure is counted, the outputs are written."""
        try:
            self.hw.telem.send(m.range_cm, now)
        except Exception as e:   # noqa: BLE001
            self.exceptions += 1
            self.last_exception = "telem %s: %s" % (type(e).__name__, e)

    def run(self, max_loops=None, should_stop=None):
        import micropython
        micropython.kbd_intr(-1)   # a stray Ctrl-C on USB must not stop a flying loop
        clock = self.clock
        deadline = clock.ticks_us()
        while True:
            if max_loops is not None and self.loops >= max_loops:
                return "max_loops"
            if should_stop is not None and should_stop():
                return "stopped"
            try:
                self.step()
            except Exception as e:   # noqa: BLE001 - a driver bug must not stop the outputs
                self._step_failed(e)
            deadline = clock.ticks_add(deadline, self.period_us)
            wait = clock.ticks_diff(deadline, clock.ticks_us())
            if wait > 0:
                clock.sleep_us(wait)
            else:
                self.overruns += 1
                deadline = clock.ticks_us()   # slip: never try to catch up with a burst

    def diagnostics(self):
        hw = self.hw
        d = {"mode": "flight", "loops": self.loops, "overruns": self.overruns,
             "exceptions": self.exceptions, "last_exception": self.last_exception,
             "stages_us": self.timer.as_dict(), "pipeline_us": list(self.pipeline.timing_us),
             "flags": self.pipeline.flags, "mode_out": self.pipeline.mode, "goal_refused": self.goal_error}
        if hw.imu is not None:
            d["imu"] = {"errors": hw.imu.errors, "i2c_errors": hw.imu.i2c_errors,
                        "mag_overflows": hw.imu.mag_overflows, "last_error": hw.imu.last_error,
                        "mag_ok": hw.imu.mag_ok, "reinits": hw.imu.reinits,
                        "reinit_failures": self.imu_reinit_failures}
        if hw.gps is not None:
            d["gps"] = hw.gps.counters()
        if hw.ppm is not None:
            dec = hw.ppm.decoder
            d["ppm"] = {"frames_ok": dec.frames_ok, "frames_bad": dec.frames_bad,
                        "bad_count": dec.bad_count, "bad_pulse": dec.bad_pulse,
                        "glitches": dec.glitches, "signal_lost": dec.signal_lost,
                        "channel_count": dec.channel_count}
        if hw.ring is not None:
            h = hw.ring.health
            d["sonar"] = {"dead_mask": h.dead_mask, "deaths": h.deaths, "reason": list(h.reason),
                          "cycles": hw.ring.cycles}
        if hw.pwm is not None:
            d["pwm"] = {"out_us": list(hw.pwm.out_us), "clamped": hw.pwm.clamped}
        if hw.telem is not None:
            d["telem"] = hw.telem.counters()
        return d
