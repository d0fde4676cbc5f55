"""Command line: parses options and delegates; no logic of its own lives here.

Each command imports its sub-package lazily so that `stampgen --help` starts fast.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from functools import wraps
from typing import Any, TypeVar

import click

from stampgen import __version__
from stampgen.errors import StampgenError, UsageError

F = TypeVar("F", bound=Callable[..., Any])


def expected_errors(fn: F) -> F:
    """Turn a StampgenError into one line on stderr and its exit code (no traceback)."""

    @wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except StampgenError as exc:  # the library's words and classes -> options, exit codes
            from stampgen import cli_errors

            click.echo(f"stampgen: error: {cli_errors.message(exc)}{_port_origin(exc)}",
                       err=True)
            sys.exit(cli_errors.exit_code(exc))
        except KeyboardInterrupt:
            click.echo("stampgen: interrupted", err=True)
            sys.exit(130)
        except OSError as exc:  # stdout/stderr failed (a closed pipe, a full disk): one line
            from stampgen.files import output_failed

            output_failed(exc)  # anything else is raised again: files are StampgenErrors

    return wrapper  # type: ignore[return-value]


def _port_origin(exc: StampgenError) -> str:
    """Where the port that failed to open came from, when the user did not type it."""
    from stampgen.bridge import errors as bridge_errors

    if not isinstance(exc, (bridge_errors.PortNotFound, bridge_errors.PortBusy,
                            bridge_errors.PortPermission)):
        return ""
    ctx = click.get_current_context(silent=True)
    if ctx is None or "port" not in ctx.params:
        return ""
    source = ctx.get_parameter_source("port")
    if source == click.core.ParameterSource.ENVIRONMENT:
        return f"; it came from STAMPGEN_PORT={ctx.params['port']} (--port overrides it)"
    if source == click.core.ParameterSource.DEFAULT_MAP:
        return f"; it came from stampgen.toml's port = {ctx.params['port']!r} (--port overrides it)"
    return ""


def _echo_errors(text: str) -> None:
    """Errors on stderr, whatever the verbosity."""
    click.echo(text, err=True)


def _echo_err(text: str) -> None:
    """A note or warning on stderr; -q/--quiet drops the notes, never a warning or an error."""
    from stampgen.verbosity import is_chatter, quiet

    if not (quiet() and is_chatter(text)):
        click.echo(text, err=True)


def _verbosity_options(command: click.Command) -> None:
    """-v/--verbose and -q/--quiet on `command` (every command gets them, see the end)."""
    from stampgen import verbosity

    def set_level(ctx: click.Context, param: click.Parameter, value: bool) -> None:
        if not value:
            return
        level = verbosity.VERBOSE if param.name == "verbose" else verbosity.QUIET
        other = ctx.meta.get("stampgen.verbosity")
        if other is not None and other != level:
            raise click.UsageError("give -v/--verbose or -q/--quiet, not both", ctx)
        ctx.meta["stampgen.verbosity"] = level
        verbosity.set_level(level)

    command.params += [
        click.Option(["-v", "--verbose"], is_flag=True, expose_value=False, is_eager=True,
                     callback=set_level, help="Say more on stderr where there is more to say "
                     "(flash: every packet; build: the full paths; emulate: the run's numbers)."),
        click.Option(["-q", "--quiet"], is_flag=True, expose_value=False, is_eager=True,
                     callback=set_level, help="Only results and errors: no notes, progress or "
                     "summary lines on stderr (warnings stay)."),
    ]


class _OneLineUsageError(click.UsageError):
    def show(self, file: Any = None) -> None:
        name = self.ctx.command_path if self.ctx is not None else "stampgen"
        click.echo(f"stampgen: error: {self.format_message()} (see `{name} --help`)",
                   file=file, err=True)


class OneLineErrors(click.Command):
    """A command whose option errors are one `stampgen: error:` line, exit 2, like the rest of
    its errors (click's own form is four lines: usage, hint, blank, error)."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        try:
            return super().parse_args(ctx, args)
        except click.UsageError as exc:
            raise _OneLineUsageError(exc.format_message(), ctx) from None


class StampgenGroup(click.Group):
    """The top-level group: it and every command report usage errors in one line."""

    command_class = OneLineErrors

    def main(self, *args: Any, **kwargs: Any) -> Any:
        try:
            return super().main(*args, **kwargs)
        except OSError as exc:  # click passes on all but EPIPE: e.g. `--help > /dev/full`
            from stampgen.files import output_failed

            output_failed(exc)
        except SystemExit:  # flush now: at shutdown a failure is "Exception ignored", exit 120
            try:
                sys.stdout.flush()
            except OSError as exc:
                from stampgen.files import output_failed

                output_failed(exc)
            raise

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        # plain `stampgen`: the help, not an error (but shell completion parses no args too)
        if not args and self.no_args_is_help and not ctx.resilient_parsing:
            click.echo(ctx.get_help())
            ctx.exit(0)
        try:
            return super().parse_args(ctx, args)
        except click.UsageError as exc:
            raise _OneLineUsageError(exc.format_message(), ctx) from None

    def resolve_command(
        self, ctx: click.Context, args: list[str]
    ) -> tuple[str | None, click.Command | None, list[str]]:
        try:
            return super().resolve_command(ctx, args)
        except click.UsageError as exc:
            raise _OneLineUsageError(exc.format_message(), ctx) from None


@click.group(
    cls=StampgenGroup,
    context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100},
)
@click.version_option(__version__, prog_name="stampgen")
@click.pass_context
def main(ctx: click.Context) -> None:
    """stampgen: firmware for the Boe-Bot's BASIC Stamp 2, from control law to robot.

    \b
    Typical session:
      stampgen build --k1 1 --k2 10     design gains and tables: firmware/path_k1_1_k2_10.bs2
      stampgen tokenize firmware/path_k1_1_k2_10.bs2 --map
                                         compile to the BS2's 2 KB EEPROM image
      stampgen emulate firmware/path_k1_1_k2_10.bs2
                                         run it on a virtual BS2, DEBUG output on stdout
      stampgen simulate firmware/path_k1_1_k2_10.bs2 --world square --plot run.png
                                         drive a simulated Boe-Bot with the exact image
      stampgen flash firmware/path_k1_1_k2_10.bs2 --monitor
                                         download to a real Stamp and watch its DEBUG

    Run `stampgen COMMAND --help` for each command's options. Defaults shared by a class or a
    robot go into a stampgen.toml project file (`stampgen config --help`).
    """
    from stampgen import project, verbosity

    verbosity.set_level(verbosity.NORMAL)  # until the command's -v/-q says otherwise
    try:
        ctx.default_map = project.project_defaults(main.commands)
    except StampgenError as exc:
        from stampgen import cli_errors

        click.echo(f"stampgen: error: {cli_errors.message(exc)}", err=True)
        sys.exit(cli_errors.exit_code(exc))


