"""The FLIGHT firmware at its pins: the lockstep link to avrsim/flight_harness.c.

    from avrsim import flight
    with flight.FlightBoard() as board:          # builds flight.elf and the harness when stale
        truth = flight.PinTruth()                # what the sensors see and the pilot sends
        truth.range_cm[5] = 120
        board.set_truth(truth)
        rep = board.run(50000)                   # 50 ms of simulated time
        rep.servo_us, rep.telem, rep.mode, rep.flags

The harness models the sonars, the MPU-9250/AK8963, the NEO-6M, the PPM receiver and captures
the servo pulses (its header says how); this module only carries bytes. The peripherals' fixed
facts that belong to the project come from shared_algos (sonar models, IMU sensitivities).
"""
import os
import struct
import subprocess

from avrsim import sim

FLIGHT_HARNESS = os.path.join(sim.BUILD, "simavr", "flight_harness")
KIND_CODES = {"HC-SR04": 0, "MB1240": 1}
# The modelled AK8963's fuse ROM (ASAX, ASAY, ASAZ): a chip's own sensitivity adjustments, away
# from 128 so that the firmware's adjustment (datasheet 8.3.11) is exercised.
MODEL_ASA = (176, 177, 165)
PPM_FRAME_US = 22500   # standard 8-channel PPM frame (host.pilot.PpmLink)
PPM_PULSE_US = 400     # separator pulse
PPM_CHANNELS = 8
PPM_NO_DROP = 255

_REPORT = struct.Struct("<QIBH4H4I4I")


class PinTruth:
    """What the peripherals present during the next run: the host's truth, in sensor units."""

    def __init__(self, n_sonars=11):
        from shared_algos.sonar_layout import RANGE_INVALID
        self.range_cm = [RANGE_INVALID] * n_sonars   # RANGE_INVALID: dead; RANGE_NO_ECHO: nothing in range
        self.accel = [0, 0, 0]             # MPU-9250 counts at accel_fs
        self.gyro = [0, 0, 0]              # counts at gyro_fs
        self.mag = [0, 0, 0]               # AK8963 counts, sensitivity-adjusted (what the board should compute)
        self.gyro_fs = 3                   # GYRO_FS_SEL the counts are at
        self.accel_fs = 2                  # ACCEL_FS_SEL the counts are at
        self.mpu_nack = False              # the MPU-9250 does not acknowledge on I2C
        self.mag_nack = False              # the AK8963 does not acknowledge
        self.lat_e7 = 0                    # 1e-7 deg
        self.lon_e7 = 0
        self.fix = False                   # GGA quality 1 and RMC 'A', else no fix
        self.sats = 0
        self.speed_cm_s = 0
        self.course_cdeg = 0               # 0..35999
        self.gps_noise_permille = 0        # a flipped bit in this many of every 1000 UART1 bytes
        self.rc_us = [0] * PPM_CHANNELS    # us per PPM channel; all 0: no signal
        self.ppm_drop = PPM_NO_DROP        # index of a rising edge missing from every frame
        self.ppm_extra_us = 0              # a spurious pulse this far into every frame (0: none)
        self.ppm_every = 1                 # the PPM glitches hit one frame in this many

    def pack(self):
        n = len(self.range_cm)
        return (b"S" + struct.pack("<%dH" % n, *[int(v) & 0xFFFF for v in self.range_cm])
                + struct.pack("<9h", *[_i16(v) for v in list(self.accel) + list(self.gyro) + list(self.mag)])
                + struct.pack("<BBBiiBBHHH", self.gyro_fs, self.accel_fs,
                              (1 if self.mpu_nack else 0) | (2 if self.mag_nack else 0),
                              int(self.lat_e7), int(self.lon_e7), 1 if self.fix else 0, int(self.sats) & 0xFF,
                              int(self.speed_cm_s) & 0xFFFF, int(self.course_cdeg) % 36000,
                              int(self.gps_noise_permille))
                + struct.pack("<8H", *[int(v) & 0xFFFF for v in self.rc_us])
                + struct.pack("<BHB", self.ppm_drop, self.ppm_extra_us, self.ppm_every))


def _i16(v):
    return max(-32768, min(32767, int(v)))


