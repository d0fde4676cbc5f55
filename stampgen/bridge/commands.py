"""What the bridge's CLI commands do, once click has parsed their options."""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import click

from stampgen.bridge import ports as ports_mod
from stampgen.bridge import protocol
from stampgen.bridge.session import ProgressBar, Timeouts
from stampgen.errors import StampgenError, UsageError
from stampgen.files import read_input, refuse_same_file
from stampgen.report import Reporter
from stampgen.verbosity import detail, quiet, say, verbose


def _note(text: str) -> None:
    say(f"stampgen: {text}")  # -q drops notes, never warnings


def _trace(enabled: bool):  # type: ignore[no-untyped-def]
    return Reporter.click(tracing=True).trace if enabled else None


def _device(port: str | None, directive: str | None = None) -> str:
    device = ports_mod.choose_port(port, directive=directive)
    if directive and device == directive:
        _note(f"port {device} from the program's {{$PORT {directive}}} directive")
    advice = ports_mod.port_advice(device)
    if advice:
        _note(advice)
    return device


def _typed(param: str) -> bool:
    """Whether the option was typed (a project file's default serves many programs)."""
    ctx = click.get_current_context(silent=True)
    return ctx is None or ctx.get_parameter_source(param) == click.core.ParameterSource.COMMANDLINE


def _check_stamp_directive(stamp: str, named: str, origin: str) -> None:
    """--stamp for a source: its {$STAMP} directive decides, so a different one is refused."""
    if stamp.lower() != named.lower():
        raise UsageError(f"--stamp {stamp}: {origin} names its own module, {{$STAMP {named}}}; "
                         "--stamp is for images and packets files (drop it, or change the "
                         "directive)")
    _note(f"note: --stamp {stamp} is not needed: {origin}'s {{$STAMP {named}}} names the module")


def _port_directive(source: str) -> str | None:
    """The source's own `{$PORT COMn}` (the Parallax editor's), used when nothing else names one."""
    from stampgen.pbasic.directives import read_directives

    try:
        text = Path(source).read_bytes().decode("latin-1")
        number = read_directives(text).port
    except (OSError, StampgenError):  # already read and compiled by image.load: cannot happen
        return None
    return None if number is None else f"COM{number}"


def _stamp(name: str | None) -> protocol.Model | None:
    return protocol.model_by_name(name) if name else None


def flash(
    program: str,
    port: str | None,
    monitor: bool,
    stamp: str | None,
    slot: int,
    retries: int,
    id_timeout: float,
    packet_timeout: float,
    no_progress: bool,
    trace: bool,
    raw: bool,
    duration: float | None,
    no_echo: bool,
    until: str | None = None,
) -> None:
    from stampgen.bridge import image, session
    from stampgen.bridge.monitor import run_monitor
    from stampgen.bridge.transport import SerialLink

    wanted = _until_bytes(until)
    loaded = _load(program, stamp)  # a bad file fails before the port is touched
    if stamp and loaded.kind == "source" and _typed("stamp"):
        _check_stamp_directive(stamp, loaded.model.name, loaded.origin)
    problem = image.undecodable(loaded)
    if problem:  # still the user's image to flash (a real BS2 may know better than our VM)
        _note(f"warning: {loaded.origin}: the virtual BS2 cannot decode this image "
              f"({problem}); flashing it anyway")
    if slot and not loaded.model.slots:
        raise UsageError(
            f"--slot {slot}: the {loaded.model.name} has no program slots "
            "(slots 0-7 are for the BS2e, BS2sx, BS2p, BS2pe and BS2px)"
        )
    device = _device(port, _port_directive(program) if loaded.kind == "source" else None)
    refuse_same_file(_port_outputs(device), [program])
    timeouts = Timeouts(id_s=id_timeout, packet_s=packet_timeout, attempts=retries)
    bar = ProgressBar(enabled=not (no_progress or quiet()))

    def progress(packets: int, total_packets: int, sent: int, total_bytes: int) -> None:
        bar(packets, total_packets, sent, total_bytes)
        if verbose():  # -v: one line per packet, after the bar's line
            bar.done()
            detail(f"stampgen: packet {packets}/{total_packets} echoed and acknowledged "
                   f"({sent}/{total_bytes} bytes)")

    with SerialLink(device, trace=_trace(trace)) as link:
        try:
            result = session.flash_on(
                link, loaded, slot=slot, timeouts=timeouts, progress=progress, note=_note
            )
        finally:
            bar.done()
        say(
            f"flashed {len(loaded.packets)} packets ({loaded.size} bytes) of {loaded.origin} "
            f"to the {result.identity.describe()} on {device} in {result.seconds:.2f} s "
            f"(download {result.download_seconds:.2f} s); every packet acknowledged"
        )
        if not result.signed_off:
            _note("the sign-off byte 0x00 was not echoed; the program may not have started")
        if monitor:
            _note("DEBUG output follows (Ctrl-] quits)")
            run_monitor(
                link, raw=raw, duration=duration, echo=not no_echo, stdin=_stdin(), until=wanted
            )