# ---- commands are registered below, one section per sub-package -----------------------------


# ---- the project file: stampgen.toml -----------------------------------------------------------
@main.command("config")
@click.option("--all", "show_all", is_flag=True, help="List every option of every command.")
@click.option("--json", "as_json", is_flag=True, help="Print the settings as one JSON object.")
@expected_errors
def config_cmd(show_all: bool, as_json: bool) -> None:
    """Show the settings in force and where each one comes from.

    \b
    stampgen reads defaults from the nearest stampgen.toml (this folder or a parent; or the file
    $STAMPGEN_PROJECT names, "none" for no file). The command line wins over the environment
    (STAMPGEN_PORT), the environment over the project file, the file over built-in defaults.

    \b
    Examples:
      stampgen config                 the shared settings (port, stamp, world, gains, ...)
      stampgen config --all --json    every option of every command
    """
    import json

    from stampgen import project

    path, rows = project.effective_settings(main.commands, show_all=show_all)
    if as_json:
        click.echo(json.dumps({"project_file": str(path) if path else None,
                               "settings": [{"command": r.command, "option": r.option,
                                             "value": r.value, "source": r.source}
                                            for r in rows]}, indent=2, default=str))
        return
    click.echo(f"project file: {path if path else 'none (no stampgen.toml here or above)'}")
    width = max((len(r.command) + len(r.option) + 1 for r in rows), default=10)
    for r in rows:
        shown = "(none)" if r.value is None else r.value
        click.echo(f"  {(r.command + ' ' + r.option):<{width}}  {str(shown):<22} {r.source}")


def _project_format_epilog() -> str:
    """The project file format, from stampgen/project.py's docstring, kept verbatim by click."""
    doc = sys.modules["stampgen.project"].__doc__ if "stampgen.project" in sys.modules else None
    if doc is None:
        from stampgen import project

        doc = project.__doc__ or ""
    body = doc.split("Project file format (TOML; every key is optional):")[1]
    body = body.split("Relative paths")[0].strip("\n")
    blocks = [b for b in body.split("\n\n") if b.strip()]
    return "Project file format (TOML; every key is optional):\n\n" + "\n\n".join(
        "\b\n" + "\n".join(line[4:] for line in b.splitlines()) for b in blocks)


config_cmd.epilog = _project_format_epilog()


# ---- bridge (issue 5): flash, identify, ports, monitor, virtual-stamp ------------------------
from stampgen.cli_errors import EXIT_CODES as _BRIDGE_EXIT_CODES  # noqa: E402 (tiny module)

_BRIDGE_CODES_HELP = "\b\nExit codes:\n" + "\n".join(
    f"  {code:>3}  {text}" for code, text in _BRIDGE_EXIT_CODES)
_MODELS = ["BS2", "BS2e", "BS2sx", "BS2p", "BS2pe", "BS2px"]


def _port_option(fn: F) -> F:
    return click.option(
        "--port", "-p", metavar="PORT",
        envvar="STAMPGEN_PORT", show_envvar=False,
        help="Serial port or pyserial URL: COM3, /dev/ttyUSB0, bs2sim://, rfc2217://HOST:PORT, "
             "socket://HOST:PORT. Default: $STAMPGEN_PORT, else stampgen.toml's port, else the "
             "program's {$PORT COMn}, else the only Parallax/FTDI adapter.",
    )(fn)  # type: ignore[return-value]


def _identify_options(fn: F) -> F:
    fn = click.option("--retries", type=click.IntRange(1, 20), default=3, show_default=True,
                      help="Identification rounds (each probes every model after a reset).")(fn)
    fn = click.option("--id-timeout", type=click.FloatRange(0.01, 10), default=0.25,
                      show_default=True, metavar="S",
                      help="Seconds to wait for each ID echo/reply.")(fn)
    fn = click.option("--trace", is_flag=True,
                      help="Print every byte sent and received, with timestamps (stderr).")(fn)
    return fn


def _monitor_options(fn: F) -> F:
    fn = click.option("--raw", is_flag=True,
                      help="Write the DEBUG bytes unchanged (no control-code handling).")(fn)
    fn = click.option("--duration", type=click.FloatRange(0), metavar="S",
                      help="Stop monitoring after S seconds (default: until Ctrl-]).")(fn)
    fn = click.option("--no-echo", is_flag=True,
                      help="Hide the hardware echo of the keys you type (DEBUGIN).")(fn)
    fn = click.option("--until", metavar="TEXT",
                      help="Stop once the Stamp's output contains TEXT (its bytes as sent: a "
                           "CR is $'\\r' in bash); with --duration, exit 50 if it did not "
                           "come in time.")(fn)
    return fn


@main.command("flash", epilog=_BRIDGE_CODES_HELP)
@click.argument("program", type=click.Path(dir_okay=False))
@_port_option
@click.option("--monitor", "-m", is_flag=True, help="Show the program's DEBUG output afterwards.")
@click.option("--stamp", type=click.Choice(_MODELS, case_sensitive=False),
              help="Target model of an image file (sources name it in {$STAMP}). Default BS2.")
@click.option("--slot", type=click.IntRange(0, 7), default=0, show_default=True,
              help="Program slot on multi-slot models (BS2e/sx/p/pe/px).")
@click.option("--packet-timeout", type=click.FloatRange(0.05, 30), default=1.0,
              show_default=True, metavar="S",
              help="Seconds of silence that fail a packet while its echo and ACK come back.")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
@_identify_options
@_monitor_options
@expected_errors
def flash_cmd(**options: Any) -> None:
    """Download PROGRAM to a BASIC Stamp and start it.

    PROGRAM is PBASIC source (.bs2: tokenized, its {$STAMP} directive must match the Stamp), a
    packets file (`stampgen tokenize --packets FILE`, or a stampbc .tok: 18-byte packets end to
    end), a 2048-byte EEPROM image (.bin: all 128 blocks are sent) or a corpus .json.

    \b
    The Stamp is reset (DTR pulse inside a BREAK), identified (model and firmware, retried),
    each packet is sent and must come back echoed and acknowledged, then the 0x00 sign-off
    starts the program. Success is reported only when every packet was acknowledged.
    An image or packets file the virtual BS2 cannot decode is still flashed (it is yours),
    after a one-line warning.  A source that does not compile is reported as tokenize does.

    \b
    Examples:
      stampgen flash firmware/path_k1_1_k2_10.bs2 --monitor
      stampgen flash examples/hello.bs2 --port /dev/ttyUSB0
      stampgen flash examples/hello.bs2 --port bs2sim://    # a virtual Stamp in this process
      STAMPGEN_PORT=COM4 stampgen flash examples/hello.bs2
    """
    from stampgen.bridge import commands

    commands.flash(**options)


@main.command("identify", epilog=_BRIDGE_CODES_HELP)
@_port_option
@_identify_options
@click.option("--json", "as_json", is_flag=True,
              help="Print the identity (model, variant, firmware, reply) as one JSON object.")
