"""The ``micropython-flight`` target: the MicroPython firmware in FLIGHT mode (main.py ->
fwapp.flight, the build a user flashes) in the MicroPython 1.27 VM under node, on the virtual
board of host/pinboard.py: every sensor is a peripheral model at its pins (host/periph.py), in
virtual time, and the vehicle flies the servo pulses the firmware sets.

    python -m host sim --target micropython-flight --world thesis
    python -m host sim --target micropython-flight --board-mavlink-out udpout:127.0.0.1:14550

There is no protocol link: each control step, the host's sensor models (the SENSOR message the
other targets receive as a frame, faults applied) become the models' stimulus (what each sonar
would measure, the IMU's counts, a new GPS fix, the pilot's sticks), the board runs for the step
in virtual time, and the answer is made of what the board put on its wires: the four servo
widths (the COMMAND's ``out_us``), the USB telemetry's COMMAND frames (``telemetry_every`` = 1:
mode, flags, direction, position) and the TELEM UART's MAVLink bytes, forwarded to
``--board-mavlink-out``. The world's geofence becomes the board's ``fence.*`` settings (its
config.json), since FLIGHT has no FENCE message; the board boots at the first step.

``runtime = "cpython"`` runs the same PinBoard in this process on the machine shim (the tests).
"""
import binascii
import json
import os
import select
import shutil
import subprocess
import sys
import tempfile
import time

from shared_algos import protocol as P

from host.targets import ROOT, Target, TargetError, TargetTimeout, register
from host.telem_stream import telem_summary

RUNNER = os.path.join(ROOT, "mphost", "vm_flight.mjs")
PACKAGE = os.path.join(ROOT, "node_modules", "@micropython", "micropython-webassembly-pyscript")
FW = os.path.join(ROOT, "firmware", "micropython")
BOOT_TIMEOUT_S = 120.0   # the VM loads the firmware and builds the pipeline
STEP_TIMEOUT_S = 60.0


def stimulus_of(m):
    """A SENSOR message -> the peripheral models' stimulus (host/pinboard.py)."""
    return {"range_cm": list(m.range_cm), "fresh": m.sonar_fresh,
            "gyro": list(m.gyro_raw), "accel": list(m.accel_raw), "mag": list(m.mag_raw),
            "imu_flags": m.imu_flags,
            "gps": [m.lat_e7, m.lon_e7, m.gps_fix, m.gps_sats, m.gps_speed_cm_s, m.gps_course_cdeg, m.gps_seq],
            "rc_us": list(m.rc_us), "rc_lost": 1 if m.rc_flags & P.RC_SIGNAL_LOST else 0}


class _InProcess:
    """PinBoard on CPython and the machine shim (tests)."""

    def __init__(self):
        for p in (os.path.join(FW, "shim"), FW):
            if p not in sys.path:
                sys.path.insert(0, p)
        self.board = None

    def request(self, req, timeout_s):
        from host.pinboard import PinBoard
        if "boot" in req:
            b = req["boot"]
            self.board = PinBoard(settings=b.get("settings"), config=b.get("config"),
                                  absent=b.get("absent", ()), seed=b.get("seed", 1))
            app = self.board.boot()
            return {"mode": app.mode, "errors": app.errors, "build_us": self.board.build_us}
        if "step" in req:
            o = self.board.step(req["step"], req.get("dt_us", 50000))
            o["telem"] = o["telem"].hex()
            o["usb"] = o["usb"].hex()
            return o
        return json.loads(json.dumps(self.board.diagnostics()))

    def close(self):
        if self.board is not None:
            self.board.close()


class _Vm:
    """mphost/vm_flight.mjs in a node child process: one JSON line each way per request."""

    def __init__(self):
        node = shutil.which("node")
        if node is None or not os.path.isdir(PACKAGE):
            raise TargetError("micropython-flight: node or the MicroPython VM package is missing: run `make setup`")
        self._stderr = tempfile.TemporaryFile()
        try:
            self.proc = subprocess.Popen([node, RUNNER], cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                         stderr=self._stderr, bufsize=0)
        except OSError as e:
            raise TargetError("micropython-flight: cannot start node: %s" % e)
        self._buf = b""

    def _reason(self):
        from host.targets import child_status
        return child_status(self.proc, self._stderr, "the MicroPython VM process")[1]

    def request(self, req, timeout_s):
        try:
            self.proc.stdin.write(json.dumps(req).encode() + b"\n")
        except (BrokenPipeError, OSError, ValueError) as e:
            raise TargetError("micropython-flight: write failed (%s): %s" % (e, self._reason()))
        fd = self.proc.stdout.fileno()
        deadline = time.monotonic() + timeout_s
        while b"\n" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TargetTimeout("micropython-flight: no answer from the VM within %.0f s" % timeout_s)
            r, _w, _x = select.select([fd], [], [], left)
            if not r:
                continue
            chunk = os.read(fd, 1 << 20)
            if not chunk:
                raise TargetError("micropython-flight: the VM process ended: %s" % self._reason())
            self._buf += chunk
        line, self._buf = self._buf.split(b"\n", 1)
        out = json.loads(line)
        if "error" in out:
            raise TargetError("micropython-flight: the firmware raised: %s" % out["error"].strip().splitlines()[-1])
        return out

    def close(self):
        p = self.proc
        if p is None:
            return
        self.proc = None
        try:
            p.stdin.close()
        except OSError:
            pass
        try:
            p.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
        p.stdout.close()
        self._stderr.close()


