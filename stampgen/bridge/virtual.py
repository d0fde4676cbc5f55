"""The virtual BASIC Stamp: the firmware's side of the download protocol, with no I/O.

`VirtualStamp` is driven by timestamped events (bytes received, DTR, BREAK, a reset seen on a
pseudo-terminal) and produces timestamped bytes for the host: the hardware echo, the
identification replies, the ACKs and, once the downloaded program runs on the virtual BS2
(`stampgen.vm.Machine`), its DEBUG output.  Three front ends share it: the in-process
`bs2sim://` pyserial handler, the pseudo-terminal server and the RFC 2217 server.

Timing model (paced mode): a byte takes 10 bits / baud on the wire in each direction; the echo
of a received byte completes together with it; a reply byte follows the byte it answers; an ACK
follows the last packet byte after the modelled EEPROM write.  Instant mode sets all of these to
zero.  The state machine is protocol.md section 8's; where the sources fix nothing the choice is
named in a comment.
"""

from __future__ import annotations

import enum
import heapq
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from typing import Any

from stampgen.bridge import errors
from stampgen.bridge.protocol import BS2, PACKET_SIZE, Model, bs2_challenge_reply, model_by_name

#: 24LC16B page write: a few ms; 5 ms is the usual datasheet maximum (protocol.md 6 has no figure).
EEPROM_WRITE_S = 0.005
#: Choice: after a reset without BREAK (power-up, DTR pulse alone) the program runs if no ID byte
#: comes within this window.
BOOT_WINDOW_S = 0.3
#: On a pty no BREAK is visible, so every reset looks like one without BREAK: wait longer for a
#: downloader's first ID byte (hosts pause up to ~200 ms after the reset, protocol.md 2).
BOOT_WINDOW_PTY_S = 1.0
#: Choice: once identification has begun but no sign-off came (stampbc sends none, after a
#: download or after an identify-only session), run the program once the line is idle this long.
SIGNOFF_IDLE_S = 2.0
#: Choice: a gap this long inside an 18-byte packet abandons it (protocol.md 8 suggests ~1 s).
PACKET_GAP_S = 1.0
#: What a reset reflects onto the host's line with the `garbage` fault (break residue, collisions).
GARBAGE = bytes([0x00, 0x30, 0xFF, 0x00, 0xF8, 0x80, 0x00, 0x30, 0xE0, 0x00, 0xFC, 0x3C])

FAULT_HELP = (
    "noecho (nothing comes back), noreply (echo only), model=NAME (answer as another model), "
    "nak1[@N] / nak2[@N] (NAK packet N, default 1), noack[@N] (echo packet N but no ACK), "
    "garbage[=COUNT] (stray bytes after every reset, default 3), close[@N] (the port vanishes "
    "when packet N arrives)"
)


@dataclass(frozen=True)
class Faults:
    """Fault injection for tests; all off by default."""

    no_echo: bool = False
    no_reply: bool = False
    model: str | None = None
    nak: int | None = None
    nak_at: int = 1
    no_ack_at: int | None = None
    garbage: int = 0
    close_at: int | None = None

    @classmethod
    def parse(cls, specs: Iterable[str]) -> Faults:
        """Parse fault specs like 'nak2@3', 'garbage=5', 'model=BS2sx' (see FAULT_HELP)."""
        faults = cls()
        for raw in specs:
            for spec in filter(None, (s.strip().lower() for s in raw.split(","))):
                faults = _parse_one(faults, spec)
        return faults


def _parse_one(faults: Faults, spec: str) -> Faults:
    name, _, arg = spec.partition("@")
    key, _, value = name.partition("=")

    def number(text: str, default: int, what: str) -> int:
        if not text:
            return default
        if not text.isdigit() or int(text) < 1:
            raise errors.BridgeValueError(
                f"fault {spec!r}: {what} must be a positive number", value=spec
            )
        return int(text)

    if key == "noecho" and not value and not arg:
        return replace(faults, no_echo=True)
    if key == "noreply" and not value and not arg:
        return replace(faults, no_reply=True)
    if key == "model" and value and not arg:
        return replace(faults, model=model_by_name(value).name)
    if key in ("nak1", "nak2") and not value:
        return replace(faults, nak=int(key[-1]), nak_at=number(arg, 1, "the packet number"))
    if key == "noack" and not value:
        return replace(faults, no_ack_at=number(arg, 1, "the packet number"))
    if key == "garbage" and not arg:
        return replace(faults, garbage=number(value, 3, "the byte count"))
    if key == "close" and not value:
        return replace(faults, close_at=number(arg, 1, "the packet number"))
    raise errors.BridgeValueError(f"unknown fault {spec!r}; allowed: {FAULT_HELP}", value=spec)


