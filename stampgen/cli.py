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
from stampgen.errors import StampgenError

F = TypeVar("F", bound=Callable[..., Any])


def expected_errors(fn: F) -> F:
    """Turn a StampgenError into one line on stderr and its exit code (no traceback)."""

    @wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except StampgenError as exc:
            click.echo(f"stampgen: error: {exc.message}", err=True)
            sys.exit(exc.exit_code)
        except KeyboardInterrupt:
            click.echo("stampgen: interrupted", err=True)
            sys.exit(130)

    return wrapper  # type: ignore[return-value]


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

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        if not args and self.no_args_is_help:  # plain `stampgen`: the help, not an error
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
def main() -> None:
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

    Run `stampgen COMMAND --help` for each command's options.
    """


# ---- commands are registered below, one section per sub-package -----------------------------


# ---- bridge (issue 5): flash, identify, ports, monitor, virtual-stamp ------------------------
from stampgen.bridge.errors import EXIT_CODES as _BRIDGE_EXIT_CODES  # noqa: E402 (tiny module)

_BRIDGE_CODES_HELP = "\b\nExit codes:\n" + "\n".join(
    f"  {code:>3}  {text}" for code, text in _BRIDGE_EXIT_CODES)
_MODELS = ["BS2", "BS2e", "BS2sx", "BS2p", "BS2pe", "BS2px"]


def _port_option(fn: F) -> F:
    return click.option(
        "--port", "-p", metavar="PORT",
        help="Serial port or pyserial URL: COM3, /dev/ttyUSB0, bs2sim://, rfc2217://HOST:PORT, "
             "socket://HOST:PORT. Default: $STAMPGEN_PORT, else the only Parallax/FTDI adapter.",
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

    \b
    Examples:
      stampgen flash firmware/path_k1_1_k2_10.bs2 --monitor
      stampgen flash prog.pkt --port /dev/ttyUSB0
      stampgen flash prog.bs2 --port bs2sim://        # a virtual Stamp in this process
      STAMPGEN_PORT=COM4 stampgen flash prog.bs2
    """
    from stampgen.bridge import commands

    commands.flash(**options)


@main.command("identify", epilog=_BRIDGE_CODES_HELP)
@_port_option
@_identify_options
@expected_errors
def identify_cmd(**options: Any) -> None:
    """Reset the Stamp and report its model and firmware version.

    \b
    Probes the BS2 ('B','S','2', version request), then the BS2e, BS2sx, BS2p, BS2pe and BS2px,
    each after its own reset, and signs off so the Stamp runs its program again.

    \b
    Examples:
      stampgen identify --port /dev/ttyUSB0
      stampgen identify --port rfc2217://127.0.0.1:4000 --trace
    """
    from stampgen.bridge import commands

    commands.identify(**options)


@main.command("ports")
@click.option("--all", "show_all", is_flag=True,
              help="Also list macOS /dev/tty.* twins and Bluetooth ports.")
@expected_errors
def ports_cmd(show_all: bool) -> None:
    """List serial ports with description and VID:PID; likely Stamp adapters marked '*'.

    \b
    A '*' marks a Parallax board or an FTDI adapter (VID 0403); when exactly one is present,
    --port may be omitted everywhere.  Example:  stampgen ports
    """
    from stampgen.bridge import commands

    commands.list_ports(show_all)


@main.command("monitor")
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
@expected_errors
def monitor_cmd(**options: Any) -> None:
    """DEBUG terminal: show the Stamp's DEBUG output, send keystrokes for DEBUGIN.

    \b
    On a terminal the control codes act: CLS, HOME, CRSRXY, CRSRX/Y, cursor moves, CLREOL,
    CLRDN, BELL, BKSP, TAB, CR/LF.  Piped, CR becomes a newline and the rest is dropped;
    --raw writes the bytes unchanged.  Ctrl-] quits.  Input piped into stdin is sent to the
    Stamp.  DTR is kept low, but Linux and macOS raise it for a moment when a port opens,
    which restarts the program on most boards (a pty virtual Stamp does the same); --reset
    restarts it on purpose.

    \b
    Examples:
      stampgen monitor --port /dev/ttyUSB0
      echo 42 | stampgen monitor --port /dev/pts/3 --duration 5
      stampgen monitor --csv run.csv --record firmware/path_k1_1_k2_10_tlm_10.json
    """
    from stampgen.bridge import commands

    commands.monitor(**options)


@main.command("virtual-stamp")
@click.option("--pty", "use_pty", is_flag=True,
              help="Serve on a new pseudo-terminal; its path is printed on stdout (POSIX).")