def _load(program: str, stamp: str | None):  # type: ignore[no-untyped-def]
    """image.load; a source that does not compile is reported as `stampgen tokenize` does
    (FILE:LINE:COL: error N: text, the line and a caret), exit code 1."""
    from stampgen.bridge import image
    from stampgen.pbasic import PBasicError

    try:
        return image.load(program, _stamp(stamp))
    except PBasicError as err:
        from stampgen.pbasic.tool import format_error

        try:
            source = image.source_text(Path(program).read_bytes())
        except OSError:
            source = ""  # gone since: the first line alone
        click.echo(format_error(program, source, err), err=True)
        from stampgen.cli_errors import exit_code

        sys.exit(exit_code(err))


def identify(port: str | None, retries: int, id_timeout: float, trace: bool,
             as_json: bool = False) -> None:
    from stampgen.bridge import session

    device = _device(port)
    identity = session.identify(
        device,
        timeouts=Timeouts(id_s=id_timeout, attempts=retries),
        trace=_trace(trace),
        note=_note,
    )
    if as_json:
        click.echo(json.dumps({"port": device, "model": identity.model.name,
                               "variant": identity.variant, "firmware": identity.version,
                               "reply": identity.reply}))
        return
    click.echo(
        f"{identity.variant} firmware {identity.version} on {device} (reply 0x{identity.reply:02X})"
    )


def list_ports(show_all: bool, as_json: bool = False) -> None:
    found = ports_mod.list_ports(include_all=show_all)
    if as_json:
        click.echo(json.dumps([{"device": p.device, "description": p.description,
                                "vid": p.vid, "pid": p.pid, "manufacturer": p.manufacturer,
                                "likely_stamp": p.likely} for p in found]))
        return
    if not found:
        click.echo("no serial ports found", err=True)
        return
    for port in found:
        click.echo(ports_mod.describe(port))
    if any(p.likely for p in found):
        say("(* = likely Stamp adapter: Parallax board or FTDI)")


def monitor(
    port: str | None,
    raw: bool,
    duration: float | None,
    no_echo: bool,
    reset: bool,
    stamp: str = "BS2",
    csv_path: str | None = None,
    record: str | None = None,
    hold_input: float = 1.5,
    until: str | None = None,
) -> None:
    from stampgen.bridge.monitor import run_monitor
    from stampgen.bridge.transport import SerialLink

    wanted = _until_bytes(until)
    baud = protocol.model_by_name(stamp).baud  # DEBUG runs at the download speed (protocol.md 7)
    refuse_same_file([("--csv", csv_path)], [record, port])
    if record and csv_path is None:
        _note(f"warning: --record {record} is only read with --csv FILE (ignored)")
    pos_per_cm = _position_unit(record) if record else None  # bad record: fail before the port
    device = _device(port)
    with contextlib.ExitStack() as stack:
        tap = None
        if csv_path is not None:
            tap, rows = _telemetry_tap(stack, csv_path, pos_per_cm)
        link = stack.enter_context(SerialLink(device, baud=baud))
        if reset:
            link.pulse_reset()
        if sys.stdout.isatty():
            _note(f"monitoring {device} at {baud} baud (Ctrl-] quits)")
        try:
            run_monitor(
                link,
                raw=raw,
                duration=duration,
                echo=not no_echo,
                stdin=_stdin(),
                tap=tap,
                hold_input=hold_input,  # opening the port (or --reset) restarted the Stamp
                until=wanted,
            )
        finally:
            if csv_path is not None:
                _note(f"{rows()} telemetry rows written to {csv_path}")


def _port_outputs(device: str) -> list[tuple[str, str | None]]:
    """The files a port writes: a bs2sim:// URL's eeprom=FILE, saved after every download."""
    if not device.lower().startswith("bs2sim:"):
        return []
    from stampgen.bridge.urlhandler.protocol_bs2sim import parse_url

    try:
        _, options = parse_url(device)
    except Exception:  # noqa: BLE001 (a bad URL is reported when the port opens)
        return []
    return [("the port's eeprom=", path) for path in options.get("eeprom", [])]