@expected_errors
def identify_cmd(**options: Any) -> None:
    """Reset the Stamp and report its model and firmware version.

    \b
    Probes the BS2 ('B','S','2', version request), then the BS2e, BS2sx, BS2p, BS2pe and BS2px,
    each after its own reset, and signs off so the Stamp runs its program again.

    \b
    Examples:
      stampgen identify --port /dev/ttyUSB0
      stampgen virtual-stamp --rfc2217 4000      # in another terminal
      stampgen identify --port rfc2217://127.0.0.1:4000 --trace
    """
    from stampgen.bridge import commands

    commands.identify(**options)


@main.command("ports")
@click.option("--all", "show_all", is_flag=True,
              help="Also list macOS /dev/tty.* twins and Bluetooth ports.")
@click.option("--json", "as_json", is_flag=True, help="Print the ports as one JSON list.")
@expected_errors
def ports_cmd(show_all: bool, as_json: bool) -> None:
    """List serial ports with description and VID:PID; likely Stamp adapters marked '*'.

    \b
    A '*' marks a Parallax board or an FTDI adapter (VID 0403); when exactly one is present,
    --port may be omitted everywhere.

    \b
    Examples:
      stampgen ports
      stampgen ports --all --json
    """
    from stampgen.bridge import commands

    commands.list_ports(show_all, as_json)


@main.command("monitor", epilog=_BRIDGE_CODES_HELP)
@_port_option
@_monitor_options
@click.option("--reset", is_flag=True, help="Restart the Stamp's program first (DTR pulse).")
@click.option("--stamp", type=click.Choice(_MODELS, case_sensitive=False), default="BS2",
              show_default=True,
              help="The module on the port: sets the line speed (BS2px 19200, others 9600).")
@click.option("--csv", "csv_path", type=click.Path(dir_okay=False), metavar="FILE",
              help="Also record the firmware's telemetry lines (build --telemetry N) as CSV rows "
                   "in FILE, flushed as they arrive; t_s is seconds since the monitor started.")
@click.option("--record", type=click.Path(dir_okay=False), metavar="NAME.json",
              help="With --csv: the firmware's build record, to add positions in cm.")
@click.option("--hold-input", type=click.FloatRange(0, 60), default=1.5, show_default=True,
              metavar="S", help="Send stdin's bytes only S seconds after the port opened: a "
                                "just-reset Stamp takes a byte in its boot window for a "
                                "downloader's and drops it.")
@expected_errors
def monitor_cmd(**options: Any) -> None:
    """DEBUG terminal: show the Stamp's DEBUG output, send keystrokes for DEBUGIN.

    \b
    On a terminal the control codes act: CLS, HOME, CRSRXY, CRSRX/Y, cursor moves, CLREOL,
    CLRDN, BELL, BKSP, TAB, CR/LF.  Piped, CR becomes a newline and the rest is dropped;
    --raw writes the bytes unchanged.  Other control bytes (ESC, DEL, 16-31, ...) are shown as
    Unicode control pictures, never passed to your terminal; 128-255 as Windows-1252.  Ctrl-]
    quits.  Input piped into stdin is sent to the Stamp once the program runs (--hold-input).
    DTR is kept low, but Linux and macOS raise it for a moment when a port opens,
    which restarts the program on most boards (a pty virtual Stamp does the same); --reset
    restarts it on purpose.

    \b
    Examples:
      stampgen monitor --port /dev/ttyUSB0
      echo 42 | stampgen monitor --port /dev/pts/3 --duration 5
      stampgen build --telemetry 10              # firmware that reports its pose
      stampgen monitor --csv run.csv --record firmware/path_k1_1_k2_10_tlm_10.json
    """
    from stampgen.bridge import commands

    commands.monitor(**options)


@main.command("virtual-stamp")
@click.option("--pty", "use_pty", is_flag=True,
              help="Serve on a new pseudo-terminal; its path is printed on stdout (POSIX).")
@click.option("--rfc2217", metavar="[HOST:]PORT",
              help="Serve over RFC 2217 (carries DTR and BREAK); 127.0.0.1 unless HOST is given "
                   "([::1]:PORT for IPv6); port 0 picks a free one. The URL is printed on stdout.")
@click.option("--instant", is_flag=True, help="No wire timing (default: real 9600-baud pacing).")
@click.option("--stamp", "model", type=click.Choice(_MODELS, case_sensitive=False),
              default="BS2", show_default=True,
              help="Which module to be (as flash and monitor name it).")
@click.option("--model", "model_alias", type=click.Choice(_MODELS, case_sensitive=False),
              hidden=True, help="The old name of --stamp.")
@click.option("--fault", "faults", multiple=True, metavar="SPEC",
              help="Fault injection, repeatable: noecho, noreply, model=NAME, nak1[@N], nak2[@N], "
                   "noack[@N], garbage[=COUNT], close[@N].")
@click.option("--eeprom", type=click.Path(dir_okay=False), metavar="FILE",
              help="Keep the EEPROM in FILE (loaded at start, saved after every download).")
@click.option("--image", "image_path", type=click.Path(dir_okay=False),
              metavar="FILE", help="Start with this program in EEPROM (any input flash accepts).")
@click.option("--link", metavar="PATH", help="With --pty: also make PATH a symlink to the pty "
              "(refused if PATH exists, unless --force).")
@click.option("--force", is_flag=True, help="Let --link replace an existing file or symlink.")
@click.option("--idle-timeout", type=click.FloatRange(0), default=120, show_default=True,
              metavar="S", help="With --rfc2217: drop a client after S seconds with no traffic "
                                "either way (0: never).")
@click.option("--boot-window", type=click.FloatRange(0.01, 60), metavar="S",
              help="After a reset without BREAK, run the program if no ID byte came within S "
                   "seconds (default 1.0 on a pty, where BREAK is invisible; 0.3 otherwise).")
@click.option("--robot", metavar="SPEC",
              help="Put a simulated Boe-Bot on the pins: ideal, random:SEED or a TOML file "
                   "(as simulate --robot); the programs you flash drive it.")
@click.option("--world", metavar="W", help="With --robot: the world it is in (a bundled name or "
                                           "a file; default an empty floor).")
@click.option("--speed", type=click.FloatRange(0.01, 1000), default=1.0, show_default=True,
              metavar="N", help="Run the program (and the robot) N times faster than real time.")