@click.option("--rfc2217", metavar="[HOST:]PORT",
              help="Serve over RFC 2217 (carries DTR and BREAK); 127.0.0.1 unless HOST is given; "
                   "port 0 picks a free one. The URL is printed on stdout.")
@click.option("--instant", is_flag=True, help="No wire timing (default: real 9600-baud pacing).")
@click.option("--model", type=click.Choice(_MODELS, case_sensitive=False), default="BS2",
              show_default=True, help="Which module to be.")
@click.option("--fault", "faults", multiple=True, metavar="SPEC",
              help="Fault injection, repeatable: noecho, noreply, model=NAME, nak1[@N], nak2[@N], "
                   "noack[@N], garbage[=COUNT], close[@N].")
@click.option("--eeprom", type=click.Path(dir_okay=False), metavar="FILE",
              help="Keep the EEPROM in FILE (loaded at start, saved after every download).")
@click.option("--image", "image_path", type=click.Path(dir_okay=False, exists=True),
              metavar="FILE", help="Start with this program in EEPROM (any input flash accepts).")
@click.option("--link", metavar="PATH", help="With --pty: also make PATH a symlink to the pty.")
@click.option("--boot-window", type=click.FloatRange(0.01, 60), metavar="S",
              help="After a reset without BREAK, run the program if no ID byte came within S "
                   "seconds (default 1.0 on a pty, where BREAK is invisible; 0.3 otherwise).")
@expected_errors
def virtual_stamp_cmd(**options: Any) -> None:
    """Serve a virtual BASIC Stamp 2 that speaks the download protocol, for any downloader.

    It echoes every byte, answers identification as a BS2 with firmware 1.0, checks each
    packet's checksum, writes its EEPROM, and after the sign-off runs the image on the virtual
    BS2, streaming DEBUG output back and taking DEBUGIN input.  On a pty (no DTR/BREAK) the
    host's receive flush is the reset signal (protocol.md section 8).

    \b
    Examples:
      stampgen virtual-stamp --pty                      # prints e.g. /dev/pts/7
      stampgen flash prog.bs2 --port /dev/pts/7 --monitor
      stampgen virtual-stamp --rfc2217 4000 --fault nak2@3
      stampgen flash prog.bs2 --port rfc2217://127.0.0.1:4000
    """
    from stampgen.bridge import commands

    commands.virtual_stamp(**options)


# ---- virtual BS2 (stampgen.vm) ----------------------------------------------------------------


@main.command("emulate")
@click.argument("program", type=click.Path(exists=True, dir_okay=False),
                metavar="SRC.bs2|IMAGE.bin")
@click.option("--max-time", type=click.FloatRange(min=0), default=10.0, show_default=True,
              metavar="SECONDS", help="Stop after this much virtual time.")
@click.option("--input", "input_text", metavar="TEXT",
              help=r"What DEBUGIN/SERIN 16 receives; escapes \r \n \t \\ \xHH are understood.")
@click.option("--input-file", type=click.Path(exists=True, dir_okay=False), metavar="FILE",
              help="Take the DEBUGIN input bytes from FILE instead.")
@click.option("--trace", "trace_path", type=click.Path(dir_okay=False), metavar="FILE.csv",
              help="Write every pin event with its virtual time to FILE.csv (columns t_us, "
                   "pin, event = level|pulse|tone|serial|pwm, value, detail).")
@click.option("--stats", is_flag=True,
              help='Print {"statements", "virtual_s", "wall_s", ...} as one JSON line on stderr.')
@expected_errors
def emulate_cmd(program: str, max_time: float, input_text: str | None, input_file: str | None,
                trace_path: str | None, stats: bool) -> None:
    """Run a program on the virtual BS2; DEBUG output goes to stdout as it is produced.

    PROGRAM is PBASIC source (tokenized first), a 2048-byte EEPROM image, or a corpus JSON file.
    The program runs until END/STOP, until --max-time seconds of virtual time, or until it
    waits for more input than was given. Time is virtual: a PAUSE 1000 takes no wall time.
    Exit status 0 in those cases (a note on stderr says which), 1 for a program that cannot
    be decoded or tokenized or that crashes by WRITEing over its code, 2 for bad options.

    \b
    Examples:
      stampgen emulate firmware/main.bs2 --max-time 2
      stampgen emulate prog.bs2 --input '42\\r' --stats
      stampgen emulate image.bin --trace pins.csv
    """
    from stampgen.vm import cli as vm_cli

    vm_cli.emulate_command(program, max_time, input_text, input_file, trace_path, stats)