class MicroPythonFlightTarget(Target):
    name = "micropython-flight"
    takes_settings = True
    answers_requests = False     # no protocol link: GRID / STATUS / TIMING are not asked for
    takes_faults = True          # the --fault kinds reach it through the peripheral models
    samples_every_sonar = True   # each step the host ranges every sonar, the firmware picks when
    has_telem = True             # --board-mavlink-out: the board's TELEM UART
    pin_faults = True            # the electrical --fault kinds (host.faults.PIN_KINDS)
    runtime = "vm"

    def __init__(self, options):
        Target.__init__(self, options)
        self.side = None
        self.settings = dict(options.board_overrides or {})
        self.booted = None
        self.decoder = P.Decoder(accept=(P.MSG_COMMAND, P.MSG_TIMING))
        self.board_command = None      # the firmware's last COMMAND frame (USB telemetry)
        self.telem = []                # [(board t_us, TELEM bytes)] of the whole flight
        self.telem_bytes = 0
        self.mav = None
        self._last_us = None
        self.elec = {}                 # active electrical faults (host/pinboard.py "elec")
        self.wall_s = 0.0              # wall time spent in the board (boot excluded)
        self.board_us = 0              # virtual time the board ran

    def open(self):
        url = getattr(self.options, "board_mavlink_out", None)
        if url:
            from host.mavlink_link import open_link
            from shared_algos.mavlink import TELEM_SYSID, TELEM_COMPID
            self.mav = open_link(url, TELEM_SYSID, TELEM_COMPID)
        self.side = _InProcess() if self.runtime == "cpython" else _Vm()
        self.hello = P.Message(P.MSG_HELLO, protocol_version=P.PROTOCOL_VERSION, sonar_count=P.SONARS,
                               board_kind=P.BOARD_MICROPYTHON)
        return self.hello

    def set_fence(self, enabled, margin_cm, north_min_cm, north_max_cm, east_min_cm, east_max_cm):
        """The geofence as the board's config.json settings (FLIGHT has no FENCE message)."""
        self.settings.update({"fence.enabled": enabled, "fence.margin_cm": margin_cm,
                              "fence.north_min_cm": north_min_cm, "fence.north_max_cm": north_max_cm,
                              "fence.east_min_cm": east_min_cm, "fence.east_max_cm": east_max_cm})
        return None

    def set_electrical(self, elec):
        """The electrical faults (host.faults.PIN_KINDS) active from the next step on."""
        self.elec = dict(elec)

    def boot(self, absent=()):
        r = self.side.request({"boot": {"settings": self.settings, "absent": list(absent),
                                        "seed": int(self.options.seed) or 1}}, BOOT_TIMEOUT_S)
        self.booted = r
        return r

    def step(self, stimulus, dt_us):
        """One step of the world on the board; returns its outputs (host/pinboard.py)."""
        if self.booted is None:
            self.boot()
        t0 = time.monotonic()
        o = self.side.request({"step": stimulus, "dt_us": dt_us}, STEP_TIMEOUT_S)
        self.wall_s += time.monotonic() - t0
        self.board_us += dt_us
        usb = binascii.unhexlify(o["usb"])
        self.decoder.feed(usb)
        while True:
            f = self.decoder.poll()
            if f is None:
                break
            if f[0] == P.MSG_COMMAND:
                self.board_command = P.unpack_payload(P.MSG_COMMAND, f[2])
        telem = binascii.unhexlify(o["telem"])
        if telem:
            self.telem.append((o["t_us"], telem))
            self.telem_bytes += len(telem)
            if self.mav is not None:
                self.mav.write(telem)
        return o

    def exchange(self, sensor_frame, now_us):
        m = P.unpack_payload(P.MSG_SENSOR, sensor_frame[P.HEADER_LEN:-P.CRC_LEN])
        dt = 50000 if self._last_us is None else now_us - self._last_us
        self._last_us = now_us
        s = stimulus_of(m)
        s["elec"] = self.elec
        o = self.step(s, max(0, dt))
        c = self.board_command
        cmd = P.Message(P.MSG_COMMAND, t_us=m.t_us, out_us=list(o["pwm"]), mode=P.MODE_PASSTHROUGH,
                        direction_cdeg=P.DIRECTION_NONE, sector=P.SECTOR_NONE)
        if c is not None:
            for k in ("mode", "direction_cdeg", "sector", "flags", "roll_cdeg", "pitch_cdeg", "yaw_cdeg",
                      "x_cm", "y_cm", "sonar_dead"):
                setattr(cmd, k, getattr(c, k))
        self.latest_command = cmd
        return cmd

    def request(self, what, now_us=0):
        return None

    def diagnostics(self):
        return self.side.request({"diag": 1}, STEP_TIMEOUT_S) if self.booted is not None else {}

    def link_stats(self):
        d = {"telem_bytes": self.telem_bytes, "board_wall_s": round(self.wall_s, 3),
             "board_virtual_s": round(self.board_us / 1e6, 3)}
        if self.wall_s > 0:
            d["realtime_factor"] = round(self.board_us / 1e6 / self.wall_s, 4)
        if self.telem:
            d["telem"] = telem_summary(self.telem)
        return d

    def close(self):
        if self.side is not None:
            self.side.close()
            self.side = None
        if self.mav is not None:
            try:
                self.mav.close()
            except OSError:
                pass
            self.mav = None


register("micropython-flight", MicroPythonFlightTarget,
         "the MicroPython FLIGHT firmware in the VM, its sensors modelled at the pins in virtual time")