@expected_errors
def virtual_stamp_cmd(**options: Any) -> None:
    """Serve a virtual BASIC Stamp 2 that speaks the download protocol, for any downloader.

    It echoes every byte, answers identification as a BS2 with firmware 1.0, checks each
    packet's checksum, writes its EEPROM, and after the sign-off runs the image on the virtual
    BS2, streaming DEBUG output back and taking DEBUGIN input.  On a pty (no DTR/BREAK) the
    host's receive flush is the reset signal (a pty has no DTR line: a downloader flushes
    its input right after it pulses DTR, so the flush stands for the pulse); the pty starts at
    9600 baud, raw, like a real adapter.

    \b
    RFC 2217 limits (the network is hostile): one client at a time, a second one is
    told "busy" and closed at once; a malformed or unknown telnet/RFC 2217 message is
    answered or dropped and logged as one line (10 per connection); a subnegotiation
    longer than 256 bytes is dropped unread; at most 64 KiB wait for a client that
    does not read before it is dropped, and --idle-timeout drops a silent one.

    \b
    Examples:
      stampgen virtual-stamp --pty                      # prints e.g. /dev/pts/7
      stampgen flash examples/hello.bs2 --port /dev/pts/7 --monitor
      stampgen virtual-stamp --rfc2217 4000             # --fault nak2@3 to test a NAK
      stampgen flash examples/hello.bs2 --port rfc2217://127.0.0.1:4000
      stampgen virtual-stamp --pty --robot random:7 --speed 20  # a robot on the pins: it
      stampgen calibrate --port /dev/pts/7 -o cal.toml  # says its pose and wheel turns at rest
    """
    from stampgen.bridge import commands

    alias = options.pop("model_alias")
    if alias is not None:  # --model, the old spelling: the same option
        typed = click.get_current_context().get_parameter_source("model")
        if typed == click.core.ParameterSource.COMMANDLINE and alias.lower() != \
                options["model"].lower():
            raise UsageError(f"--stamp {options['model']} and --model {alias} disagree "
                             "(--model is the old name of --stamp)")
        options["model"] = alias
    commands.virtual_stamp(**options)


# ---- virtual BS2 (stampgen.vm) ----------------------------------------------------------------


@main.command("emulate")
@click.argument("program", type=click.Path(dir_okay=False), metavar="PROGRAM")
@click.option("--max-time", type=click.FloatRange(min=0), default=None, metavar="SECONDS",
              help="Stop after this much virtual time (default 10; on a terminal, none).")
@click.option("--input", "input_text", metavar="TEXT",
              help=r"What DEBUGIN/SERIN 16 receives; escapes \r \n \t \\ \xHH are understood.")
@click.option("--input-file", type=click.Path(dir_okay=False), metavar="FILE",
              help="Take the DEBUGIN input bytes from FILE instead.")
@click.option("--trace", "trace_path", type=click.Path(dir_okay=False), metavar="FILE.csv",
              help="Write every pin event with its virtual time to FILE.csv (columns t_us, "
                   "pin, event = level|pulse|tone|serial|pwm, value, detail). Streamed; "
                   "FILE.csv appears when the run ends, after Ctrl-C the rows so far are kept "
                   "in FILE.csv.partial.")
@click.option("--stats", is_flag=True,
              help='Print {"statements", "virtual_s", "wall_s", ...} as one JSON line on stderr.')
@click.option("--fast", is_flag=True, help="Run flat out (the default unless on a terminal).")
@click.option("--speed", type=float, metavar="X",
              help="Run X virtual seconds per wall second (1 = real time, the terminal's "
                   "default).")
@click.option("--raw", is_flag=True,
              help="Write the DEBUG bytes unchanged (no control-code handling).")
@click.option("--json", "as_json", is_flag=True,
              help="After the run, print one JSON object (keys below) instead of streaming DEBUG.")
@click.option("--reference", is_flag=True,
              help="Run on the slow step-by-step reference interpreter instead (one "
                   "instruction at a time, nothing compiled; DEBUG, pins, LET, jumps, "
                   "READ/WRITE only), to check a surprising result.")
@expected_errors
def emulate_cmd(program: str, max_time: float | None, input_text: str | None,
                input_file: str | None, trace_path: str | None, stats: bool, fast: bool,
                speed: float | None, raw: bool, as_json: bool, reference: bool) -> None:
    """Run a program on the virtual BS2; DEBUG output goes to stdout as it is produced.

    PROGRAM is PBASIC source (tokenized first), a 2048-byte EEPROM image, or a corpus JSON file.
    The program runs until END/STOP, until --max-time seconds of virtual time, or until it
    waits for more input than was given. Time is virtual: a PAUSE 1000 takes no wall time.
    Exit status 0 in those cases (a note on stderr says which), 1 for a program that cannot
    be decoded or tokenized or that crashes by WRITEing over its code, 2 for bad options.

    \b
    On a terminal it is the Debug Terminal: real time (--fast, --speed X), the keyboard is
    DEBUGIN (unless --input is given), no time limit, Ctrl-] or Ctrl-C stops; DEBUG's control
    codes act as in `stampgen monitor` (CLS, HOME, CRSRXY, BKSP, TAB, CR as a new line).
    Piped, CR ends a line and the other control codes are dropped; --raw keeps the bytes.
    Other control bytes are shown as placeholders; 128-255 as Windows-1252 characters.

    \b
    --json prints one object per run: program; reason (end, stop, time, input, crash);
    virtual_s (virtual time at the stop); statements; wall_s; statements_per_s; crash (the
    message, or null); debug (the DEBUG output as a pipe shows it, or with --raw the bytes
    as Latin-1 characters); debug_bytes (how many bytes DEBUG sent).

    \b
    Examples:
      stampgen emulate firmware/path_k1_1_k2_10.bs2 --max-time 2
      stampgen emulate examples/hello.bs2 --input '42\\r' --stats
      stampgen emulate firmware/path_k1_1_k2_10.bs2 --max-time 2 --trace pins.csv
      stampgen emulate examples/hello.bs2 --input '7\\r' --raw | xxd   # the exact DEBUG bytes
    """
    from stampgen.vm import cli as vm_cli

    vm_cli.emulate_command(program, max_time, input_text, input_file, trace_path, stats,
                           raw=raw, fast=fast, speed=speed, as_json=as_json,
                           reference=reference)


@main.command("disasm")
@click.argument("program", type=click.Path(dir_okay=False), metavar="PROGRAM")
@click.option("--items", is_flag=True,
              help="Also show each instruction's raw postfix items and its size in bits.")
@expected_errors
def disasm_cmd(program: str, items: bool) -> None:
    """List the decoded program of an image or source, with bit addresses.

    Shows the start address, the GOSUB return slots and every instruction reachable from the
    start, as the virtual BS2 decodes it: the tool to debug the tokenizer and the VM.
    PROGRAM is PBASIC source, a 2048-byte EEPROM image or a corpus JSON file.

    \b
    Examples:
      stampgen disasm firmware/path_k1_1_k2_10.bs2
      stampgen tokenize examples/hello.bs2 -o hello.bin && stampgen disasm hello.bin --items
    """
    from stampgen.vm import cli as vm_cli

    vm_cli.disasm_command(program, items)


# ---- PBASIC tokenizer (stampgen.pbasic) -------------------------------------------------------