@main.command("disasm")
@click.argument("program", type=click.Path(exists=True, dir_okay=False), metavar="IMAGE|SRC")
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
      stampgen disasm firmware/main.bs2
      stampgen disasm image.bin --items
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
@expected_errors
def tokenize_cmd(sources: tuple[str, ...], output: str | None, output_dir: str | None,
                 packets: str | None, show_map: bool) -> None:
    """Compile PBASIC for the BS2 into its EEPROM image, exactly as Parallax's tokenizer 1.30.

    A program that does not compile prints Parallax's error number and text with the line and a
    caret under the error, e.g.

    \b
      prog.bs2:5:8: error 141: Expected a constant, variable, unary operator, or '('
          x = 5 +
                 ^

    and the exit code is 1 (also when only one of several files fails).

    \b
    Examples:
      stampgen tokenize firmware/follow.bs2 --map
      stampgen tokenize prog.bs2 -o prog.bin --packets prog.tok
      stampgen tokenize *.bs2 --output-dir build/
    """
    from stampgen.pbasic.tool import run_tokenize

    code = run_tokenize(sources, output, output_dir, packets, show_map,
                        echo=click.echo, echo_err=lambda s: click.echo(s, err=True))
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
      stampgen build --waypoints square.txt --calibration mybot.toml -o out/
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
                             echo_err=lambda s: click.echo(s, err=True))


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
@click.argument("firmware", required=False, type=click.Path(exists=True, dir_okay=False),
                metavar="[FIRMWARE.bs2|IMAGE]")
@click.option("--world", "world", default="square", show_default=True, metavar="WORLD",
              help=_world_help())
@click.option("--max-time", type=float, default=60.0, show_default=True, metavar="S",
              help="Virtual seconds to run at most.")
@click.option("--trace", type=click.Path(dir_okay=False), metavar="FILE.csv",
              help="Write t, x, y, theta, both pulse widths and the IR readings per servo loop "
                   "(and the firmware's telemetry estimate, if it sends one).")
@click.option("--plot", type=click.Path(dir_okay=False), metavar="FILE.png",
              help="Draw the world, the run and the host float model's path (needs the "
                   "'plot' extra).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as one JSON object.")
@click.option("--k1", type=float, default=None, metavar="GAIN",
              help="Build firmware with these gains first (instead of FIRMWARE).")
@click.option("--k2", type=float, default=None, metavar="GAIN", help="With --k1.")
@click.option("--template", default=None, metavar="NAME",
              help="With --k1/--k2: template to build. Default: obstacle_avoidance in a world "
                   "with obstacles, else path_following.")
@_avoidance_options("With --k1/--k2: ")
@click.option("--telemetry", type=click.IntRange(0, 255), default=0, show_default=True,
              metavar="N", help="With --k1/--k2: a telemetry line every N loops.")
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
@click.option("--help-world", is_flag=True, help="Show the world file format and the bundled "
              "worlds.")
@expected_errors
def simulate_cmd(firmware: str | None, world: str, max_time: float, trace: str | None,
                 plot: str | None, as_json: bool, k1: float | None, k2: float | None,
                 template: str | None, fr: float, d: float, hold: int, telemetry: int,
                 stop_radius: float | None,
                 calibration: str | None, noise: bool, seed: int, trim_left: float,
                 trim_right: float, tau_ms: float | None, help_world: bool) -> None:
    """Drive a simulated Boe-Bot with the exact firmware image on the virtual BS2.

    The image runs on the virtual BASIC Stamp with its pins wired to a simulated robot (servos
    on P13/P12, IR on P8/P9 and P2/P0, whiskers P5/P7, piezo P4) in WORLD. Time is virtual:
    60 s of driving take a fraction of a second. Prints whether the robot reached the target,
    when, how far off it ended, how close it came to obstacles and how often it touched one.
    The firmware's target is in its start frame, so build it for the world's target as seen
    from the world's start pose (that is what --k1/--k2 does).

    \b
    Examples:
      stampgen simulate --k1 1 --k2 10 --world square --plot fig6.png
      stampgen simulate firmware/path_k1_1_k2_10.bs2 --world square --json
      stampgen simulate --k1 1 --k2 10 --world square_obstacle --trace run.csv
      stampgen simulate --k1 10 --k2 0 --noise --seed 3 --trim-left 5
      stampgen simulate --help-world                  the world file format
    """
    from stampgen.sim import commands

    if help_world:
        click.echo(commands.world_help())
        return
    robot = commands.robot_model(calibration)
    params = commands.robot_params(seed, noise, trim_left, trim_right, tau_ms)
    fw = commands.resolve_firmware(firmware, k1, k2, world, template=template, fr=fr, d=d,
                                   hold=hold, telemetry=telemetry, stop_radius=stop_radius,
                                   robot=robot, calibration=calibration)
    commands.simulate_command(fw, world, max_time=max_time, trace=trace, plot=plot,
                              as_json=as_json, robot=robot, params=params, echo=click.echo,
                              echo_err=lambda s: click.echo(s, err=True))


