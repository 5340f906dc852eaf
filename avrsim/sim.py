"""Python side of the simulated Arduino Mega: build the firmware and the simavr harness, run ELFs.

    from avrsim import sim
    sim.build()                                  # make avr-build (cached in build/)
    out, marks = sim.run_file(elf, data)         # UART0 <- data, -> out; GPIOR0 marks
    with sim.PtyBoard(elf) as board:             # UART0 on a pty, through pyserial
        board.serial.write(frame); board.serial.read(n)
    v = sim.build_config({"vfh.profile": "vfh_plus"})   # the vector runner for other settings
    v.elf("vectors"), v.host_runner

All builds go through the Makefiles (firmware/arduino/Makefile, avrsim/Makefile) so that
make's dependency tracking decides what is stale; repeated calls cost one `make -q` each.
"""
import os
import subprocess
import sys
import threading
import time

from shared_algos import protocol as P

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BUILD = os.path.join(ROOT, "build")
AVR_BUILD = os.path.join(BUILD, "avr")
HARNESS = os.path.join(BUILD, "simavr", "avr_harness")
F_CPU_HZ = 16000000

# message types a board sends (what a host-side decoder accepts)
BOARD_TO_HOST = tuple(t for t in sorted(P.MESSAGES) if P.MESSAGES[t][2] == "board->host")

_build_lock = threading.Lock()
_built = set()


def frames_until(ser, want_type, timeout_s, dec=None):
    """Read board-to-host frames from ``ser`` until one of ``want_type`` arrives; returns every
    message read (the wanted one last). Raises AssertionError on timeout (a test helper)."""
    if dec is None:
        dec = P.Decoder(accept=BOARD_TO_HOST, buffer_len=1 << 16)
    got = []
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        b = ser.read(max(1, ser.in_waiting))
        if b:
            dec.feed(b)
        while True:
            m = dec.poll_message()
            if m is None:
                break
            got.append(m)
            if m.msg_type == want_type:
                return got
    raise AssertionError("no %s frame from the simulated board within %.1f s (got %s)"
                         % (P.MESSAGES[want_type][0], timeout_s, [m.name for m in got]))


class SimError(RuntimeError):
    pass


def elf(name):
    """Path of a built firmware: 'hil', 'hil_literal', 'vectors', 'bench', 'bench_literal'."""
    return os.path.join(AVR_BUILD, name + ".elf")


def build(targets=("all",), quiet=True):
    """Build firmware targets (firmware/arduino/Makefile goals) and the harness; raises SimError
    with the compiler's message on failure. Cached per process."""
    key = tuple(targets)
    with _build_lock:
        if key in _built:
            return
        py = sys.executable
        cmds = [["make", "-s", "-C", os.path.join(ROOT, "avrsim")],
                ["make", "-s", "-j2", "-C", os.path.join(ROOT, "firmware", "arduino"), "PY=" + py] + list(targets)]
        for cmd in cmds:
            r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            if r.returncode != 0:
                raise SimError("AVR build failed (%s):\n%s" % (" ".join(cmd), r.stdout[-4000:]))
        _built.add(key)


class ConfigBuild:
    """Paths of a configuration variant's build (see build_config)."""

    def __init__(self, root):
        self.root = root
        self.build_dir = os.path.join(root, "build")
        self.host_runner = os.path.join(self.build_dir, "vectors_host")

    def elf(self, name):
        return os.path.join(self.build_dir, name + ".elf")


def _put(path, data):
    """Write ``data`` (bytes) unless the file already holds it (make then sees nothing new)."""
    try:
        with open(path, "rb") as f:
            if f.read() == data:
                return
    except OSError:
        pass
    d = os.path.dirname(path)
    if not os.path.isdir(d):
        os.makedirs(d)
    with open(path, "wb") as f:
        f.write(data)


def build_config(overrides=None, preset=None, targets=("vectors", "host")):
    """Build the firmware targets for another configuration than the committed default: the
    sources of firmware/arduino/src and tests/ are copied to build/avr-config/<tag>/ with
    params_gen.h and tables_gen.h generated for ``Config(overrides, preset=preset)`` (what
    `tools/gen_params_cpp.py --preset P --set ...` would write), then built there by the same
    Makefile (HERE=<that directory>). Returns a ConfigBuild. Cached per process; make keeps
    unchanged objects between runs."""
    import hashlib
    import json
    from codegen import params_cpp, tables_cpp
    over = dict(overrides or {})
    spec = json.dumps({"preset": preset, "overrides": over}, sort_keys=True)
    tag = hashlib.sha1(spec.encode()).hexdigest()[:10]
    root = os.path.join(BUILD, "avr-config", tag)
    key = ("config", tag) + tuple(targets)
    with _build_lock:
        if key in _built:
            return ConfigBuild(root)
        fw = os.path.join(ROOT, "firmware", "arduino")
        gen = {"params_gen.h": params_cpp.generate(over, preset).encode(),
               "tables_gen.h": tables_cpp.generate(over, preset).encode()}
        for sub in ("src", "tests"):
            for name in sorted(os.listdir(os.path.join(fw, sub))):
                src = os.path.join(fw, sub, name)
                if not os.path.isfile(src):
                    continue
                if sub == "src" and name in gen:
                    data = gen[name]
                else:
                    with open(src, "rb") as f:
                        data = f.read()
                _put(os.path.join(root, sub, name), data)
        _put(os.path.join(root, "CONFIG"), (spec + "\n").encode())
        cmds = [["make", "-s", "-C", os.path.join(ROOT, "avrsim")],
                ["make", "-s", "-j2", "-C", fw, "PY=" + sys.executable, "HERE=" + root + "/", "ROOT=" + ROOT,
                 "BUILD=" + os.path.join(root, "build"), "CORE_BUILD=" + AVR_BUILD] + list(targets)]
        for cmd in cmds:
            r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            if r.returncode != 0:
                raise SimError("AVR build for %s failed (%s):\n%s" % (spec, " ".join(cmd), r.stdout[-4000:]))
        _built.add(key)
    return ConfigBuild(root)