@main.command("tokenize")
@click.argument("sources", nargs=-1, required=True, metavar="SRC.bs2...",
                type=click.Path(dir_okay=False))
@click.option("-o", "--output", metavar="IMAGE.bin", type=click.Path(dir_okay=False),
              help="Where to write the 2048-byte EEPROM image (one SRC only). "
                   "Default: SRC with the suffix .bin.")
@click.option("--output-dir", metavar="DIR", type=click.Path(file_okay=False),
              help="Write NAME.bin and NAME.tok (the download packets) for each SRC into DIR.")
@click.option("--packets", metavar="FILE", type=click.Path(dir_okay=False),
              help="Also write the 18-byte download packets, joined, to FILE (one SRC only).")
@click.option("--map", "show_map", is_flag=True,
              help="Print a memory map: the EEPROM (program, data, free) by 16-byte block, "
                   "and the RAM: words, bytes, nibs and bits used, and which register holds "
                   "them.")
@click.option("--json", "as_json", is_flag=True,
              help="Print one JSON object per SRC, one a line (keys below), instead of text.")
@expected_errors
def tokenize_cmd(sources: tuple[str, ...], output: str | None, output_dir: str | None,
                 packets: str | None, show_map: bool, as_json: bool) -> None:
    """Compile PBASIC for the BS2 into its EEPROM image, exactly as Parallax's tokenizer 1.30.

    A program that does not compile prints Parallax's error number and text with the line and a
    caret under the error, e.g.

    \b
      prog.bs2:5:8: error 141: Expected a constant, variable, unary operator, or '('
          x = 5 +
                 ^

    and the exit code is 1 (also when only one of several files fails).

    \b
    --json prints, for each SRC, one line: {"source", "ok", "module" (BS2, ...), "pbasic"
    (2.0 or 2.5), "eeprom_bytes" (used of 2048), "packets", "ram_bits" (used of 208),
    "debug" (uses DEBUG), "outputs" (files written), "error"}; "error" is null, or
    {"line", "column", "code", "message"} for a program that does not compile, or
    {"message"} for a file that cannot be read or written.

    \b
    Examples:
      stampgen tokenize firmware/path_k1_1_k2_10.bs2 --map
      stampgen tokenize examples/hello.bs2 -o hello.bin --packets hello.tok
      stampgen tokenize firmware/*.bs2 --output-dir build/
    """
    from stampgen.pbasic.tool import run_tokenize

    code = run_tokenize(sources, output, output_dir, packets, show_map,
                        echo=click.echo, echo_err=_echo_errors,
                        as_json=as_json)
    if code:
        sys.exit(code)


# ---- controller design, templates, build (stampgen.design) ------------------------------------


def _avoidance_options(prefix: str = "") -> Callable[[F], F]:
    """The eq. (5) options of `build`, also offered by `simulate --k1/--k2`: defined once."""

    def add(fn: F) -> F:
        fn = click.option(
            "--hold", type=int, default=4, show_default=True, metavar="CYCLES",
            help=f"{prefix}obstacle_avoidance: keep steering away for this many control cycles "
                 "(~46 ms each) after the IR last saw something, 1..15.")(fn)
        fn = click.option(
            "--d", "d", type=float, default=5.0, show_default=True, metavar="CM",
            help=f"{prefix}Eq. (5) obstacle distance d (obstacle_avoidance). Allowed [0, 500].")(fn)
        fn = click.option(
            "--fr", type=float, default=100.0, show_default=True, metavar="CM",
            help=f"{prefix}Eq. (5) virtual goal distance f_r (obstacle_avoidance). "
                 "Allowed (0, 500].")(fn)
        return fn

    return add


def _given_options() -> frozenset[str]:
    """The current command's parameters typed on the command line (a project file's defaults
    serve many templates, so they are not reported as unused)."""
    ctx = click.get_current_context()
    typed = click.core.ParameterSource.COMMANDLINE
    return frozenset(p.name for p in ctx.command.params
                     if p.name and ctx.get_parameter_source(p.name) == typed)


@main.command("build")
@click.option("--k1", type=float, default=1.0, show_default=True, metavar="GAIN",
              help="Distance gain of eq. (4), 1/s: v = k1 d cos(alpha). Allowed (0, 100].")
@click.option("--k2", type=float, default=10.0, show_default=True, metavar="GAIN",
              help="Bearing gain of eq. (4), 1/s: w = k2 alpha + k1 sin cos. Allowed [0, 100].")
@_avoidance_options()
@click.option("--target", type=(float, float), default=None, metavar="X Y",
              help="Goal in cm from the start pose (x ahead, y left), each within "
                   "-500..500. Default: 100 50.")
@click.option("--waypoints", type=click.Path(dir_okay=False), metavar="FILE",
              help="Goals to visit in order: lines of 'x y' in cm ('#' comments) or JSON "
                   "[[x, y], ...]. Instead of --target.")
@click.option("--template", "template", default="path_following", show_default=True,
              metavar="NAME", help="Which template to render (see `stampgen templates`).")
@click.option("--calibration", type=click.Path(dir_okay=False), metavar="FILE",
              help="Your robot's measured numbers (TOML or JSON): wheels, servo curves, "
                   "T_exe. See `stampgen build --help-calibration`.")
@click.option("--telemetry", type=click.IntRange(0, 255), default=0, show_default=True,
              metavar="N", help="Send one telemetry line over DEBUG every N control cycles "
                                "(~46 ms each; 0 = off). Format: stampgen/design/telemetry.py.")
@click.option("--stop-radius", type=float, default=1.0, show_default=True, metavar="CM",
              help="Stop within this distance of the last goal. Allowed [0.5, 50].")
@click.option("--distance", type=float, default=100.0, show_default=True, metavar="CM",
              help="Run length of the straight_run utility. Allowed [1, 1000].")
@click.option("--name", default=None, metavar="NAME",
              help="Base name of the output files. Default: one made of the parameters, "
                   "so different designs never overwrite each other: path_k1_1_k2_10, "
                   "avoid_k1_1_k2_10_fr_100_d_5, path_k1_1_k2_10_to_80_-40, "
                   "straight_run_51cm, ...")
@click.option("-o", "--output", "output", default="firmware", show_default=True,
              type=click.Path(file_okay=True), metavar="DIR",
              help="Folder for NAME.bs2 and NAME.json (created if missing).")
@click.option("--json", "as_json", is_flag=True,
              help="Print the build record (JSON) on stdout instead of the summary.")
@click.option("--timing", type=click.Choice(["vm", "model"]), default="vm",
              show_default=True,
              help="Where T_exe of eq. (3) comes from: measured by running the program on the "
                   "virtual BS2 (starting from the statement model), or the model alone.")