@main.command("sweep")
@click.option("--k1", "k1_spec", required=True, metavar="A:B:N",
              help="k1 values: N evenly spaced from A to B (or one value).")
@click.option("--k2", "k2_spec", required=True, metavar="A:B:N", help="k2 values, likewise.")
@click.option("--world", "world", default="square", show_default=True, metavar="WORLD",
              help=_world_help())
@click.option("--max-time", type=float, default=60.0, show_default=True, metavar="S",
              help="Robot seconds per pair.")
@click.option("--period-ms", type=float, default=None, metavar="MS",
              help="Control period of the host model. Default: the firmware's, from a build.")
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
              help="Map success and time to target over the grid (needs the 'plot' extra).")
@click.option("--verify", type=click.IntRange(0, 50), default=0, show_default=True, metavar="N",
              help="Build the best N pairs' firmware and re-run them on the virtual BS2.")
@expected_errors
def sweep_cmd(k1_spec: str, k2_spec: str, world: str, max_time: float, period_ms: float | None,
              stop_radius: float | None, calibration: str | None, top: int, as_json: bool,
              csv_path: str | None, plot: str | None, verify: int) -> None:
    """Run the host float model over a whole (k1, k2) grid at once.

    Every pair drives the paper's closed loop (eq. 4, with the firmware's wheel-speed
    saturation and control period) from the world's start to its target, all pairs together
    in one numpy run; in a world with obstacles it sees them with IR headlights and swerves by
    eq. (5), as the obstacle_avoidance firmware does. Success = within the world's tolerance of
    the target at the end without touching an obstacle or leaving the platform. --verify N
    then builds the N fastest pairs' firmware and runs each image on the virtual BS2 with the
    simulated robot. On a terminal, progress bars show on stderr.

    \b
    Examples:
      stampgen sweep --k1 0.5:10:100 --k2 0:20:100 --world square --plot sweep.png
      stampgen sweep --k1 1:5:5 --k2 5:15:3 --verify 3
      stampgen sweep --k1 1 --k2 0:20:41 --csv k2.csv
    """
    from stampgen.sim import commands

    robot = commands.robot_model(calibration)
    commands.sweep_command(k1_spec, k2_spec, world, max_time=max_time, period_ms=period_ms,
                           stop_radius=stop_radius, robot=robot, calibration=calibration,
                           top=top, as_json=as_json, csv_path=csv_path, plot=plot,
                           verify=verify, echo=click.echo, progress=_terminal_progress())


def _terminal_progress() -> Callable[[int, str], Any] | None:
    """A click progress bar on stderr when it is a terminal (stdout stays clean for --json)."""
    if not sys.stderr.isatty():
        return None

    def bar(total: int, label: str) -> Any:
        return click.progressbar(length=total, label=label, file=sys.stderr)

    return bar


# ---- the command index `stampgen --help` shows (one line each, fits an 80-column terminal) -----
_SUMMARIES = {
    "build": "Design gains and tables; render PBASIC into firmware/.",
    "templates": "List the firmware templates build can render.",
    "tokenize": "Compile PBASIC to a BS2 EEPROM image (as Parallax 1.30).",
    "disasm": "List a decoded image with bit addresses.",
    "emulate": "Run a program on the virtual BS2; DEBUG to stdout.",
    "simulate": "Drive a simulated Boe-Bot with the exact image.",
    "sweep": "Host float model over a (k1, k2) grid; plot success.",
    "ports": "List serial ports; likely Stamp adapters marked '*'.",
    "identify": "Reset the Stamp; report its model and firmware.",
    "flash": "Download a program to a BASIC Stamp and start it.",
    "monitor": "DEBUG terminal (keystrokes go to DEBUGIN; Ctrl-] quits).",
    "virtual-stamp": "Serve a virtual BS2 on a pty or over RFC 2217.",
}
for _name, _summary in _SUMMARIES.items():
    main.commands[_name].short_help = _summary
