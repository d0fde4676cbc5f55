"""`bs2sim://` — a pyserial port whose other end is a virtual BASIC Stamp, in this process.

URL: ``bs2sim://[NAME][?option&option...]``

* ``NAME``: ports opened with the same non-empty name in one process share one Stamp, so a
  program flashed through one open is still there for the next (EEPROM is non-volatile).
* ``instant``: no wire timing (default: bytes paced at the model's baud, EEPROM writes 5 ms).
* ``model=BS2sx``: the module to be (default BS2).
* ``fault=SPEC``: fault injection, repeatable (see `stampgen virtual-stamp --help`).
* ``eeprom=FILE``: load the EEPROM from FILE at first open and save it after every download,
  so separate processes (`flash`, then `monitor`) see the same Stamp.
* ``image=FILE``: start with a program already in EEPROM (any input `flash` accepts).
* ``robot=SPEC``: a simulated Boe-Bot on the pins, ``ideal``, ``random:SEED`` or a TOML file
  (as `simulate --robot`); ``world=W`` the world it is in (default: an empty floor).
* ``speed=N``: the program (and the robot) run N times faster than the wall clock (default 1).

Unlike a pseudo-terminal this port carries DTR and BREAK, so the Stamp sees the real reset
sequence.  DSR follows RTS, like the DSR-RTS loopback on Parallax boards (not with the noecho
fault, which stands for an unplugged cable).
"""

from __future__ import annotations

import threading
import time
import urllib.parse
from pathlib import Path

from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from stampgen.bridge import protocol
from stampgen.bridge.virtual import (
    BOOT_WINDOW_S,
    Faults,
    ProgramRunner,
    VirtualStamp,
    default_runner,
    eeprom_from_packets,
)
from stampgen.errors import StampgenError, UsageError


def parse_url(url: str) -> tuple[str, dict[str, list[str]]]:
    """Split a bs2sim URL into (name, options); raise SerialException on unknown options."""
    parts = urllib.parse.urlsplit(url)
    if parts.scheme.lower() != "bs2sim":
        raise SerialException(f"expected a bs2sim:// URL, got {url!r}")
    options = urllib.parse.parse_qs(parts.query, keep_blank_values=True)
    allowed = {"instant", "model", "fault", "eeprom", "image", "robot", "world", "speed"}
    unknown = sorted(set(options) - allowed)
    if unknown:
        raise SerialException(
            f"{url}: unknown option {unknown[0]!r} (allowed: {', '.join(sorted(allowed))})"
        )
    return (parts.netloc + parts.path).strip("/"), options


def make_stamp(
    options: dict[str, list[str]],
    *,
    now: float | None = None,
    boot_window_s: float = BOOT_WINDOW_S,
) -> VirtualStamp:
    """Build the Stamp a URL describes (shared by the pty and RFC 2217 servers' options).

    It powers up at `now`, by default once its image is loaded: tokenizing an `image=` source
    can take longer than the boot window on a busy machine, and a program that booted
    "during" the load would have its first output thrown away by the port's opening flush.
    """
    model = protocol.model_by_name(options["model"][-1]) if options.get("model") else protocol.BS2
    faults = Faults.parse(options.get("fault", []))
    eeprom: bytes | None = None
    on_download = None
    if options.get("image"):
        from stampgen.bridge import image

        loaded = image.load(options["image"][-1], stamp=model)
        eeprom = eeprom_from_packets(loaded.packets, model.eeprom_size)
    if options.get("eeprom"):
        path = Path(options["eeprom"][-1])
        if path.is_file():  # not a FIFO or a device such as /dev/zero: they are written only
            eeprom = path.read_bytes()

        def on_download(data: bytes, path: Path = path) -> None:
            from stampgen.files import write_atomic

            write_atomic(path, data)

    factory = default_runner
    if options.get("world") and not options.get("robot"):
        raise UsageError("world= needs robot=SPEC (a world without a robot has nothing in it)")
    if options.get("robot"):
        from stampgen.bridge.simrobot import parse_robot

        robot = parse_robot(options["robot"][-1], (options.get("world") or [None])[-1])

        def factory(image: bytes) -> ProgramRunner:
            return ProgramRunner(image, robot=robot)

    speed = 1.0
    if options.get("speed"):
        text = options["speed"][-1]
        try:
            speed = float(text)
        except ValueError:
            speed = 0.0
        if not 0.01 <= speed <= 1000:
            raise UsageError(f"speed={text!r}: a number from 0.01 to 1000")
    stamp = VirtualStamp(
        model,
        paced="instant" not in options,
        eeprom=eeprom,
        faults=faults,
        on_download=on_download,
        now=time.monotonic() if now is None else now,
        boot_window_s=boot_window_s,
        runner_factory=factory,
        speed=speed,
    )
    stamp.robot = robot if options.get("robot") else None
    return stamp