@click.option("--help-calibration", is_flag=True, help="Show the calibration file format.")
@expected_errors
def build_cmd(k1: float, k2: float, fr: float, d: float, hold: int,
              target: tuple[float, float] | None,
              waypoints: str | None, template: str, calibration: str | None, telemetry: int,
              stop_radius: float, distance: float, name: str | None, output: str,
              as_json: bool, timing: str, help_calibration: bool) -> None:
    """Design the controller and render PBASIC firmware for the Boe-Bot's BASIC Stamp 2.

    Computes the fixed-point gains, the speed -> pulse tables and the eq. (3) loop period for
    your robot, renders the template, compiles it with the tokenizer (refusing anything that
    does not compile or does not fit 26 bytes of RAM / 2 KB of EEPROM) and writes DIR/NAME.bs2
    with DIR/NAME.json, the record of every number that went into it.

    \b
    Examples:
      stampgen build --k1 1 --k2 10          drive to (100, 50) cm: firmware/path_k1_1_k2_10.bs2
      stampgen build --k1 10 --k2 0 --target 80 -40 --name spiral   -> firmware/spiral.bs2
      stampgen build --template obstacle_avoidance --fr 100 --d 5 --telemetry 10
      stampgen build --waypoints examples/square.txt --calibration examples/mybot.toml -o out/
      stampgen build --template straight_run --distance 51 --json
      stampgen build --telemetry 10 --timing model       T_exe from the statement model only
    """
    from stampgen.design import cli as design_cli

    if help_calibration:
        click.echo(design_cli.calibration_help())
        return
    design_cli.build_command(k1=k1, k2=k2, fr=fr, d=d, hold=hold, target=target,
                             waypoints=waypoints,
                             template=template, calibration=calibration, telemetry=telemetry,
                             stop_radius=stop_radius, distance=distance, name=name,
                             output=output, as_json=as_json, timing=timing, echo=click.echo,
                             echo_err=_echo_err,
                             given=_given_options())


@main.command("templates")
@expected_errors
def templates_cmd() -> None:
    """List the firmware templates `stampgen build --template` can render.

    \b
    Example:
      stampgen templates
    """
    from stampgen.design.render import list_templates

    for info in list_templates():
        click.echo(f"{info.name:20s} {info.kind:11s} {info.summary}")


# ---- simulated Boe-Bot: simulate, sweep (stampgen.sim) ----------------------------------------


def _world_help() -> str:
    return "World file (TOML/JSON) or the name of a bundled world: square, square_obstacle, ..."


@main.command("simulate")
@click.argument("firmware", required=False, type=click.Path(dir_okay=False),
                metavar="[PROGRAM]")
@click.option("--world", "world", default="square", show_default=True, metavar="WORLD",
              help=_world_help())
@click.option("--max-time", type=float, default=60.0, show_default=True, metavar="S",
              help="Virtual seconds to run at most.")
@click.option("--trace", type=click.Path(dir_okay=False), metavar="FILE.csv",
              help="Write t, x, y, theta, both pulse widths and the IR readings per pass "
                   "(and the firmware's telemetry estimate, if it sends one).")
@click.option("--plot", type=click.Path(dir_okay=False), metavar="FILE.png",
              help="Draw the world, the run and the host float model's path: .png, .svg or "
                   ".pdf by the name's end (needs the 'plot' extra).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as one JSON object.")
@click.option("--k1", type=float, default=None, metavar="GAIN",
              help="Build firmware with these gains first (instead of PROGRAM).")
@click.option("--k2", type=float, default=None, metavar="GAIN", help="With --k1.")
@click.option("--template", default=None, metavar="NAME",
              help="With --k1/--k2: template to build. Default: obstacle_avoidance in a world "
                   "with obstacles, else path_following.")
@_avoidance_options("With --k1/--k2: ")
@click.option("--telemetry", type=click.IntRange(0, 255), default=0, show_default=True,
              metavar="N", help="With --k1/--k2: a telemetry line every N control cycles "
                                "(~46 ms each; 0 = off).")
@click.option("--stop-radius", type=float, default=None, metavar="CM",
              help="With --k1/--k2: the firmware's stop radius. Default: build's.")
@click.option("--calibration", type=click.Path(dir_okay=False), metavar="FILE",
              help="The robot model (servo curves, wheels) for the build and the simulation.")
@click.option("--noise", is_flag=True,
              help="Seeded imperfections: wheel speed spread, IR misses and false hits, "
                   "heading drift.")
@click.option("--seed", type=int, default=1, show_default=True, help="Seed for --noise.")
@click.option("--trim-left", type=float, default=0.0, show_default=True, metavar="UNITS",
              help="Move the simulated left servo's stop point (PULSOUT units).")
@click.option("--trim-right", type=float, default=0.0, show_default=True, metavar="UNITS",
              help="Move the simulated right servo's stop point (PULSOUT units).")
@click.option("--tau-ms", type=float, default=None, metavar="MS",
              help="Wheel speed lag time constant (default 60 ms).")
@click.option("--robot", "robot_spec", default="ideal", show_default=True, metavar="SPEC",
              help="The simulated robot: ideal (the model the firmware was built for), "
                   "random:SEED (one drawn from a population of real Boe-Bots) or FILE.toml.")
@click.option("--robots", type=int, default=None, metavar="N",
              help="Monte-Carlo: run on N drawn robots random:SEED.. (--seed); exit 1 unless "
                   "all succeed.")
@click.option("--min-success", type=float, default=None, metavar="F",
              help="With --robots: exit 0 when at least this fraction succeeds.")
@click.option("--help-world", is_flag=True, help="Show the world file format and the bundled "
              "worlds.")