class State(enum.Enum):
    WAIT_ID = "waiting for identification"
    WAIT_VERSION = "waiting for the version request"
    WAIT_SLOT = "waiting for the slot byte"
    WAIT_PKT = "downloading"
    RUNNING = "running"
    MUTE = "mute until reset"
    CLOSED = "port closed"


class ProgramRunner:
    """Runs an EEPROM image on the virtual BS2 and collects its DEBUG bytes (pin 16)."""

    def __init__(self, eeprom: bytes, robot: Any = None) -> None:
        """`robot`: a `stampgen.bridge.simrobot.SimulatedRobot` to put on the pins, or None."""
        from stampgen.vm import Machine  # the VM engineer's; ImportError means "not yet"
        from stampgen.vm.devices import Device

        out: list[tuple[float, int, int]] = []

        class _DebugTap(Device):
            def serial(self, t_us: float, pin: int, byte: int, baud: int) -> None:
                if pin == 16:
                    out.append((t_us, byte, baud))

        self._out = out
        self.machine = Machine(bytes(eeprom))
        self.machine.attach(_DebugTap())
        if robot is not None:
            robot.attach(self.machine)
        self.error: str | None = None
        self.halted = False

    def advance(self, t_rel: float) -> list[tuple[float, int]]:
        """Run to `t_rel` seconds after program start; (completion time, byte) of DEBUG output."""
        if self.error is None and not self.halted:
            try:
                reason = self.machine.run(until_us=t_rel * 1e6)
                # END / STOP / CRASH: nothing more will happen until the next reset.
                self.halted = getattr(reason, "value", reason) in ("end", "stop", "crash")
            except Exception as exc:  # noqa: BLE001 - a crashing program must not kill the port
                self.error = f"{type(exc).__name__}: {exc}"
        done = [(t_us * 1e-6 + 10.0 / (baud or 9600), byte) for t_us, byte, baud in self._out]
        self._out.clear()
        return done

    def feed(self, t_rel: float, data: bytes) -> None:
        """DEBUGIN: bytes the host typed, delivered at `t_rel`."""
        self.advance(t_rel)
        if self.error is None:
            self.machine.feed_input(bytes(data))


def default_runner(eeprom: bytes) -> ProgramRunner | None:
    """A runner on stampgen.vm.Machine, or None while the VM has not landed (store only)."""
    try:
        return ProgramRunner(eeprom)
    except (ImportError, AttributeError, NotImplementedError, TypeError):
        return None


RunnerFactory = Callable[[bytes], "ProgramRunner | None"]


