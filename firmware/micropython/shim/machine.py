"""A `machine` module for CPython and for the MicroPython VM under node (neither has one).

It is the board as the firmware sees it, with just enough behaviour to run the real drivers:

- ``Pin``: levels, IRQs (``_drive(level)`` fires the handler on a matching edge), a scripted
  echo for ``time_pulse_us`` (``_script_pulse``), a log of output edges with their times, and a
  hook on every output edge (``Pin._watch``: the peripheral models of host/pinboard.py);
- ``I2C``: a bus of register-level fake devices (``I2C.attach(addr, device)``); a missing address
  raises ``OSError(ENODEV)`` like the real ports;
- ``UART``: a byte pipe (``_inject`` bytes the far end sends, ``_take`` what the board wrote);
- ``PWM``: remembers ``freq`` and ``duty_ns``;
- ``WDT``: counts feeds and reports ``expired(now)``; the host's virtual board and the tests check it;
- the clock: the real monotonic clock by default (the host's virtual board runs in real time);
  tests call ``set_clock(FakeClock())`` for deterministic time, and ``time_pulse_us`` and the
  ``sleep_us`` of the fake advance it.

Only what the firmware uses is here, with the ports' names and signatures (keyword-only where
the ports' are; tests/test_shim_api.py compares every name with the rp2 and esp32 stubs); an
unknown argument raises like the real port would. What only the tests use is listed there.
"""
_TICKS_PERIOD = 1 << 30          # MicroPython ports wrap ticks_us at 2**30
_TICKS_MASK = _TICKS_PERIOD - 1
_TICKS_HALF = _TICKS_PERIOD >> 1


def _ticks_diff(a, b):
    """Signed a - b on the 2**30 wrap (as time.ticks_diff)."""
    return ((a - b + _TICKS_HALF) & _TICKS_MASK) - _TICKS_HALF


def _ticks_add(a, delta):
    return (a + delta) & _TICKS_MASK