class Report:
    """One run's answer: the cycle it ended at, the steps the firmware made and the last one's
    mode, flags and servo targets (the probe), the servo widths captured at the pins, and the
    bytes the firmware sent on UART0 and TELEM (UART2)."""

    def __init__(self, head, uart0, telem):
        v = _REPORT.unpack(head)
        self.cycle = v[0]
        self.steps = v[1]
        self.mode = v[2]                          # 255: no step yet
        self.flags = v[3]
        self.out_us = list(v[4:8])                # what the firmware meant (Outputs.out_us)
        self.servo_us = [x / 100.0 for x in v[8:12]]   # the last pulse measured on each pin, us
        self.servo_pulses = list(v[12:16])        # pulses seen on each pin since the start
        self.uart0 = uart0
        self.telem = telem


class FlightBoard:
    """The harness process (a context manager). ``events``: path of the harness's event log."""

    def __init__(self, elf=None, events=None, stack=False, seed=1, asa=MODEL_ASA):
        self.elf = elf or sim.elf("flight")
        self.events = events
        self.stack = stack
        self.seed = seed
        self.asa = asa
        self.proc = None
        self.n_sonars = 11
        self.stderr_text = ""

    def open(self):
        sim.build(("flight",))
        from shared_algos import imu
        from shared_algos.sonar_layout import DEFAULT_LAYOUT, SonarLayout
        models = SonarLayout(DEFAULT_LAYOUT).models
        self.n_sonars = len(models)
        cmd = [FLIGHT_HARNESS]
        if self.events:
            cmd += ["--events", self.events]
        if self.stack:
            cmd += ["--stack-from", str(sim.symbol(self.elf, "_end"))]
        cmd.append(self.elf)
        self._err_path = os.path.join(sim.BUILD, "simavr", "flight-%d-%d.err" % (os.getpid(), id(self)))
        err = open(self._err_path, "w")
        try:
            self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=err)
        finally:
            err.close()
        cfg = (b"C" + bytes([len(models)]) + bytes(KIND_CODES[m] for m in models)
               + struct.pack("<4f", *imu.GYRO_LSB_PER_DPS) + struct.pack("<4f", *imu.ACCEL_LSB_PER_G)
               + bytes(self.asa) + struct.pack("<III", PPM_FRAME_US, PPM_PULSE_US, self.seed & 0xFFFFFFFF))
        self._send(cfg)
        return self

    def _send(self, data):
        try:
            self.proc.stdin.write(data)
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError):
            raise sim.SimError("the flight harness exited: %s" % self._error_tail())

    def _read(self, n):
        data = self.proc.stdout.read(n)
        if data is None or len(data) != n:
            raise sim.SimError("the flight harness exited: %s" % self._error_tail())
        return data

    def _error_tail(self):
        try:
            self.proc.wait(1.0)
        except subprocess.TimeoutExpired:
            pass
        try:
            with open(self._err_path) as f:
                lines = f.read().strip().splitlines()
        except OSError:
            lines = []
        return "code %s%s" % (self.proc.poll(), (": " + lines[-1]) if lines else "")

    def set_truth(self, truth):
        self._send(truth.pack())

    def send_uart0(self, data):
        for k in range(0, len(data), 1024):
            part = bytes(data[k:k + 1024])
            self._send(b"U" + struct.pack("<H", len(part)) + part)

    def run(self, us):
        """Run ``us`` microseconds of simulated time; returns its Report."""
        self._send(b"R" + struct.pack("<I", int(us)))
        head = self._read(_REPORT.size)
        n0 = struct.unpack("<H", self._read(2))[0]
        uart0 = self._read(n0)
        n2 = struct.unpack("<I", self._read(4))[0]
        telem = self._read(n2)
        return Report(head, uart0, telem)

    def close(self):
        """End the harness; returns its stderr (the STACK line with ``stack``)."""
        if self.proc is None:
            return self.stderr_text
        try:
            self.proc.stdin.write(b"Q")
            self.proc.stdin.close()
        except (BrokenPipeError, OSError):
            pass
        try:
            self.proc.wait(10.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.proc.stdout.close()
        self.proc = None
        try:
            with open(self._err_path) as f:
                self.stderr_text = f.read()
            os.remove(self._err_path)
        except OSError:
            pass
        return self.stderr_text

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()
