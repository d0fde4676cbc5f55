"""Every command's outputs: devices and FIFOs written in place, symlinks written through, an
output that is an input refused, failing stdout/stderr one line (issue 9, section 2).

Devices are a FIFO or a pseudo-terminal here, never a real device node: the tests run as root.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from stampgen.cli import main

HEAD = "' {$STAMP BS2}\n' {$PBASIC 2.5}\n"
TOGGLE = HEAD + "DO\n  TOGGLE 0\nLOOP\n"  # one pin event per loop pass: the longest traces
COUNT = HEAD + "x VAR Word\nDO\n  DEBUG DEC x, CR\n  x = x + 1\nLOOP\n"
FIRMWARE = Path(__file__).resolve().parents[1] / "firmware" / "path_k1_1_k2_10.bs2"
STAMPGEN = [sys.executable, "-c", "from stampgen.cli import main; main()"]
WALL = 120.0 * float(os.environ.get("STAMPGEN_TEST_WALL_SCALE", "1"))


def invoke(*args: str) -> tuple[int, str, str]:
    separate = "mix_stderr" in CliRunner.__init__.__code__.co_varnames  # click < 8.2
    runner = CliRunner(mix_stderr=False) if separate else CliRunner()
    res = runner.invoke(main, list(args), catch_exceptions=False)
    return res.exit_code, res.stdout, res.stderr


def one_error_line(err: str, *names: object) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("stampgen: error: "), err
    for name in names:
        assert str(name) in lines[0], (name, lines[0])
    return lines[0]


def fifo_reader(fifo: Path) -> tuple[threading.Thread, list[bytes]]:
    got: list[bytes] = []

    def read() -> None:
        with open(fifo, "rb") as fh:
            got.append(fh.read())

    t = threading.Thread(target=read, daemon=True)
    t.start()
    return t, got


@pytest.fixture
def src(tmp_path: Path) -> Path:
    p = tmp_path / "prog.bs2"
    p.write_text(COUNT)
    return p


# ---- devices and FIFOs: written in place ------------------------------------------------------


@pytest.mark.parametrize("option", ["-o", "--packets"])
def test_tokenize_into_a_fifo(tmp_path: Path, src: Path, option: str) -> None:
    fifo = tmp_path / "out.fifo"
    os.mkfifo(fifo)
    t, got = fifo_reader(fifo)
    code, out, err = invoke("tokenize", str(src), option, str(fifo))
    t.join(timeout=WALL)
    assert code == 0, err
    assert len(got[0]) == (2048 if option == "-o" else 2 * 18)  # image, or its 2 packets
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


def test_emulate_trace_into_a_fifo(tmp_path: Path, src: Path) -> None:
    fifo = tmp_path / "trace.fifo"
    os.mkfifo(fifo)
    t, got = fifo_reader(fifo)
    code, out, err = invoke("emulate", str(src), "--max-time", "0.05", "--trace", str(fifo))
    t.join(timeout=WALL)
    assert code == 0, err
    rows = got[0].decode().splitlines()
    assert rows[0] == "t_us,pin,event,value,detail" and ",16,serial,48,9600" in rows[1]
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["prog.bs2", "trace.fifo"]


def test_simulate_trace_to_a_terminal_device(tmp_path: Path) -> None:
    master, slave = os.openpty()
    try:
        name = os.ttyname(slave)
        chunks: list[bytes] = []

        def drain() -> None:  # a pty's buffer is small: keep reading while the CSV arrives
            while True:
                try:
                    data = os.read(master, 65536)
                except OSError:
                    return
                if not data:
                    return
                chunks.append(data)

        reader = threading.Thread(target=drain, daemon=True)
        reader.start()
        code, _, err = invoke("simulate", str(FIRMWARE), "--max-time", "20", "--trace", name)
        assert code == 0, err
        assert stat.S_ISCHR(os.stat(name).st_mode)
        deadline = time.monotonic() + WALL
        while b"\n" not in b"".join(chunks) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert b"".join(chunks).startswith(b"t_s,")
    finally:
        os.close(slave)
        os.close(master)


# ---- symlinks: written through ------------------------------------------------------------------


def test_tokenize_output_symlink_is_written_through(tmp_path: Path, src: Path) -> None:
    target = tmp_path / "images" / "prog.bin"
    target.parent.mkdir()
    target.write_bytes(b"old")
    link = tmp_path / "link.bin"
    link.symlink_to(target)
    code, _, err = invoke("tokenize", str(src), "-o", str(link))
    assert code == 0, err
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert len(target.read_bytes()) == 2048


def test_emulate_trace_symlink_is_written_through(tmp_path: Path, src: Path) -> None:
    target = tmp_path / "t.csv"
    (tmp_path / "l.csv").symlink_to(target)
    code, _, err = invoke("emulate", str(src), "--max-time", "0.05", "--trace",
                          str(tmp_path / "l.csv"))
    assert code == 0, err
    assert (tmp_path / "l.csv").is_symlink()
    assert target.read_text().startswith("t_us,pin,event,value,detail\n")


# ---- an output that is an input: refused, one line naming both, nothing written -------------


def test_tokenize_refuses_to_overwrite_its_source(tmp_path: Path, src: Path) -> None:
    before = src.read_bytes()
    (tmp_path / "soft.bin").symlink_to(src)
    os.link(src, tmp_path / "hard.tok")
    for args in (["-o", str(src)], ["-o", str(tmp_path / "soft.bin")],
                 ["--packets", str(tmp_path / "hard.tok")]):
        code, _, err = invoke("tokenize", str(src), *args)
        assert code == 1
        one_error_line(err, args[1], src, "same file")
    assert src.read_bytes() == before
    # the default output SRC.bin of a source that is itself named .bin
    named_bin = tmp_path / "prog2.bin"
    named_bin.write_text(COUNT)
    code, _, err = invoke("tokenize", str(named_bin))
    assert code == 1 and "same file" in one_error_line(err, named_bin)
    assert named_bin.read_text() == COUNT
    code, _, err = invoke("tokenize", str(src), "-o", str(tmp_path / "x"), "--packets",
                          str(tmp_path / "x"))
    assert code == 2 and "both go to" in one_error_line(err)
    assert not (tmp_path / "x").exists()


def test_emulate_refuses_trace_over_an_input(tmp_path: Path, src: Path) -> None:
    data = tmp_path / "in.txt"
    data.write_bytes(b"42\r")
    for victim in (src, data):
        code, _, err = invoke("emulate", str(src), "--input-file", str(data), "--trace",
                              str(victim))
        assert code == 1
        one_error_line(err, "--trace", victim, "same file")
    assert src.read_text() == COUNT and data.read_bytes() == b"42\r"


def test_simulate_refuses_outputs_over_its_inputs(tmp_path: Path) -> None:
    fw = tmp_path / "fw.bs2"
    fw.write_bytes(FIRMWARE.read_bytes())
    record = tmp_path / "fw.json"  # the build record read beside the firmware
    record.write_bytes(FIRMWARE.with_suffix(".json").read_bytes())
    world = tmp_path / "w.toml"
    world.write_text('name = "w"\n[target]\nx = 100\ny = 50\n')
    for option, victim in (("--trace", fw), ("--plot", record), ("--trace", world)):
        code, _, err = invoke("simulate", str(fw), "--world", str(world), option, str(victim))
        assert code == 1, err
        one_error_line(err, option, victim, "same file")
    assert fw.read_bytes() == FIRMWARE.read_bytes()
    assert record.read_bytes() == FIRMWARE.with_suffix(".json").read_bytes()


def test_sweep_refuses_outputs_over_its_inputs(tmp_path: Path) -> None:
    world = tmp_path / "w.toml"
    world.write_text('name = "w"\n[target]\nx = 100\ny = 50\n')
    code, _, err = invoke("sweep", "--k1", "1", "--k2", "10", "--world", str(world),
                          "--csv", str(world))
    assert code == 1
    one_error_line(err, "--csv", world, "same file")
    assert world.read_text().startswith('name = "w"')


def test_build_refuses_to_overwrite_its_waypoints(tmp_path: Path) -> None:
    wp = tmp_path / "tour.json"
    wp.write_text("[[50, 0], [50, 50]]")
    code, _, err = invoke("build", "--waypoints", str(wp), "--name", "tour", "-o", str(tmp_path))
    assert code == 1
    one_error_line(err, wp, "same file")
    assert wp.read_text() == "[[50, 0], [50, 50]]"
    assert not (tmp_path / "tour.bs2").exists()


def test_flash_refuses_a_virtual_eeprom_file_that_is_the_program(tmp_path: Path,
                                                                  src: Path) -> None:
    code, _, err = invoke("flash", str(src), "--port", f"bs2sim://?instant&eeprom={src}")
    assert code == 1
    one_error_line(err, "eeprom=", src, "same file")
    assert src.read_text() == COUNT


def test_monitor_and_virtual_stamp_refuse_outputs_over_inputs(tmp_path: Path) -> None:
    rec = tmp_path / "fw.json"
    rec.write_bytes(FIRMWARE.with_suffix(".json").read_bytes())
    code, _, err = invoke("monitor", "--port", "bs2sim://", "--csv", str(rec), "--record",
                          str(rec), "--duration", "0")
    assert code == 1
    one_error_line(err, "--csv", rec, "same file")
    assert rec.read_bytes() == FIRMWARE.with_suffix(".json").read_bytes()
    image = tmp_path / "prog.bin"
    image.write_bytes(bytes(2048))
    code, _, err = invoke("virtual-stamp", "--pty", "--image", str(image), "--eeprom",
                          str(image))
    assert code == 1
    one_error_line(err, "--eeprom", image, "same file")


# ---- emulate --trace: streamed, bounded memory, FILE.partial after Ctrl-C --------------------


def run_rss(args: list[str]) -> tuple[int, float]:
    """Run stampgen; return its exit code and its own peak RSS in MiB."""
    p = subprocess.Popen([*STAMPGEN, *args], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    return p.returncode, usage.ru_maxrss / 1024  # Linux: KiB


@pytest.mark.skipif(sys.platform != "linux", reason="ru_maxrss units and wait4 as on Linux")
def test_trace_memory_is_bounded(tmp_path: Path) -> None:
    # 120 virtual s of TOGGLE are ~260,000 events, a 7 MB CSV; held in memory they took about
    # 50 MB more than the run without a trace (37 MiB peak on main, against 20 MiB here)
    prog = tmp_path / "toggle.bs2"
    prog.write_text(TOGGLE)
    code, base = run_rss(["emulate", str(prog), "--max-time", "1"])
    assert code == 0
    trace = tmp_path / "t.csv"
    code, traced = run_rss(["emulate", str(prog), "--max-time", "120", "--trace", str(trace)])
    assert code == 0
    assert trace.stat().st_size > 6_000_000
    assert traced - base < 15, (base, traced)


def test_ctrl_c_keeps_the_trace_as_partial(tmp_path: Path) -> None:
    prog = tmp_path / "toggle.bs2"
    prog.write_text(TOGGLE)
    trace = tmp_path / "t.csv"
    trace.write_text("the previous run\n")
    p = subprocess.Popen([*STAMPGEN, "emulate", str(prog), "--max-time", "100000", "--trace",
                          str(trace)], stderr=subprocess.PIPE)
    deadline = time.monotonic() + WALL
    while time.monotonic() < deadline:  # wait until rows are streaming into the temporary
        temps = [f for f in tmp_path.iterdir() if f.name.startswith(".t.csv.")]
        if temps and temps[0].stat().st_size > 100_000:
            break
        time.sleep(0.02)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=WALL)
    assert p.returncode == 130
    partial = tmp_path / "t.csv.partial"
    note = [line for line in err.decode().splitlines() if "partial" in line]
    assert len(note) == 1 and str(partial) in note[0]
    assert trace.read_text() == "the previous run\n"
    rows = partial.read_text().splitlines()
    assert rows[0] == "t_us,pin,event,value,detail" and len(rows) > 2000
    assert rows[1].endswith(",0,level,1,output")
    assert sorted(f.name for f in tmp_path.iterdir()) == ["t.csv", "t.csv.partial", "toggle.bs2"]


# ---- unreadable inputs, failing stdout/stderr: one line, never a traceback --------------------


def proc_file_failing(path: str, code: int) -> bool:
    try:
        Path(path).read_bytes()
    except OSError as exc:
        return exc.errno == code and Path(path).is_file()
    return False


@pytest.mark.parametrize(("world", "code", "why"), [
    ("/proc/sys/vm/compact_memory", errno.EACCES, "Permission denied"),  # write-only, even root
    ("/proc/self/mem", errno.EIO, "Input/output error"),
])
def test_unreadable_world_is_one_line(world: str, code: int, why: str) -> None:
    if not proc_file_failing(world, code):
        pytest.skip(f"{world} does not fail with {errno.errorcode[code]} here")
    for args in (["simulate", str(FIRMWARE)], ["sweep", "--k1", "1", "--k2", "10"]):
        rc, _, err = invoke(*args, "--world", world)
        assert rc == (2 if args[0] == "simulate" else 1)  # simulate's 1 is "the mission failed"
        one_error_line(err, world, why)


def run_into(args: list[str], stdout: int | None = None, stderr: int | None = None
             ) -> subprocess.CompletedProcess[bytes]:
    # stdout block-buffered as a user has it (PYTHONUNBUFFERED hides the failing final flush)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    return subprocess.run([*STAMPGEN, *args], stdout=stdout if stdout is not None
                          else subprocess.PIPE, stderr=stderr if stderr is not None
                          else subprocess.PIPE, stdin=subprocess.DEVNULL, timeout=WALL, env=env)


COMMANDS_THAT_PRINT = [
    ["--help"],
    ["templates"],
    ["tokenize", "{src}", "--map"],
    ["disasm", "{src}"],
    ["emulate", "{src}", "--max-time", "1"],
    ["simulate", str(FIRMWARE), "--max-time", "0.5", "--json"],
]


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
@pytest.mark.parametrize("args", COMMANDS_THAT_PRINT, ids=lambda a: a[0])
def test_full_stdout_is_one_line(src: Path, args: list[str]) -> None:
    with open("/dev/full", "wb") as full:
        res = run_into([a.format(src=src) for a in args], stdout=full.fileno())
    assert res.returncode == 1
    assert res.stderr.decode().strip() == \
        "stampgen: error: cannot write the output (No space left on device)"


@pytest.mark.parametrize("args", COMMANDS_THAT_PRINT, ids=lambda a: a[0])
def test_closed_pipe_is_silent(src: Path, args: list[str]) -> None:
    r, w = os.pipe()
    os.close(r)  # `| head -1` that has already gone: every write is EPIPE
    try:
        res = run_into([a.format(src=src) for a in args], stdout=w)
    finally:
        os.close(w)
    assert res.returncode == 1
    assert res.stderr == b""


def test_closed_stderr_pipe_and_full_stderr(tmp_path: Path) -> None:
    missing = str(tmp_path / "missing.bs2")
    r, w = os.pipe()
    os.close(r)
    try:
        res = run_into(["tokenize", missing], stderr=w)
    finally:
        os.close(w)
    assert res.returncode != 0 and b"Traceback" not in res.stdout
    if os.path.exists("/dev/full"):
        with open("/dev/full", "wb") as full:
            res = run_into(["emulate", missing], stderr=full.fileno())
        assert res.returncode != 0 and res.stdout == b""


def test_json_summary_still_reaches_a_working_stdout() -> None:
    res = run_into(["simulate", str(FIRMWARE), "--max-time", "20", "--json"])
    assert res.returncode == 0 and "reached" in json.loads(res.stdout)


def test_virtual_stamp_eeprom_fifo_is_not_read(tmp_path: Path) -> None:
    from stampgen.bridge.urlhandler.protocol_bs2sim import make_stamp

    fifo = tmp_path / "ee.fifo"
    os.mkfifo(fifo)  # reading it would wait for a writer forever (/dev/zero: fill the memory)
    made: list[object] = []
    t = threading.Thread(target=lambda: made.append(make_stamp({"eeprom": [str(fifo)]}, now=0)),
                         daemon=True)
    t.start()
    t.join(timeout=WALL)
    assert made and bytes(made[0].eeprom) == bytes(2048)  # type: ignore[attr-defined]
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