class VirtualStamp:
    """A BS2-family module behind its serial port (see the module doc for the timing model)."""

    def __init__(
        self,
        model: Model = BS2,
        *,
        paced: bool = True,
        eeprom: bytes | None = None,
        faults: Faults | None = None,
        version: int = 0x10,
        eeprom_write_s: float = EEPROM_WRITE_S,
        boot_window_s: float = BOOT_WINDOW_S,
        runner_factory: RunnerFactory = default_runner,
        on_download: Callable[[bytes], None] | None = None,
        on_close: Callable[[], None] | None = None,
        now: float = 0.0,
        speed: float = 1.0,
    ) -> None:
        self.faults = faults or Faults()
        if self.faults.model:
            model = model_by_name(self.faults.model)
        self.model = model
        self.version = version  # BS2 version byte (BCD); other models answer with their ID char
        self.byte_time = 10.0 / model.baud if paced else 0.0
        self.eeprom_write_s = eeprom_write_s if paced else 0.0
        self.boot_window_s = boot_window_s
        size = model.eeprom_size * max(1, model.slots)
        self.eeprom = bytearray(size)
        if eeprom is not None:
            self.eeprom[: len(eeprom)] = eeprom[:size]
        self.runner_factory = runner_factory
        #: the program's clock runs `speed` times the wall clock's (a simulated robot's
        #: minutes-long procedure in seconds); the download protocol's timing is not scaled
        self.speed = speed
        self.robot: Any = None  #: the simulated robot on the pins (make_stamp's robot=)
        self.on_download = on_download
        self.on_close = on_close
        self.packets_received: list[bytes] = []
        self.log: list[str] = []
        self._out: list[tuple[float, int, int]] = []  # heap of (time, seq, byte)
        self._seq = 0
        self._rx_free = now
        self.dtr = False
        self.break_on = False
        self.runner: ProgramRunner | None = None
        self.program_start = 0.0
        self.runner_error: str | None = None
        self._to_run: bytes | None = None  # image whose machine starts at the next _update
        self._early_input: list[tuple[float, int]] = []  # DEBUGIN bytes that came before it
        self._t0 = now
        self.host_baud: int | None = None  # the host's line speed, when the front end knows it
        self._dirty = False
        self._last_rx = now
        self._power_up(now)

    # ---- events from the front end ------------------------------------------------------------
    def reset(self, now: float) -> None:
        """ATN pulse (or a reset seen on a pty): stop the program, wait for identification."""
        self._update(now)
        if self.state is State.CLOSED:
            return
        self._commit_download(now)  # a download without sign-off (SBL) still changed EEPROM
        self._out.clear()
        self.runner = None
        self.runner_error = None
        self._to_run = None
        self._early_input = []
        self.state = State.WAIT_ID
        self.reset_time = now
        self.break_seen = self.break_on
        self._id_index = 0
        self._packet = bytearray()
        self._last_rx = now
        self._slot = 0
        self._download_count = 0
        self._written = 0
        self._dirty = False
        self._rx_free = now
        self.log.append(f"{now - self._t0:.3f} reset")
        self._garbage_due = self.faults.garbage > 0
        self._baud_warned = False

    def set_dtr(self, level: bool, now: float) -> None:
        """DTR drives ATN through a capacitor (Board of Education): a rising edge resets."""
        if level and not self.dtr:
            self.dtr = True
            self.reset(now)
        self.dtr = level

    def set_break(self, on: bool, now: float) -> None:
        """BREAK on SIN at boot means 'host wants to talk'.  The echo resistor reflects it too:
        one character time into the break the host's UART reads a 0x00 with a framing error
        (IDE#194), well before the flush that ends the host's reset sequence (protocol.md 2)."""
        self._update(now)
        if on and not self.break_on:
            if self.state not in (State.WAIT_ID, State.CLOSED):
                # Choice (lenient): a BREAK alone also restarts into the download monitor, so a
                # host that forgets DTR still gets in; a real BS2 needs the ATN pulse as well.
                self.reset(now)
            self.break_seen = True
            if not self.faults.no_echo and self.state is not State.CLOSED:
                self._emit(now + self.byte_time, 0x00)
        self.break_on = on

    def receive(self, data: bytes, now: float) -> None:
        """Bytes from the host, arriving at `now` (paced: each one completes a byte time later)."""
        for byte in data:
            done = max(now, self._rx_free) + self.byte_time
            self._rx_free = done
            self._update(done)
            self._handle(byte, done)

    def poll(self, now: float) -> bytes:
        """Everything due for the host by `now` (runs the program up to `now` first)."""
        self._update(now)
        return self.take_due(now)

    def take_due(self, now: float) -> bytes:
        """What is due by `now`, without running the program."""
        out = bytearray()
        while self._out and self._out[0][0] <= now:
            out.append(heapq.heappop(self._out)[2])
        return bytes(out)

    def discard_output(self, now: float) -> None:
        """The host flushed its receive buffer: what is due by now is gone."""
        self.poll(now)

    def due_time(self, count: int) -> float | None:
        """When the `count`-th pending byte for the host will be complete (None: not scheduled)."""
        if count <= 0:
            return 0.0
        if len(self._out) < count:
            return None
        return heapq.nsmallest(count, self._out)[-1][0]

    def next_wakeup(self, now: float) -> float | None:
        """The next time something happens without input (output due, boot, program step)."""
        times = []
        if self._out:
            times.append(self._out[0][0])
        if self.state is State.WAIT_ID and not self.break_seen and self._id_index == 0:
            times.append(self.reset_time + self.boot_window_s)
        if self._waiting_for_sign_off():
            times.append(self._last_rx + SIGNOFF_IDLE_S)
        if self.state is State.RUNNING and self._to_run is not None and self._echo_sent():
            times.append(now)
        runner = self.runner
        if self.state is State.RUNNING and runner is not None and runner.error is None:
            if not getattr(runner, "halted", False):
                times.append(now + 0.01)
        return min(times) if times else None

    @property
    def closed(self) -> bool:
        return self.state is State.CLOSED

    # ---- internals ------------------------------------------------------------------------------
    def _power_up(self, now: float) -> None:
        self.state = State.MUTE  # so that reset() has no earlier state to advance
        self.reset(now)
        self.log[-1] = f"{now - self._t0:.3f} power up"

    def _emit(self, t: float, byte: int) -> None:
        self._seq += 1
        heapq.heappush(self._out, (t, self._seq, byte))

    def _reply(self, t: float, byte: int) -> None:
        if not self.faults.no_reply:
            self._emit(t + self.byte_time, byte)

    def _update(self, now: float) -> None:
        """Time-driven transitions: boot without break, run after an idle end of download."""
        if self.state is State.WAIT_ID and not self.break_seen and self._id_index == 0:
            boot = self.reset_time + self.boot_window_s
            if now >= boot:
                self._start_program(boot)
        elif now >= self._last_rx + SIGNOFF_IDLE_S and self._waiting_for_sign_off():
            self._start_program(self._last_rx + SIGNOFF_IDLE_S)
        if self.state is State.RUNNING and self._to_run is not None and self._echo_sent():
            self._build_runner(now)
        if self.state is State.RUNNING and self.runner is not None:
            for t_rel, byte in self.runner.advance((now - self.program_start) * self.speed):
                self._emit(self.program_start + t_rel / self.speed, byte)
            if self.runner.error is not None and self.runner_error is None:
                self.runner_error = self.runner.error
                self.log.append(f"{now - self._t0:.3f} the program stopped: {self.runner.error}")

    def _waiting_for_sign_off(self) -> bool:
        """In the download monitor after a first ID byte was answered, between packets: the
        same idle rule ends an identify-only session and a download without sign-off."""
        state = self.state  # identity tests: this runs for every byte received
        if state is State.WAIT_PKT or state is State.WAIT_SLOT or state is State.WAIT_VERSION:
            return not self._packet  # inside a packet the gap rule applies (PACKET_GAP_S)
        return state is State.WAIT_ID and self._id_index > 0

    def _handle(self, byte: int, t: float) -> None:
        if self.state is State.CLOSED:
            return
        if self._garbage_due:  # fault: stray bytes reach the host after its flush, before the echo
            self._garbage_due = False
            for i in range(self.faults.garbage):
                self._emit(t - self.byte_time, GARBAGE[i % len(GARBAGE)])
        if not self.faults.no_echo:
            self._emit(t, byte)
        else:
            return  # unplugged: nothing reaches the firmware either
        if self.host_baud is not None and self.host_baud != self.model.baud:
            # The echo is a resistor, so it is exact at any speed; the firmware's UART is not.
            if not self._baud_warned:
                self._baud_warned = True
                self.log.append(
                    f"{t - self._t0:.3f} the host talks at {self.host_baud} baud, the "
                    f"{self.model.name} at {self.model.baud}: its bytes are garbled"
                )
            if self.state is not State.RUNNING:
                self.state = State.MUTE
            return
        if self._packet and t - self._last_rx > PACKET_GAP_S:
            self.log.append(f"{t - self._t0:.3f} gap inside a packet: mute")
            self._packet.clear()
            self.state = State.MUTE
        self._last_rx = t
        state = self.state
        if state is State.WAIT_ID:
            self._on_id_byte(byte, t)
        elif state is State.WAIT_VERSION:
            if byte == 0x00:
                self._reply(t, self.version)
                self.state = State.WAIT_PKT
            else:
                self.state = State.MUTE
        elif state is State.WAIT_SLOT:
            if byte < self.model.slots:
                self._slot = byte
                self.state = State.WAIT_PKT
            else:
                self.state = State.MUTE
        elif state is State.WAIT_PKT:
            self._on_download_byte(byte, t)
        elif state is State.RUNNING and self.runner is not None:
            self.runner.feed((t - self.program_start) * self.speed, bytes([byte]))
        elif state is State.RUNNING and self._to_run is not None:
            self._early_input.append((t, byte))  # DEBUGIN before the machine is built

    def _on_id_byte(self, byte: int, t: float) -> None:
        ids = self.model.id_bytes
        if self.faults.no_reply:
            return  # unpowered: the echo is all there is
        if byte == ids[self._id_index]:
            if self.model.slots == 0:
                self._reply(t, bs2_challenge_reply(byte))
                self._id_index += 1
                if self._id_index == len(ids):
                    self.state = State.WAIT_VERSION
            else:
                self._reply(t, ids[0])  # reply = ID char + minor version; we are v1.0, 40-pin
                self.state = State.WAIT_SLOT
        elif not self.break_seen and self._id_index == 0:
            self._start_program(t)  # choice: a stray byte at boot without break = normal boot
        else:
            self.log.append(f"{t - self._t0:.3f} unexpected ID byte 0x{byte:02X}: mute")
            self.state = State.MUTE

    def _on_download_byte(self, byte: int, t: float) -> None:
        if self._packet:
            self._packet.append(byte)
            if len(self._packet) == PACKET_SIZE:
                packet = bytes(self._packet)
                self._packet.clear()
                self._on_packet(packet, t)
        elif byte >= 0x80:
            self._packet.append(byte)
        elif byte == 0x00:
            self._start_program(t)
        else:
            self.log.append(
                f"{t - self._t0:.3f} byte 0x{byte:02X} where a packet should start: mute"
            )
            self.state = State.MUTE

    def _on_packet(self, packet: bytes, t: float) -> None:
        self._download_count += 1
        n = self._download_count
        f = self.faults
        if f.close_at == n:
            self.log.append(f"{t - self._t0:.3f} fault: port closes at packet {n}")
            self.state = State.CLOSED
            self._out.clear()
            if self.on_close is not None:
                self.on_close()
            return
        if f.no_ack_at == n:
            return
        if f.nak is not None and f.nak_at == n:
            ack = f.nak
        elif sum(packet) & 0xFF:
            ack = 0x01
        else:
            base = self._slot * self.model.eeprom_size + (packet[0] - 0x80) * 16
            self.eeprom[base : base + 16] = packet[1:17]
            self.packets_received.append(packet)
            self._written += 1
            self._dirty = True
            ack = 0x00
        write = self.eeprom_write_s if ack == 0 else 0.0
        self._reply(t + write, ack)

    def _commit_download(self, t: float) -> None:
        """EEPROM is written packet by packet; report (and persist) a finished download once."""
        if self._dirty:
            self._dirty = False
            self.log.append(f"{t - self._t0:.3f} {self._written} packets written to EEPROM")
            if self.on_download is not None:
                self.on_download(bytes(self.eeprom))

    def _start_program(self, t: float) -> None:
        """Sign-off (or boot): clear RAM by starting a fresh machine on the EEPROM image."""
        self._commit_download(t)
        self.state = State.RUNNING
        self.program_start = t
        # Choice (protocol.md 10, question 5): the slot just written runs; after a boot, slot 0.
        base = self._slot * self.model.eeprom_size
        image = bytes(self.eeprom[base : base + self.model.eeprom_size])
        self.runner = None
        self.runner_error = None
        # Built by _update once the host has the sign-off's echo: building the machine takes a
        # while (~0.1-0.5 s), and the echo is a resistor, it must not wait for the firmware.
        self._to_run = image if any(image) else None
        self.log.append(f"{t - self._t0:.3f} run")

    def _echo_sent(self) -> bool:
        """Has the host been given everything up to the program's start (the sign-off echo)?"""
        return not self._out or self._out[0][0] > self.program_start

    def _build_runner(self, now: float) -> None:
        image, self._to_run = self._to_run, None
        early, self._early_input = self._early_input, []
        assert image is not None
        try:
            self.runner = self.runner_factory(image)
        except Exception as exc:  # noqa: BLE001 - a real Stamp runs garbage too, silently
            self.runner_error = f"{type(exc).__name__}: {exc}"
            self.log.append(
                f"{now - self._t0:.3f} the program cannot run on the virtual BS2: {exc}"
            )
        if self.runner is not None:
            for t, byte in early:
                self.runner.feed((t - self.program_start) * self.speed, bytes([byte]))


def eeprom_from_packets(packets: Iterable[bytes], size: int = 2048) -> bytes:
    """The EEPROM a blank Stamp holds after receiving `packets` (used to preload images)."""
    eeprom = bytearray(size)
    for packet in packets:
        base = (packet[0] - 0x80) * 16
        eeprom[base : base + 16] = packet[1:17]
    return bytes(eeprom)