def _until_bytes(until: str | None) -> bytes:
    """--until TEXT as the bytes the Stamp would send (the Debug Terminal's latin-1)."""
    if until is None:
        return b""
    if not until:
        raise UsageError("--until: the text is empty (give the output to wait for)")
    try:
        return until.encode("latin-1")
    except UnicodeEncodeError:
        raise UsageError(
            f"--until {until!r}: a Stamp sends bytes 0-255; the text has a character beyond "
            "latin-1"
        ) from None


def _position_unit(record: str) -> float | None:
    """The firmware's position unit from its build record (NAME.json), for x_cm / y_cm columns."""
    from stampgen.sim.telemetry import position_unit

    try:
        data = json.loads(read_input(record).decode("utf-8"))
    except ValueError as exc:
        raise StampgenError(f"{record}: not a build record (bad JSON: {exc})") from None
    if not isinstance(data, dict) or position_unit(data) is None:
        raise StampgenError(f"{record}: not a stampgen build record (no units.position_per_cm)")
    return position_unit(data)


def _telemetry_tap(
    stack: contextlib.ExitStack, csv_path: str, pos_per_cm: float | None
) -> tuple[Callable[[bytes], None], Callable[[], int]]:
    """Open the CSV log and return (a tap for run_monitor, the count of rows written so far)."""
    from stampgen.sim.telemetry import CsvRecorder

    try:
        out = stack.enter_context(open(csv_path, "w", encoding="utf-8", newline=""))
    except OSError as exc:
        raise StampgenError(f"{csv_path}: cannot write ({exc.strerror})") from None
    recorder = CsvRecorder(out, pos_per_cm=pos_per_cm)
    start = time.monotonic()

    def tap(data: bytes) -> None:
        recorder.feed(data, t_s=time.monotonic() - start)

    return tap, lambda: recorder.rows


def _stdin():  # type: ignore[no-untyped-def]
    try:
        return sys.stdin.buffer
    except AttributeError:
        return None


def virtual_stamp(
    use_pty: bool,
    rfc2217: str | None,
    instant: bool,
    model: str,
    faults: Sequence[str],
    eeprom: str | None,
    image_path: str | None,
    link: str | None,
    boot_window: float | None = None,
    force: bool = False,
    idle_timeout: float = 120.0,
    robot: str | None = None,
    world: str | None = None,
    speed: float = 1.0,
) -> None:
    from stampgen.bridge import servers
    from stampgen.bridge.urlhandler import protocol_bs2sim
    from stampgen.bridge.virtual import BOOT_WINDOW_PTY_S, BOOT_WINDOW_S

    if use_pty == bool(rfc2217):
        raise UsageError("give exactly one of --pty or --rfc2217 [HOST:]PORT")
    if link and not use_pty:
        raise UsageError("--link PATH needs --pty (an RFC 2217 server has no device to link)")
    address = None if use_pty else servers.parse_host_port(rfc2217 or "")
    refuse_same_file([("--eeprom", eeprom)], [image_path])  # each download would overwrite it
    options: dict[str, list[str]] = {"model": [model], "fault": list(faults)}
    if instant:
        options["instant"] = [""]
    if eeprom:
        options["eeprom"] = [eeprom]
    if image_path:
        options["image"] = [image_path]
    if world and not robot:
        raise UsageError("--world W needs --robot SPEC (the world the simulated robot is in)")
    if robot:
        options["robot"] = [robot]
    if world:
        options["world"] = [world]
    if speed != 1.0:
        options["speed"] = [repr(speed)]
    window = boot_window
    if window is None:
        window = BOOT_WINDOW_PTY_S if use_pty else BOOT_WINDOW_S
    stamp = protocol_bs2sim.make_stamp(options, boot_window_s=window)  # powered once loaded
    if address is None:
        servers.serve_pty(stamp, announce=_announce, say=say, link=link, force=force)
    else:
        # The RFC 2217 server talks to the Stamp through a bs2sim:// port object (DTR, BREAK).
        name = f"rfc2217-server-{os.getpid()}"
        protocol_bs2sim.stamps.register(name, stamp)
        servers.serve_rfc2217(
            f"bs2sim://{name}",
            address,
            announce=_announce,
            say=say,
            idle_timeout=idle_timeout,
        )


def _announce(text: str) -> None:
    print(text, flush=True)
