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
    assert info.value.exit_code == 1
    assert info.value.message == f"{tmp_path / 'f'}: cannot read (Permission denied)"
