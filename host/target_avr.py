"""The ``avr-sim`` target: the Arduino Mega 2560 firmware (firmware/arduino, built offline with
gcc-avr) running in simavr, reached over a pseudo-terminal through pyserial, like a real board.

    python -m host sim --target avr-sim --world thesis --json
    python -m host sim --target avr-sim-literal ...     # the thesis's literal method (slow)

The harness (avrsim/avr_harness.c) bridges UART0 to the pty at the firmware's 115200 baud,
with simulated time paced to the wall clock, so the link's byte timing and the board's watchdog
behave as on the chip. Firmware and harness are built on first use (make, cached in build/).

Also here: ``RecordingTarget`` (``avr-record``), the in-process board that keeps every SENSOR
frame it answered, used to take benchmark inputs and golden vectors from a closed-loop flight
(host.record.record_flight).
"""
import os
import subprocess
import time

from host.avr_config import compiled_config, compiled_settings_problem
from host.targets import InProcessTarget, SerialLinkTarget, TargetError, open_serial_port, register



def check_compiled_settings(target_name, overrides):
    """The firmware's settings are compiled in: refuse settings that differ (host.avr_config)."""
    problem = compiled_settings_problem(target_name, overrides)
    if problem:
        raise TargetError(problem)


class AvrSimTarget(SerialLinkTarget):
    name = "avr-sim"
    firmware = "hil"
    harness_args = ()   # extra avr_harness options (host.hil_bench: --uart-log, --marks)

    def __init__(self, options):
        SerialLinkTarget.__init__(self, options)
        self.proc = None
        self._stderr_path = None

    @staticmethod
    def compiled_config():
        return compiled_config()

    def _check_settings(self):
        check_compiled_settings(self.name, self.options.board_overrides)

    def _start(self):
        self._check_settings()
        from avrsim import sim
        try:
            sim.build(("hil",))
        except sim.SimError as e:
            raise TargetError("avr-sim: %s (is gcc-avr/arduino-core-avr/libsimavr-dev installed? run `make setup`)"
                              % str(e).splitlines()[0])
        elf = sim.elf(self.firmware)
        self._stderr_path = os.path.join(sim.BUILD, "simavr", "harness-%d.log" % os.getpid())
        err = open(self._stderr_path, "w")
        try:
            self.proc = subprocess.Popen([sim.HARNESS, "--pty"] + list(self.harness_args) + [elf], stdout=subprocess.PIPE,
                                         stderr=err, stdin=subprocess.DEVNULL, text=True)
        except OSError as e:
            raise TargetError("avr-sim: cannot start the simavr harness %s: %s" % (sim.HARNESS, e))
        finally:
            err.close()
        port = None
        t_end = time.monotonic() + 10.0
        while time.monotonic() < t_end:
            line = self.proc.stdout.readline()
            if not line:
                break
            if line.startswith("PTY "):
                port = line[4:].strip()
                break
        if port is None:
            ok, reason = self._alive()
            self._stop()
            raise TargetError("avr-sim: the simavr harness did not open a pseudo-terminal (%s)" % reason)
        return open_serial_port(port, self.options.baud)

    def _alive(self):
        if self.proc is None:
            return False, "not started"
        rc = self.proc.poll()
        if rc is None:
            return True, ""
        tail = ""
        try:
            with open(self._stderr_path) as f:
                lines = f.read().strip().splitlines()
            tail = (": " + lines[-1]) if lines else ""
        except OSError:
            pass
        return False, "simavr harness exited with code %s%s" % (rc, tail)

    def _stop(self):
        if self.proc is not None:
            # the harness exits by itself when the pty client closes; give it a moment
            try:
                self.proc.wait(3.0)
            except subprocess.TimeoutExpired:
                self.proc.terminate()
                try:
                    self.proc.wait(2.0)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait()
            if self.proc.stdout:
                self.proc.stdout.close()
            self.proc = None
        if self._stderr_path:
            try:
                os.remove(self._stderr_path)
            except OSError:
                pass
            self._stderr_path = None


class AvrSimLiteralTarget(AvrSimTarget):
    name = "avr-sim-literal"
    firmware = "hil_literal"


class RecordingTarget(InProcessTarget):
    """The in-process board, keeping (sensor_frame, now_us) of every exchange in ``frames``."""
    name = "avr-record"
    last = None   # the most recent instance (the simulator creates its target itself)

    def __init__(self, options):
        InProcessTarget.__init__(self, options)
        self.frames = []
        RecordingTarget.last = self

    def exchange(self, sensor_frame, now_us):
        self.frames.append((bytes(sensor_frame), now_us))
        return InProcessTarget.exchange(self, sensor_frame, now_us)


register("avr-sim", AvrSimTarget, "the Arduino Mega firmware in simavr over a pty (make avr-build)")
register("avr-sim-literal", AvrSimLiteralTarget, "avr-sim with the thesis's literal float method")
register("avr-record", RecordingTarget, "inprocess, recording every SENSOR frame (benchmark inputs)")