@click.option("--help-robot", is_flag=True, help="Show the robot population and file format.")
@expected_errors
def simulate_cmd(firmware: str | None, world: str, max_time: float, trace: str | None,
                 plot: str | None, as_json: bool, k1: float | None, k2: float | None,
                 template: str | None, fr: float, d: float, hold: int, telemetry: int,
                 stop_radius: float | None,
                 calibration: str | None, noise: bool, seed: int, trim_left: float,
                 trim_right: float, tau_ms: float | None, help_world: bool, robot_spec: str,
                 robots: int | None, min_success: float | None, help_robot: bool) -> None:
    """Drive a simulated Boe-Bot with the exact firmware image on the virtual BS2.

    The image runs on the virtual BASIC Stamp with its pins wired to a simulated robot (servos
    on P13/P12, IR on P8/P9 and P2/P0, whiskers P5/P7, piezo P4) in WORLD. Time is virtual:
    60 s of driving take a fraction of a second. Prints whether the robot reached the target,
    when, how far off it ended, how close it came to obstacles and how often it touched one.
    Exit code: 0 only when the target was reached with no collision; 1 when the mission failed
    (not reached, collision, the program stopped or crashed; the last line says why); 2 for a
    usage error (bad option, unreadable world). The firmware's target is in its start frame,
    so build it for the world's target as seen from the world's start pose (that is what
    --k1/--k2 does).

    PROGRAM is PBASIC source (tokenized first; a build record NAME.json beside it gives the
    gains for the host model's path), a 2048-byte EEPROM image or a corpus JSON file.

    \b
    Times (all virtual time, in s): time_s when the robot reached the target; virtual_s how
    long the program ran; duration_s how long the robot's trace is (after END the robot
    coasts to rest). loop_period_ms is one pass of the servo loop (see docs/tour.md).

    \b
    Examples:
      stampgen simulate --k1 1 --k2 10 --world square --plot fig6.png
      stampgen simulate firmware/path_k1_1_k2_10.bs2 --world square --json
      stampgen simulate --k1 1 --k2 10 --world square_obstacle --trace run.csv
      stampgen simulate --k1 10 --k2 0 --noise --seed 3 --trim-left 5
      stampgen simulate --k1 1 --k2 10 --robot random:7   one real (imperfect) robot
      stampgen simulate --k1 1 --k2 10 --robots 50 --seed 1 --plot pop.png --json
      stampgen simulate --help-world                  the world file format
      stampgen simulate --help-robot                  the robot population and file format
    """
    from stampgen.sim import commands

    if help_world:
        click.echo(commands.world_help())
        return
    if help_robot:
        from stampgen.sim.population import help_text

        click.echo(help_text())
        return
    robot = commands.robot_model(calibration)
    params = commands.robot_params(seed, noise, trim_left, trim_right, tau_ms)
    truth = commands.robot_truth(robot_spec, noise, (trim_left, trim_right), tau_ms)
    if robots is not None and (truth is not None or trace):
        raise commands.UsageError("--robots draws its own robots: not with --robot or --trace")
    if min_success is not None and robots is None:
        raise commands.UsageError("--min-success goes with --robots N")
    fw = commands.resolve_firmware(firmware, k1, k2, world, template=template, fr=fr, d=d,
                                   hold=hold, telemetry=telemetry, stop_radius=stop_radius,
                                   robot=robot, calibration=calibration)
    if robots is not None:
        from stampgen.sim.montecarlo import population_command

        sys.exit(population_command(
            fw.image, fw.label, commands.mission_world(world), robots, seed, max_time=max_time,
            plot=plot, as_json=as_json, min_success=min_success, echo=click.echo,
            echo_err=_echo_err))
    out = commands.simulate_command(fw, world, max_time=max_time, trace=trace, plot=plot,
                                    as_json=as_json, robot=robot, params=params, echo=click.echo,
                                    echo_err=_echo_err, truth=truth)
    sys.exit(commands.mission_exit_code(out))


@main.command("sweep")
@click.option("--k1", "k1_spec", required=True, metavar="A:B:N",
              help="k1 values: N evenly spaced from A to B (or one value).")
@click.option("--k2", "k2_spec", required=True, metavar="A:B:N", help="k2 values, likewise.")
@click.option("--world", "worlds", multiple=True, metavar="WORLD",
              help=_world_help() + " Default: square. --firmware: repeat for several.")
@click.option("--firmware", "exact", is_flag=True,
              help="Build and run the exact firmware on the virtual BS2 for every point.")
@click.option("--robots", type=int, default=None, metavar="N",
              help="--firmware: on N drawn robots random:SEED.. (default: the ideal robot).")
@click.option("--seed", type=int, default=1, show_default=True, help="First robot's seed.")
@click.option("--jobs", type=int, default=None, metavar="N",
              help="--firmware: worker processes (default: all cores).")
@click.option("--executor", default="local", show_default=True, metavar="SPEC",
              help="--firmware: local, dask:local or dask://HOST:PORT ('cluster' extra).")
@click.option("--resume", is_flag=True,
              help="--firmware: continue the sweep in --csv, skipping its finished runs.")
@click.option("--max-time", type=float, default=60.0, show_default=True, metavar="S",
              help="Robot seconds per pair.")
@click.option("--period-ms", type=float, default=None, metavar="MS",
              help="Control cycle of the host model (how often it applies the law, passes A + "
                   "B of the firmware). Default: the firmware's, from a build.")
@click.option("--stop-radius", type=float, default=None, metavar="CM",
              help="The firmware's stop radius. Default: build's.")
@click.option("--calibration", type=click.Path(dir_okay=False), metavar="FILE",
              help="The robot model (wheel base, top speed).")
@click.option("--top", type=click.IntRange(1, 1000), default=10, show_default=True,
              help="How many of the fastest pairs to list.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as one JSON object.")
@click.option("--csv", "csv_path", type=click.Path(dir_okay=False), metavar="FILE.csv",
              help="Write one row per pair: k1, k2, reached, collided, time, errors.")
@click.option("--plot", type=click.Path(dir_okay=False), metavar="FILE.png",
              help="Map success and time to target over the grid: .png, .svg or .pdf by the "
                   "name's end (needs the 'plot' extra).")
@click.option("--verify", type=click.IntRange(0, 50), default=0, show_default=True, metavar="N",
              help="Build the best N pairs' firmware and re-run them on the virtual BS2.")
@expected_errors
def sweep_cmd(k1_spec: str, k2_spec: str, worlds: tuple[str, ...], exact: bool,
              robots: int | None, seed: int, jobs: int | None, executor: str, resume: bool,
              max_time: float, period_ms: float | None,
              stop_radius: float | None, calibration: str | None, top: int, as_json: bool,
              csv_path: str | None, plot: str | None, verify: int) -> None:
    """Run the host float model over a whole (k1, k2) grid at once.

    Every pair drives the paper's closed loop (eq. 4, with the firmware's wheel-speed
    saturation and control cycle) from the world's start to its target, all pairs together
    in one numpy run; in a world with obstacles it sees them with IR headlights and swerves by
    eq. (5), as the obstacle_avoidance firmware does. Success = within the world's tolerance of
    the target at the end without touching an obstacle or leaving the platform. --verify N
    then builds the N fastest pairs' firmware and runs each image on the virtual BS2 with the
    simulated robot. On a terminal, progress bars show on stderr.

    --firmware instead builds every point's firmware and runs it on the virtual BS2 for every
    robot (--robots N) and --world: one CSV row per run, in a canonical order, the same from
    any --jobs or --executor; --resume continues an interrupted --csv (README: "Sweeps on a
    cluster").

    \b
    Examples:
      stampgen sweep --k1 0.5:10:100 --k2 0:20:100 --world square --plot sweep.png
      stampgen sweep --k1 1:5:5 --k2 5:15:3 --verify 3
      stampgen sweep --k1 1 --k2 0:20:41 --csv k2.csv
      stampgen sweep --firmware --k1 0.5:5:4 --k2 0:20:3 --robots 3 --csv fw.csv
      stampgen sweep --firmware --k1 0.5:5:4 --k2 0:20:3 --robots 3 --csv fw.csv --resume
      stampgen sweep --firmware --k1 1:2:2 --k2 10 --world square_obstacle --executor dask:local
    """
    from stampgen.sim import commands

    robot = commands.robot_model(calibration)
    if exact or robots is not None or resume or jobs is not None or executor != "local":
        from stampgen.sim.fleet import fleet_command

        if not exact:
            raise commands.UsageError("--robots/--jobs/--executor/--resume go with --firmware")
        if verify or period_ms is not None:
            raise commands.UsageError("--firmware runs every point: no --verify or --period-ms")
        fleet_command(k1_spec, k2_spec, worlds or ("square",), robots=robots, seed=seed,
                      max_time=max_time, robot=robot, calibration=calibration,
                      stop_radius=stop_radius, jobs=jobs, executor=executor, resume=resume,
                      csv_path=csv_path, plot=plot, top=top, as_json=as_json, echo=click.echo,
                      progress=_terminal_progress())
        return
    if len(worlds) > 1:
        raise commands.UsageError("several --world need --firmware")
    world = worlds[0] if worlds else "square"
    commands.sweep_command(k1_spec, k2_spec, world, max_time=max_time, period_ms=period_ms,
                           stop_radius=stop_radius, robot=robot, calibration=calibration,
                           top=top, as_json=as_json, csv_path=csv_path, plot=plot,
                           verify=verify, echo=click.echo, progress=_terminal_progress())


