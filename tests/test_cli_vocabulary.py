"""One vocabulary across commands (issue 14 s3): the same failure, option and word everywhere."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from stampgen.cli import main
from stampgen.errors import StampgenError, UsageError
from stampgen.files import read_input


def run(*args: str, env: dict[str, str] | None = None) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, list(args), prog_name="stampgen",
                                env={"STAMPGEN_PROJECT": "none", **(env or {})})
    return result.exit_code, result.stdout, result.stderr


# ---- a missing input file: one line, one exit code, whichever command or option -------------

MISSING = "no/such.file"


@pytest.mark.parametrize("args", [
    ["tokenize", MISSING],
    ["emulate", MISSING],
    ["emulate", "{hello}", "--input-file", MISSING],
    ["disasm", MISSING],
    ["simulate", MISSING],
    ["simulate", "--k1", "1", "--k2", "10", "--calibration", MISSING],
    ["flash", MISSING, "--port", "bs2sim://"],
    ["virtual-stamp", "--image", MISSING, "--pty"],
    ["monitor", "--port", "bs2sim://", "--csv", "{tmp}/x.csv", "--record", MISSING],
    ["build", "--calibration", MISSING],
    ["build", "--waypoints", MISSING],
    ["build", "--template", MISSING + ".bs2.j2"],
    ["sweep", "--k1", "1", "--k2", "10", "--calibration", MISSING],
])
def test_a_missing_input_file_is_one_line_exit_2(args: list[str], tmp_path: Path) -> None:
    hello = tmp_path / "hello.bs2"
    hello.write_text("' {$STAMP BS2}\nDEBUG \"hi\"\n")
    args = [a.replace("{hello}", str(hello)).replace("{tmp}", str(tmp_path)) for a in args]
    code, out, err = run(*args, "-o", str(tmp_path)) if args[0] == "build" else run(*args)
    name = next(a for a in args if a.startswith(MISSING))
    assert (code, err) == (2, f"stampgen: error: {name}: no such file\n"), (out, err)


def test_a_missing_world_file_names_the_bundled_ones() -> None:
    code, _, err = run("sweep", "--k1", "1", "--k2", "10", "--world", "nowhere.toml")
    assert code == 2
    assert err.startswith("stampgen: error: nowhere.toml: no such file, and not a bundled world")


def test_read_input_tells_missing_from_unreadable(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(UsageError, match="no such file$"):
        read_input(tmp_path / "gone")
    with pytest.raises(UsageError, match="is a folder"):
        read_input(tmp_path)
    (tmp_path / "f").write_bytes(b"x")
    assert read_input(tmp_path / "f") == b"x"

    def denied(self: Path) -> bytes:  # root ignores chmod 000: fail the read itself
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(Path, "read_bytes", denied)
    with pytest.raises(StampgenError) as info:
        read_input(tmp_path / "f")
    from stampgen.cli_errors import exit_code

    assert exit_code(info.value) == 1
    assert info.value.message == f"{tmp_path / 'f'}: cannot read (Permission denied)"


# ---- one word for one thing (docs/tour.md's "Words used in stampgen's output") ---------------

def _all_help() -> dict[str, str]:
    return {name: run(name, "--help")[1] for name in main.commands}


def test_help_texts_use_the_tours_words() -> None:
    helps = _all_help()
    for name, text in helps.items():
        flat = " ".join(text.split())
        # the firmware's telemetry counter ticks once per pass A + B: a control cycle, not a loop
        assert "every N loops" not in flat, name
        assert "control period" not in flat.lower(), name  # the tour's word is "control cycle"
    for name in ("build", "simulate"):
        flat = " ".join(helps[name].split())
        assert "every N control cycles (~46 ms each; 0 = off)" in flat, name
        assert "this many control cycles (~46 ms each)" in flat, name


def test_build_summary_names_the_pass_and_the_control_cycle(tmp_path: Path) -> None:
    code, out, err = run("build", "--timing", "model", "-o", str(tmp_path))
    assert code == 0, err
    record = __import__("json").loads((tmp_path / "path_k1_1_k2_10_timing_model.json").read_text())
    t = record["timing"]
    assert (f"  loop period {t['period_ms']:.2f} ms per pass ({t['pulses_per_s']:.2f} passes/s), "
            f"control cycle {t['control_period_ms']:.2f} ms (passes A + B), "
            f"T_exe {t['t_exe_ms']:.2f} ms") in out.splitlines()
    # the two passes of a control cycle are each one loop period long (eq. 3 per pass)
    assert abs(t["control_period_ms"] - sum(p["period_ms"] for p in t["passes"].values())) < 0.01


def test_simulate_and_sweep_say_virtual_time_and_control_cycle() -> None:
    code, out, err = run("simulate", "--k1", "1", "--k2", "10", "--world", "square")
    assert code == 0, err
    _, doc_text, _ = run("simulate", "--k1", "1", "--k2", "10", "--world", "square", "--json")
    doc = __import__("json").loads(doc_text)
    lines = out.splitlines()
    # figure 6's run, in the words of docs/tour.md, with the numbers of its own JSON summary
    assert f" at {doc['time_s']:.2f} s of virtual time, final error" in lines[0]
    assert any(f"; the program ran {doc['virtual_s']:.2f} s of virtual time (ended: end)" in x
               for x in lines)
    code, out, err = run("sweep", "--k1", "1", "--k2", "10", "--json")
    doc = __import__("json").loads(out)
    assert doc["control_cycle_ms"] == doc["period_ms"] > 40  # the old key kept for scripts
    code, out, err = run("sweep", "--k1", "1", "--k2", "10")
    assert f"control cycle {doc['control_cycle_ms']:.2f} ms" in out


# ---- --stamp wherever a module is chosen; PROGRAM wherever a program is given ---------------

def test_virtual_stamp_takes_stamp_and_the_old_model_quietly(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from stampgen.bridge import commands

    seen: list[str] = []
    monkeypatch.setattr(commands, "virtual_stamp", lambda **o: seen.append(o["model"]))
    assert run("virtual-stamp", "--pty", "--stamp", "BS2sx")[0] == 0
    assert run("virtual-stamp", "--pty", "--model", "BS2px")[0] == 0
    assert run("virtual-stamp", "--pty")[0] == 0
    assert seen == ["BS2sx", "BS2px", "BS2"]
    code, _, err = run("virtual-stamp", "--pty", "--stamp", "BS2", "--model", "BS2sx")
    assert code == 2 and "--stamp BS2 and --model BS2sx disagree" in err
    text = run("virtual-stamp", "--help")[1]
    assert "--stamp [bs2|" in text and "--model" not in text


@pytest.mark.parametrize("command", ["flash", "emulate", "disasm", "simulate"])
def test_a_program_argument_is_called_program_and_explained(command: str) -> None:
    text = run(command, "--help")[1]
    usage = text.splitlines()[0]
    assert usage.endswith(("[OPTIONS] PROGRAM", "[OPTIONS] [PROGRAM]")), usage
    assert "PROGRAM is PBASIC source" in text
    assert "EEPROM image" in " ".join(text.split())


# ---- options that were silently ignored or blamed on the wrong thing ------------------------

HELLO = "' {$STAMP BS2}\nDEBUG \"hi\"\n"


def test_flash_stamp_for_a_source_that_names_its_own(tmp_path: Path) -> None:
    src = tmp_path / "hello.bs2"
    src.write_text(HELLO)
    code, _, err = run("flash", str(src), "--stamp", "BS2sx", "--port", "bs2sim://")
    assert code == 2 and err == (
        f"stampgen: error: --stamp BS2sx: {src} names its own module, {{$STAMP BS2}}; --stamp is "
        "for images and packets files (drop it, or change the directive)\n")
    code, _, err = run("flash", str(src), "--stamp", "bs2", "--port", "bs2sim://", "--no-progress")
    assert code == 0, err
    assert f"stampgen: note: --stamp BS2 is not needed: {src}'s {{$STAMP BS2}} names" in err
    # a project file's stamp serves images too: it says nothing about a source
    (tmp_path / "stampgen.toml").write_text('stamp = "BS2sx"\n')
    code, _, err = run("flash", str(src), "--port", "bs2sim://", "--no-progress",
                       env={"STAMPGEN_PROJECT": str(tmp_path / "stampgen.toml")})
    assert code == 0 and "--stamp" not in err, err


def test_a_port_that_fails_names_where_it_came_from(tmp_path: Path) -> None:
    src = tmp_path / "hello.bs2"
    src.write_text(HELLO)
    nope = str(tmp_path / "ttyNOPE")
    code, _, typed = run("flash", str(src), "--port", nope)
    assert code == 10 and "STAMPGEN_PORT" not in typed
    code, _, err = run("flash", str(src), env={"STAMPGEN_PORT": nope})
    assert code == 10
    blame = f"; it came from STAMPGEN_PORT={nope} (--port overrides it)\n"
    assert err == typed.rstrip("\n") + blame
    code, _, err = run("identify", env={"STAMPGEN_PORT": nope})
    assert code == 10 and err.endswith(blame)


@pytest.mark.parametrize(("text", "shown", "at"), [
    (r"\xZZ", r"\xZZ", 1), (r"42\q", r"\q", 3), ("ab\\", "\\", 3), (r"\x4", r"\x4", 1)])
def test_emulate_input_bad_escape_is_refused_with_its_place(tmp_path: Path, text: str,
                                                            shown: str, at: int) -> None:
    src = tmp_path / "hello.bs2"
    src.write_text(HELLO)
    code, out, err = run("emulate", str(src), "--input", text)
    assert (code, out) == (2, "")
    assert err.startswith(f"stampgen: error: --input: bad escape '{shown}' at character {at} ")


def test_emulate_input_escapes_still_work() -> None:
    from stampgen.vm.cli import unescape

    # \\ is one backslash, so the x that follows is a plain letter, not the start of \xZZ
    assert unescape(r"a\\xZZ\r\x41\0") == b"a\\xZZ\rA\0"


def test_emulate_max_time_0_is_refused_as_simulate_refuses_it(tmp_path: Path) -> None:
    src = tmp_path / "hello.bs2"
    src.write_text(HELLO)
    emu = run("emulate", str(src), "--max-time", "0")
    sim = run("simulate", str(src), "--max-time", "0")
    assert emu[0] == sim[0] == 2
    assert emu[2] == sim[2] == ("stampgen: error: --max-time must be a positive number of "
                                "seconds, got 0\n")


@pytest.mark.parametrize("args", [
    ["simulate", "--k1", "1", "--k2", "10"], ["sweep", "--k1", "1", "--k2", "10"]])
def test_plot_format_by_extension(args: list[str], tmp_path: Path) -> None:
    code, _, err = run(*args, "--plot", str(tmp_path / "out.jpg"))
    assert code == 2 and err == (
        f"stampgen: error: --plot {tmp_path / 'out.jpg'}: .jpg is not a format stampgen writes; "
        "end the name in .png, .svg, .pdf\n")
    assert not (tmp_path / "out.jpg").exists()
    magic = {"png": b"\x89PNG\r\n\x1a\n", "svg": b"<?xml", "pdf": b"%PDF-"}
    for ext, head in magic.items():
        code, _, err = run(*args, "--plot", str(tmp_path / f"out.{ext.upper()}"))
        assert code == 0, err
        assert (tmp_path / f"out.{ext.upper()}").read_bytes().startswith(head), ext


@pytest.mark.parametrize(("k1", "k2", "message"), [
    ("0:10:3", "10", "--k1 '0:10:3': k1 = 0 is outside what build accepts, (0, 100] (1/s)"),
    ("1:101:2", "10", "--k1 '1:101:2': k1 = 101 is outside what build accepts, (0, 100] (1/s)"),
    ("1", "0:200:3", "--k2 '0:200:3': k2 = 200 is outside what build accepts, [0, 100] (1/s)"),
])
def test_sweep_ranges_outside_what_build_accepts(k1: str, k2: str, message: str) -> None:
    assert run("sweep", "--k1", k1, "--k2", k2) == (2, "", f"stampgen: error: {message}\n")
    # the same bound build itself enforces
    bad = k1.split(":")[0] if k1.startswith("0") else None
    if bad is not None:
        assert run("build", "--k1", bad)[0] == 2


def test_a_world_target_out_of_range_blames_the_world(tmp_path: Path) -> None:
    world = tmp_path / "far.toml"
    world.write_text("[start]\nx = 0\ny = 0\n[target]\nx = 900\ny = 0\n")
    code, _, err = run("simulate", "--k1", "1", "--k2", "10", "--world", str(world))
    assert code == 1 and "--target" not in err
    assert err == ("stampgen: error: world far: the target (900, 0) is (900, 0) cm from the "
                   "start pose; the firmware holds goals within -500..500 cm of its start\n")


# ---- --json on tokenize and emulate: what the text says, for a script ------------------------

ECHO = "' {$STAMP BS2}\n' {$PBASIC 2.5}\nx VAR Byte\nDEBUGIN DEC x\nDEBUG DEC x * 2, CR\nEND\n"


def test_tokenize_json_one_object_per_source(tmp_path: Path) -> None:
    import json

    from stampgen.pbasic import tokenize

    good = tmp_path / "echo.bs2"
    good.write_text(ECHO)
    bad = tmp_path / "bad.bs2"
    bad.write_text("' {$STAMP BS2}\n' {$PBASIC 2.5}\nx = 5 +\n")
    code, text, _ = run("tokenize", str(good))
    code, out, err = run("tokenize", str(good), str(bad), str(tmp_path / "gone.bs2"), "--json")
    assert code == 2  # the missing file outranks the compile error (1)
    rows = [json.loads(line) for line in out.splitlines()]
    assert [r["source"] for r in rows] == [str(good), str(bad), str(tmp_path / "gone.bs2")]
    program = tokenize(ECHO)
    first = rows[0]
    assert first["ok"] is True and first["error"] is None
    assert (first["module"], first["pbasic"], first["debug"]) == ("BS2", 2.5, True)
    assert first["packets"] == len(program.packets)
    assert f"{first['eeprom_bytes']} of 2048 EEPROM bytes used" in text  # same as the text
    assert first["ram_bits"] == 8  # x VAR Byte
    assert first["outputs"] == [str(tmp_path / "echo.bin")]
    assert rows[1]["ok"] is False and rows[1]["error"]["line"] == 3
    assert (rows[1]["error"]["code"], rows[1]["error"]["message"]) == (174, "Label is missing ':'")
    assert rows[2]["error"] == {"message": f"{tmp_path / 'gone.bs2'}: no such file"}
    assert "error 174" in err  # the human report still goes to stderr
    assert run("tokenize", str(good), "--json", "--map")[0] == 2


def test_emulate_json_holds_the_debug_output_and_the_stats(tmp_path: Path) -> None:
    import json

    src = tmp_path / "echo.bs2"
    src.write_text(ECHO)
    code, text, err = run("emulate", str(src), "--input", r"21\r", "--stats")
    assert code == 0 and text == "42\n"
    stats = json.loads(err.splitlines()[-1])
    code, out, _ = run("emulate", str(src), "--input", r"21\r", "--json")
    assert code == 0
    (line,) = out.splitlines()  # one object, and no DEBUG streamed around it
    doc = json.loads(line)
    assert doc["debug"] == "42\n" and doc["debug_bytes"] == 3  # "42" and CR
    assert doc["reason"] == "end" and doc["crash"] is None and doc["program"] == str(src)
    assert doc["virtual_s"] == stats["virtual_s"] and doc["statements"] == stats["statements"]
    doc = json.loads(run("emulate", str(src), "--input", r"21\r", "--json", "--raw")[1])
    assert doc["debug"] == "42\r"
    doc = json.loads(run("emulate", str(src), "--json")[1])  # no input: it waits
    assert doc["reason"] == "input" and doc["debug"] == ""


# ---- -v/--verbose and -q/--quiet on every command; shell completion --------------------------

def test_every_command_takes_verbose_and_quiet() -> None:
    for name, text in _all_help().items():
        assert "-v, --verbose" in text and "-q, --quiet" in text, name
    code, _, err = run("tokenize", "-v", "-q", "x.bs2")
    assert code == 2 and "give -v/--verbose or -q/--quiet, not both" in err


def test_quiet_drops_notes_and_summaries_never_errors_or_warnings(tmp_path: Path) -> None:
    src = tmp_path / "wait.bs2"
    src.write_text("' {$STAMP BS2}\nDO\nPAUSE 1000\nLOOP\n")
    code, out, err = run("emulate", str(src), "--max-time", "1")
    assert code == 0 and "stampgen: note: stopped at the virtual time limit (1 s)" in err
    assert run("emulate", str(src), "--max-time", "1", "-q") == (0, "", "")
    assert run("emulate", str(src), "--max-time", "1")[2] == err  # the level is per command
    code, _, err = run("emulate", "-q", str(tmp_path / "gone.bs2"))
    assert (code, err) == (2, f"stampgen: error: {tmp_path / 'gone.bs2'}: no such file\n")
    code, _, err = run("build", "-q", "--fr", "50", "--timing", "model", "-o", str(tmp_path))
    assert code == 0
    assert err == "stampgen: warning: --fr: not used by the path_following template (ignored)\n"
    hello = tmp_path / "hello.bs2"
    hello.write_text(HELLO)
    code, _, err = run("flash", str(hello), "--port", "bs2sim://", "-q")
    assert (code, err) == (0, "")


def test_verbose_adds_the_packets_and_the_full_paths(tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # -o rel below is relative
    hello = tmp_path / "hello.bs2"
    hello.write_text("' {$STAMP BS2}\n" + "DEBUG \"0123456789\"\n" * 4)
    code, _, err = run("flash", str(hello), "--port", "bs2sim://", "-v")
    assert code == 0, err
    lines = [ln for ln in err.splitlines() if " echoed and acknowledged (" in ln]
    total = int(err.split("flashed ")[1].split()[0])  # the summary's packet count
    assert total > 1 and lines == [
        f"stampgen: packet {i}/{total} echoed and acknowledged ({18 * i}/{18 * total} bytes)"
        for i in range(1, total + 1)]
    code, _, err = run("build", "-v", "--timing", "model", "-o", "rel", "--name", "v")
    assert code == 0
    assert f"stampgen: its build record is {Path('rel/v.json').resolve()}" in err
    src = tmp_path / "e.bs2"
    src.write_text(HELLO)
    code, out, err = run("emulate", str(src), "-v")
    assert out == "hi" and '"reason": "end"' in err  # the --stats line


def test_shell_completion_works_and_is_documented() -> None:
    env = {"_STAMPGEN_COMPLETE": "bash_complete", "COMP_WORDS": "stampgen sim",
           "COMP_CWORD": "1"}
    code, out, err = run(env=env)
    assert code == 0 and out.strip() == "plain,simulate", err  # was: the help, as an Exit(0)
    env.update(COMP_WORDS="stampgen emulate --max", COMP_CWORD="2")
    assert run(env=env)[1].strip() == "plain,--max-time"
    text = " ".join(run("--help")[1].split())
    assert 'eval "$(_STAMPGEN_COMPLETE=bash_source stampgen)"' in text


def test_a_missing_project_file_is_the_same_error(tmp_path: Path) -> None:
    gone = tmp_path / "gone.toml"
    code, _, err = run("config", env={"STAMPGEN_PROJECT": str(gone)})
    assert code == 2
    assert err == f"stampgen: error: {gone}: no such file ($STAMPGEN_PROJECT names it)\n"


def test_monitor_record_without_csv_is_not_silently_ignored(tmp_path: Path) -> None:
    code, _, err = run("build", "--timing", "model", "-o", str(tmp_path), "--name", "r")
    record = str(tmp_path / "r.json")
    code, _, err = run("monitor", "--port", "bs2sim://", "--record", record, "--duration", "0.1")
    assert code == 0
    assert f"stampgen: warning: --record {record} is only read with --csv FILE (ignored)" in err