def parse_marks(text):
    """'MARK v cycle' lines -> [(v, cycle), ...]."""
    out = []
    for line in text.splitlines():
        p = line.split()
        if len(p) == 3 and p[0] == "MARK":
            out.append((int(p[1]), int(p[2])))
    return out


def run_file(elf_path, data=b"", cycles=0, timeout_s=300, marks=True):
    """Run ``elf_path`` with UART0 fed from ``data``; returns (uart_output_bytes, marks, stderr).
    The firmware ends the run by writing 255 to GPIOR0 (or sleeping with interrupts off)."""
    if not os.path.exists(HARNESS):
        raise SimError("simavr harness not built: run `make avr-build`")
    tmp = os.path.join(BUILD, "simavr", "run-%d-%d" % (os.getpid(), threading.get_ident()))
    os.makedirs(os.path.dirname(tmp), exist_ok=True)
    with open(tmp + ".in", "wb") as f:
        f.write(data)
    cmd = [HARNESS, "--in", tmp + ".in", "--out", tmp + ".out"]
    if marks:
        cmd += ["--marks", tmp + ".marks"]
    if cycles:
        cmd += ["--cycles", str(cycles)]
    cmd.append(elf_path)
    try:
        r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=timeout_s)
        if r.returncode != 0:
            raise SimError("simavr run of %s failed: %s" % (os.path.basename(elf_path), r.stderr.strip()))
        with open(tmp + ".out", "rb") as f:
            out = f.read()
        mk = []
        if marks:
            with open(tmp + ".marks") as f:
                mk = parse_marks(f.read())
        return out, mk, r.stderr
    finally:
        for ext in (".in", ".out", ".marks"):
            try:
                os.remove(tmp + ext)
            except OSError:
                pass


class PtyBoard:
    """The simulated board on a pseudo-terminal, opened with pyserial (context manager).

    The harness waits for the first byte from us before it starts the AVR (pyserial flushes input
    on open), and exits when we close the port."""

    def __init__(self, elf_path, baud=115200, timeout_s=2.0):
        self.elf_path = elf_path
        self.baud = baud
        self.timeout_s = timeout_s
        self.proc = None
        self.serial = None
        self.port = None

    def open(self):
        import serial  # pyserial: host-side dependency only
        if not os.path.exists(HARNESS):
            raise SimError("simavr harness not built: run `make avr-build`")
        if not os.path.exists(self.elf_path):
            raise SimError("firmware %s not built: run `make avr-build`" % self.elf_path)
        self.proc = subprocess.Popen([HARNESS, "--pty", self.elf_path], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        line = ""
        for _ in range(20):   # simavr's ELF loader chats on stdout first
            line = self.proc.stdout.readline().strip()
            if line.startswith("PTY ") or not line:
                break
        if not line.startswith("PTY "):
            err = self.proc.stderr.read() if self.proc.poll() is not None else ""
            self.close()
            raise SimError("simavr harness did not open a pty (%s%s)" % (line, err))
        self.port = line[4:]
        self.serial = serial.Serial(self.port, self.baud, timeout=self.timeout_s)
        return self

    def close(self):
        if self.serial is not None:
            try:
                self.serial.close()
            except Exception:
                pass
            self.serial = None
        if self.proc is not None:
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
            for s in (self.proc.stdout, self.proc.stderr):
                if s:
                    s.close()
            self.proc = None

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()


def symbol(elf, name):
    """Address of a symbol in the ELF's data space (avr-nm prints 0x8000xx for SRAM)."""
    out = subprocess.run(["avr-nm", elf], stdout=subprocess.PIPE, text=True, check=True).stdout
    for line in out.splitlines():
        p = line.split()
        if len(p) == 3 and p[2] == name:
            return int(p[0], 16) & 0xFFFF
    raise SimError("symbol %s not in %s" % (name, elf))