@main.command("calibrate")
@click.option("--robot", "robot_spec", metavar="SPEC",
              help="Calibrate a simulated robot (random:SEED or FILE.toml; see simulate "
                   "--help-robot) instead of a real one.")
@_port_option
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              metavar="FILE.toml", help="The calibration file to write (build --calibration).")
@click.option("--seed", type=int, default=None,
              help="With --robot: seed of the simulated reading errors (default: the robot's).")
@expected_errors
def calibrate_cmd(robot_spec: str | None, port: str | None, output: str,
                  seed: int | None) -> None:
    """Measure a Boe-Bot step by step and write the calibration file build reads.

    Flashes a small program that drives the servos on command, then asks for what you see
    and measure: which widths leave each wheel still, wheel turns counted in 20 s at 18
    widths per servo (wheels off the floor), where a 12 s straight run ends (ruler) and how
    far a 10 s spin turns (degrees). It solves for each wheel's speed curve on the floor and
    the wheel base. With --robot the same procedure runs on a simulated robot whose
    "user" reads with realistic errors (ruler +-0.5 cm, angle +-3 degrees, turns to 1/8).

    \b
    Examples:
      stampgen calibrate --port /dev/ttyUSB0 -o mybot.toml
      stampgen calibrate --robot random:7 -o cal.toml
      stampgen build --calibration cal.toml --name cal7
      stampgen simulate firmware/cal7.bs2 --robot random:7
    """
    from stampgen.design.calibrate import calibrate_command

    calibrate_command(robot_spec, port, output, seed, say=lambda s: click.echo(s, err=True),
                      ask=lambda q: click.prompt(q, default="", show_default=False,
                                                 err=True))


def _terminal_progress() -> Callable[[int, str], Any] | None:
    """A click progress bar on stderr when it is a terminal (stdout stays clean for --json)."""
    from stampgen.verbosity import quiet

    if quiet() or not sys.stderr.isatty():
        return None

    def bar(total: int, label: str) -> Any:
        return click.progressbar(length=total, label=label, file=sys.stderr)

    return bar


# ---- scenario tests: test (stampgen.scenario) -------------------------------------------------


@main.command("test", short_help="Run scenario files against programs on the virtual BS2.")
@click.argument("scenarios", nargs=-1, type=click.Path(dir_okay=False), metavar="SCENARIO.toml...")
@click.option("--junit", type=click.Path(dir_okay=False), metavar="FILE.xml",
              help="Also write the results as JUnit XML (for CI test reports).")
@click.option("--jobs", "-j", type=click.IntRange(1, 256), default=None, metavar="N",
              help="Scenarios run at once. Default: one per available core.")
@click.option("--help-scenario", is_flag=True, help="Show the scenario file format.")
@expected_errors
def test_cmd(scenarios: tuple[str, ...], junit: str | None, jobs: int | None,
             help_scenario: bool) -> None:
    """Drive programs on the virtual BS2 through the steps of scenario files, in virtual time.

    Exit code: 0 when every scenario passed, 1 when any failed (one line per failure: the
    step, what was expected, what was seen, the virtual time), 2 when a scenario file is
    invalid (FILE:LINE: key: problem). Several files run in parallel.

    \b
    Examples:
      stampgen test examples/hello.toml
      stampgen test examples/hello*.toml --junit report.xml   # hello_broken fails: exit 1
      stampgen test --help-scenario              the scenario file format
    """
    from stampgen import scenario
    from stampgen.errors import UsageError
    from stampgen.scenario.runner import scenario_command

    if help_scenario:
        doc = scenario.__doc__ or ""
        click.echo(doc[doc.index("A scenario is"):].rstrip())
        return
    if not scenarios:
        raise UsageError("give one or more SCENARIO.toml files (format: --help-scenario)")
    sys.exit(scenario_command(scenarios, junit=junit, jobs=jobs, echo=click.echo,
                              echo_err=lambda s: click.echo(s, err=True)))


# ---- the command index `stampgen --help` shows (one line each, fits an 80-column terminal) -----
_SUMMARIES = {
    "build": "Design gains and tables; render PBASIC into firmware/.",
    "templates": "List the firmware templates build can render.",
    "tokenize": "Compile PBASIC to a BS2 EEPROM image (as Parallax 1.30).",
    "disasm": "List a decoded image with bit addresses.",
    "emulate": "Run a program on the virtual BS2; DEBUG to stdout.",
    "simulate": "Drive a simulated Boe-Bot with the exact image.",
    "sweep": "Host float model (or --firmware) over a (k1, k2) grid.",
    "ports": "List serial ports; likely Stamp adapters marked '*'.",
    "identify": "Reset the Stamp; report its model and firmware.",
    "flash": "Download a program to a BASIC Stamp and start it.",
    "monitor": "DEBUG terminal (keystrokes go to DEBUGIN; Ctrl-] quits).",
    "virtual-stamp": "Serve a virtual BS2 on a pty or over RFC 2217.",
    "config": "Show the settings in force (stampgen.toml) and their source.",
    "calibrate": "Measure your robot; write the calibration file build reads.",
}
for _name, _summary in _SUMMARIES.items():
    main.commands[_name].short_help = _summary
for _command in main.commands.values():
    _verbosity_options(_command)

main.epilog = """\b
Shell completion (bash; zsh and fish likewise, with zsh_source / fish_source):
  eval "$(_STAMPGEN_COMPLETE=bash_source stampgen)"      in ~/.bashrc
  _STAMPGEN_COMPLETE=zsh_source stampgen > ~/.stampgen-complete.zsh   then source it in ~/.zshrc
Every command takes -v/--verbose (more detail) and -q/--quiet (only results and errors)."""
