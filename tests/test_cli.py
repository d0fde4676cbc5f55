"""The command line as a whole: help that teaches, one-line usage errors, no tracebacks."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from stampgen import __version__
from stampgen.cli import main


def run(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, list(args), prog_name="stampgen")
    return result.exit_code, result.stdout, result.stderr


def test_version() -> None:
    code, out, _ = run("--version")
    assert code == 0 and out.strip() == f"stampgen, version {__version__}"


def test_plain_stampgen_shows_help_and_succeeds() -> None:
    code, out, _ = run()
    assert code == 0
    assert "Typical session" in out and "build" in out and "virtual-stamp" in out


def test_every_command_has_teaching_help() -> None:
    for name, command in main.commands.items():
        code, out, err = run(name, "--help")
        assert code == 0, (name, err)
        assert out.startswith(f"Usage: stampgen {name}")
        assert command.short_help, name  # the index line `stampgen --help` shows


@pytest.mark.parametrize(
    "args, where",
    [
        (("bogus",), "stampgen --help"),
        (("--frob",), "stampgen --help"),
        (("emulate",), "emulate --help"),
        (("emulate", "--max-time", "soon", "x.bs2"), "emulate --help"),
        (("tokenize", "--nope", "x.bs2"), "tokenize --help"),
        (("build", "--k3", "1"), "build --help"),
        (("flash", "--port"), "flash --help"),
        (("sweep", "--k1"), "sweep --help"),
    ],
)
def test_usage_errors_are_one_line_exit_2(args: tuple[str, ...], where: str) -> None:
    code, out, err = run(*args)
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("stampgen: error: ") and where in lines[0]
    assert "Traceback" not in err


def test_python_dash_m_stampgen_is_the_same_command_line() -> None:
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "stampgen", "--help"], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("Usage: stampgen ")  # not "python -m stampgen" or "__main__.py"
    proc = subprocess.run([sys.executable, "-m", "stampgen", "tokenize", "no/such/file.bs2"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2  # a missing input file is a bad argument, for every command
    assert proc.stderr.strip() == "stampgen: error: no/such/file.bs2: no such file"