class FakeClock:
    """Deterministic clock: time only moves when told to (``advance_us``, ``sleep_us``)."""

    def __init__(self, start_us=0):
        self.now_us = start_us   # unwrapped microseconds since the fake boot

    def ticks_us(self):
        return self.now_us & _TICKS_MASK

    def ticks_ms(self):
        return (self.now_us // 1000) & _TICKS_MASK

    def ticks_diff(self, a, b):
        return _ticks_diff(a, b)

    def ticks_add(self, a, delta):
        return _ticks_add(a, delta)

    def advance_us(self, us):
        self.now_us += us

    def sleep_us(self, us):
        if us > 0:
            self.now_us += us

    def sleep_ms(self, ms):
        if ms > 0:
            self.now_us += ms * 1000


class RealClock:
    """The running port's clock: time.ticks_* on MicroPython, perf_counter on CPython."""

    def __init__(self):
        import time
        self._time = time
        if hasattr(time, "ticks_us"):
            self.ticks_us = time.ticks_us
            self.ticks_ms = time.ticks_ms
            self.sleep_us = time.sleep_us
            self.sleep_ms = time.sleep_ms
        else:
            self._t0 = time.perf_counter()

    def ticks_us(self):
        return int((self._time.perf_counter() - self._t0) * 1000000) & _TICKS_MASK

    def ticks_ms(self):
        return int((self._time.perf_counter() - self._t0) * 1000) & _TICKS_MASK

    def ticks_diff(self, a, b):
        return _ticks_diff(a, b)

    def ticks_add(self, a, delta):
        return _ticks_add(a, delta)

    def sleep_us(self, us):
        if us > 0:
            self._time.sleep(us / 1000000)

    def sleep_ms(self, ms):
        if ms > 0:
            self._time.sleep(ms / 1000)


_clock = RealClock()


def set_clock(clock):
    """Install the clock every shim object reads (a FakeClock in tests). Returns it."""
    global _clock
    _clock = clock
    return clock


def get_clock():
    return _clock


# ------------------------------------------------------------------------------------------ Pin

class Pin:
    IN = 0
    OUT = 1
    OPEN_DRAIN = 2
    PULL_UP = 1
    PULL_DOWN = 2
    IRQ_FALLING = 4
    IRQ_RISING = 8

    _all = {}   # pin id -> last Pin made on it (tests reach pins through Pin.get(id))
    _EDGE_LOG = 8
    _watch = None   # test side: called as _watch(pin, level) on every output edge (host/pinboard.py)

    def __init__(self, id, mode=-1, pull=-1, *, value=None):
        if isinstance(id, bool) or not isinstance(id, (int, str)):
            raise ValueError("invalid pin %r" % (id,))
        self.id = id
        self.mode = mode
        self.pull = pull
        self._level = 0 if value is None else (1 if value else 0)
        self._handler = None
        self._trigger = 0
        self._pulses = []      # scripted (wait_us, width_us) for time_pulse_us
        self.edges = []        # the last _EDGE_LOG output edges: (t_us unwrapped, level)
        self.rises = 0         # rising output edges since made
        self.irq_calls = 0
        Pin._all[id] = self

    @staticmethod
    def get(id):
        return Pin._all[id]

    def init(self, mode=-1, pull=-1, *, value=None):
        self.mode = mode
        self.pull = pull
        if value is not None:
            self.value(value)

    def value(self, v=None):
        if v is None:
            return self._level
        v = 1 if v else 0
        if v != self._level:
            if v:
                self.rises += 1
            if len(self.edges) >= Pin._EDGE_LOG:
                self.edges = self.edges[1:]
            self.edges.append((_clock.now_us if hasattr(_clock, "now_us") else 0, v))
            self._level = v
            if Pin._watch is not None:
                Pin._watch(self, v)
        self._level = v

    def __call__(self, v=None):
        return self.value(v)

    def on(self):
        self.value(1)

    def off(self):
        self.value(0)

    def irq(self, handler=None, trigger=IRQ_FALLING | IRQ_RISING, *, hard=False):
        self._handler = handler
        self._trigger = trigger
        return self

    # --- test side
    def _drive(self, level):
        """The outside world sets the pin's level; a matching edge calls the IRQ handler."""
        level = 1 if level else 0
        old = self._level
        self._level = level
        if self._handler is None or old == level:
            return
        if (level and self._trigger & Pin.IRQ_RISING) or (not level and self._trigger & Pin.IRQ_FALLING):
            self.irq_calls += 1
            self._handler(self)

    def _script_pulse(self, wait_us, width_us):
        """Next time_pulse_us on this pin: the pulse starts after wait_us and lasts width_us
        (width_us=None: it never ends; wait_us=None: it never starts)."""
        self._pulses.append((wait_us, width_us))


def time_pulse_us(pin, pulse_level, timeout_us=1000000):
    """As machine.time_pulse_us: -2 if no pulse started within timeout_us, -1 if it did not end
    within timeout_us, else its width. The fake clock advances by the time waited."""
    if not pin._pulses:
        _clock.sleep_us(timeout_us)
        return -2
    wait_us, width_us = pin._pulses.pop(0)
    if wait_us is None or wait_us > timeout_us:
        _clock.sleep_us(timeout_us)
        return -2
    _clock.sleep_us(wait_us)
    if width_us is None or width_us > timeout_us:
        _clock.sleep_us(timeout_us)
        return -1
    _clock.sleep_us(width_us)
    return width_us


# ------------------------------------------------------------------------------------------ I2C

_ETIMEDOUT = 110   # errno.ETIMEDOUT
_ENODEV = 19


class I2C:
    """A bus of fake devices. A device is any object with ``read(reg, n) -> bytes`` and
    ``write(reg, data)``; either may raise OSError to model a bus fault."""

    _devices = {}   # (bus id, addr) -> device
    # test switch: an absent device holds the bus (no pull-ups, SDA stuck) until the transfer's
    # timeout, then OSError(ETIMEDOUT), instead of an immediate NACK (ENODEV)
    stall_when_absent = False

    @classmethod
    def attach(cls, addr, device, id=None):
        cls._devices[(id, addr)] = device

    @classmethod
    def detach_all(cls):
        cls._devices = {}

    def __init__(self, id=-1, *, scl=None, sda=None, freq=400000, timeout=50000):
        self.id = id
        self.scl = scl
        self.sda = sda
        self.freq = freq
        self.timeout = timeout     # us, per transfer
        self.transactions = 0
        self.stalled_us = 0        # time spent waiting on an absent device (stall_when_absent)

    def _dev(self, addr):
        d = I2C._devices.get((self.id, addr)) or I2C._devices.get((None, addr))
        if d is None:
            if I2C.stall_when_absent and hasattr(_clock, "advance_us"):
                raise OSError(_ETIMEDOUT)     # _held() charges the transfer's timeout
            raise OSError(_ENODEV)
        self.transactions += 1
        return d

    def scan(self):
        return sorted(set([a for (i, a) in I2C._devices if i is None or i == self.id]))

    def _held(self, e):
        # a device raising ETIMEDOUT held the bus (SDA low) for the whole transfer timeout
        if e.args and e.args[0] == _ETIMEDOUT and hasattr(_clock, "advance_us"):
            _clock.advance_us(self.timeout)
            self.stalled_us += self.timeout

    def readfrom_mem_into(self, addr, memaddr, buf, *, addrsize=8):
        try:
            data = self._dev(addr).read(memaddr, len(buf))
        except OSError as e:
            self._held(e)
            raise
        for i in range(len(buf)):
            buf[i] = data[i]

    def readfrom_mem(self, addr, memaddr, nbytes, *, addrsize=8):
        try:
            return bytes(self._dev(addr).read(memaddr, nbytes))
        except OSError as e:
            self._held(e)
            raise

    def writeto_mem(self, addr, memaddr, buf, *, addrsize=8):
        try:
            self._dev(addr).write(memaddr, bytes(buf))
        except OSError as e:
            self._held(e)
            raise


# ----------------------------------------------------------------------------------------- UART

class UART:
    """Byte pipe. The board reads what the far end sent (``_inject``) and writes to ``tx``.
    ``UART.get(id)`` is the last UART made on that id (how a test reaches the firmware's)."""

    _all = {}

    @staticmethod
    def get(id):
        return UART._all[id]

    def __init__(self, id, baudrate=9600, bits=8, parity=None, stop=1, *, tx=None, rx=None, rxbuf=256, txbuf=256,
                 timeout=0):
        UART._all[id] = self
        self.id = id
        self.baudrate = baudrate
        self.tx_pin = tx
        self.rx_pin = rx
        self.rxbuf = rxbuf
        self.txbuf = txbuf
        self._rx = bytearray()
        self.tx = bytearray()
        self.rx_dropped = 0

    def init(self, baudrate=9600, bits=8, parity=None, stop=1, *, tx=None, rx=None, rxbuf=None, txbuf=None,
             timeout=None):
        self.baudrate = baudrate

    def any(self):
        return len(self._rx)

    def read(self, n=-1):
        if not self._rx:
            return None
        if n is None or n < 0:
            n = len(self._rx)
        out = bytes(self._rx[:n])
        self._rx = self._rx[n:]      # (MicroPython's bytearray has no slice deletion)
        return out

    def readinto(self, buf, n=-1):
        if not self._rx:
            return None
        if n is None or n < 0 or n > len(buf):
            n = len(buf)
        n = min(n, len(self._rx))
        buf[0:n] = self._rx[:n]
        self._rx = self._rx[n:]
        return n

    def write(self, data):
        self.tx.extend(data)
        return len(data)

    # --- test side
    def _inject(self, data):
        """Bytes arriving from the far end; beyond rxbuf they are lost, as in the port's ring."""
        room = self.rxbuf - len(self._rx)
        if len(data) > room:
            self.rx_dropped += len(data) - room
            data = data[:room]
        self._rx.extend(data)

    def _take(self):
        out = bytes(self.tx)
        self.tx = bytearray()
        return out


# ------------------------------------------------------------------------------------------ PWM

class PWM:
    _all = {}   # pin id -> last PWM made on it

    @staticmethod
    def get(pin_id):
        return PWM._all[pin_id]

    def __init__(self, pin, *, freq=0, duty_u16=None, duty_ns=None):
        PWM._all[getattr(pin, "id", pin)] = self
        self.pin = pin
        self._freq = freq
        self._duty_ns = 0 if duty_ns is None else duty_ns
        if duty_u16 is not None and freq:
            self._duty_ns = duty_u16 * 1000000000 // (65535 * freq)
        self.deinited = False

    def freq(self, f=None):
        if f is None:
            return self._freq
        self._freq = f

    def duty_ns(self, ns=None):
        if ns is None:
            return self._duty_ns
        self._duty_ns = ns

    def duty_u16(self, d=None):
        if d is None:
            return self._duty_ns * 65535 * self._freq // 1000000000 if self._freq else 0
        self._duty_ns = d * 1000000000 // (65535 * self._freq)

    def deinit(self):
        self.deinited = True


# ------------------------------------------------------------------------------------------ WDT

class WDT:
    """Watchdog. Real hardware resets the chip when not fed within ``timeout`` ms; here
    ``expired()`` says whether that would have happened (the virtual board then restarts)."""

    instances = []

    def __init__(self, *, id=0, timeout=5000):
        if timeout <= 0:
            raise ValueError("WDT timeout must be > 0 ms")
        self.timeout_ms = timeout
        self.feeds = 0
        self._last = _clock.ticks_us()
        WDT.instances.append(self)

    def feed(self):
        self.feeds += 1
        self._last = _clock.ticks_us()

    def expired(self):
        return _ticks_diff(_clock.ticks_us(), self._last) > self.timeout_ms * 1000


# ------------------------------------------------------------------------------------- the rest

class ResetRequested(Exception):
    """machine.reset() on the shim: the caller (virtual board, test) decides what a reset means."""


def reset():
    raise ResetRequested("machine.reset()")


def soft_reset():
    raise ResetRequested("machine.soft_reset()")


PWRON_RESET = 1
WDT_RESET = 3
_reset_cause = PWRON_RESET


def reset_cause():
    return _reset_cause


def freq(hz=None):
    return 125000000


def unique_id():
    return b"SHIM0001"


def idle():
    pass


SHIM = True   # code may check `getattr(machine, "SHIM", False)`