class StampRegistry:
    """The named virtual Stamps of this process: `bs2sim://NAME` opens the same one each time.

    pyserial builds a port from its URL alone, so what two opens of one name share has to live
    in the process; this object is that place, made explicit (one lock, a documented instance
    `stamps`) rather than a bare dict: scripts and tests look a Stamp up with `get` and start
    afresh with `forget` or `clear`. Unnamed ports (`bs2sim://`) are never kept.
    """

    def __init__(self) -> None:
        self._stamps: dict[str, VirtualStamp] = {}
        self._lock = threading.Lock()

    def open(self, name: str, options: dict[str, list[str]]) -> VirtualStamp:
        """The live Stamp called `name` (made from `options` if none is, or it was closed)."""
        with self._lock:
            stamp = self._stamps.get(name) if name else None
            if stamp is None or stamp.closed:
                stamp = make_stamp(options)
                if name:
                    self._stamps[name] = stamp
            return stamp

    def register(self, name: str, stamp: VirtualStamp) -> None:
        """Make `bs2sim://NAME` open `stamp` (a server hands its own Stamp to a port)."""
        with self._lock:
            self._stamps[name] = stamp

    def get(self, name: str) -> VirtualStamp | None:
        with self._lock:
            return self._stamps.get(name)

    def forget(self, name: str) -> None:
        """The next open of `name` makes a new Stamp (ports still open keep the old one)."""
        with self._lock:
            self._stamps.pop(name, None)

    def clear(self) -> None:
        with self._lock:
            self._stamps.clear()


#: the process's named virtual Stamps (see StampRegistry)
stamps = StampRegistry()


class Serial(SerialBase):
    """pyserial port object; its bytes go to and come from a VirtualStamp."""

    def open(self) -> None:
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        try:
            name, options = parse_url(self._port)
            stamp = stamps.open(name, options)
        except StampgenError as exc:
            raise SerialException(f"{self._port}: {exc.message}") from None
        self.stamp = stamp
        self._lock = threading.RLock()
        self._rx = bytearray()
        self.is_open = True
        self._reconfigure_port()
        if not self._dsrdtr:
            self._update_dtr_state()
        self.reset_input_buffer()

    def close(self) -> None:
        if self.is_open:
            with self._lock:
                if not self.stamp.closed:
                    self.stamp.set_dtr(False, time.monotonic())  # HUPCL drops DTR on close
                    self.stamp.set_break(False, time.monotonic())
            self.is_open = False

    def _reconfigure_port(self) -> None:
        """Line settings: the Stamp talks at its model's baud; another speed garbles its input."""
        if self.is_open:
            with self._lock:
                self.stamp.host_baud = int(self._baudrate)

    def _check(self) -> VirtualStamp:
        if not self.is_open:
            raise PortNotOpenError()
        if self.stamp.closed:
            raise SerialException(
                "read failed: the virtual Stamp's port was closed (device disconnected)"
            )
        return self.stamp

    def _pull(self, now: float) -> None:
        self._rx += self.stamp.poll(now)

    @property
    def in_waiting(self) -> int:
        with self._lock:
            self._check()
            self._pull(time.monotonic())
            return len(self._rx)

    def read(self, size: int = 1) -> bytes:
        """Block until `size` bytes are due or the timeout passes; sleeps to the exact due time."""
        start = time.monotonic()
        deadline = None if self._timeout is None else start + self._timeout
        while True:
            with self._lock:
                stamp = self._check()
                now = time.monotonic()
                self._pull(now)
                if len(self._rx) >= size or (deadline is not None and now >= deadline):
                    data = bytes(self._rx[:size])
                    del self._rx[:size]
                    return data
                wake = stamp.due_time(size - len(self._rx))
                if wake is None:
                    wake = stamp.next_wakeup(now)
            until = min(t for t in (wake, deadline, now + 0.05) if t is not None)
            time.sleep(max(0.0, until - time.monotonic()))

    def write(self, data: bytes) -> int:
        with self._lock:
            stamp = self._check()
            payload = bytes(data)
            stamp.receive(payload, time.monotonic())
            return len(payload)

    def reset_input_buffer(self) -> None:
        with self._lock:
            self._check()
            self.stamp.discard_output(time.monotonic())
            self._rx.clear()

    def reset_output_buffer(self) -> None:
        """Nothing is ever queued on the way out: writes reach the Stamp at once."""

    def _update_dtr_state(self) -> None:
        if self.is_open:
            with self._lock:
                self.stamp.set_dtr(bool(self._dtr_state), time.monotonic())

    def _update_break_state(self) -> None:
        if self.is_open:
            with self._lock:
                self.stamp.set_break(bool(self._break_state), time.monotonic())

    def _update_rts_state(self) -> None:
        """RTS only loops back to DSR."""

    @property
    def cts(self) -> bool:
        return False

    @property
    def dsr(self) -> bool:
        """The board's DSR-RTS loopback; gone with the cable (the noecho fault)."""
        return bool(self._rts_state) and not self.stamp.faults.no_echo

    @property
    def ri(self) -> bool:
        return False

    @property
    def cd(self) -> bool:
        return False
