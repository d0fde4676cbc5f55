"""stampgen.toml: project defaults, their precedence, their errors, and `stampgen config`."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from stampgen.cli import main


@pytest.fixture()
def project(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A class folder with a project file, the test working in a sub-folder of it."""
    monkeypatch.delenv("STAMPGEN_PROJECT", raising=False)
    monkeypatch.delenv("STAMPGEN_PORT", raising=False)
    sub = tmp_path / "student" / "week1"
    sub.mkdir(parents=True)
    monkeypatch.chdir(sub)
    return tmp_path / "stampgen.toml"


def run(*args: str, env: dict[str, str] | None = None) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, list(args), prog_name="stampgen", env=env)
    return result.exit_code, result.stdout, result.stderr


def test_a_parent_folders_project_file_sets_build_defaults(project: Path) -> None:
    project.write_text('k1 = 2\noutput = "designs"\n[build]\ntelemetry = 5\ntiming = "model"\n')
    code, out, err = run("build")
    assert code == 0, err
    # k1 and telemetry from the file name the output; "designs" is the project's folder, not cwd's
    made = project.parent / "designs" / "path_k1_2_k2_10_tlm_5_timing_model.bs2"
    assert made.is_file(), out
    record = json.loads(made.with_suffix(".json").read_text())
    assert record["parameters"]["k1"] == 2 and record["parameters"]["telemetry_every"] == 5
    code, out, err = run("build", "--k1", "3")  # the command line wins
    assert code == 0, err
    assert (project.parent / "designs" / "path_k1_3_k2_10_tlm_5_timing_model.bs2").is_file()


def test_a_command_table_wins_over_a_shared_key_whatever_the_order(project: Path) -> None:
    project.write_text('[simulate]\nworld = "square_obstacle"\n[sweep]\n')
    project.write_text('world = "square"\n' + project.read_text())
    code, out, _ = run("config", "--json")
    assert code == 0
    rows = {(r["command"], r["option"]): r for r in json.loads(out)["settings"]}
    assert rows["simulate", "--world"]["value"] == "square_obstacle"
    assert rows["simulate", "--world"]["source"] == f"{project.resolve()}:3"  # after line 1
    assert rows["sweep", "--world"]["value"] == ["square"]  # sweep takes several worlds
    assert rows["sweep", "--world"]["source"] == f"{project.resolve()}:1"


@pytest.mark.parametrize("text, message", [
    ("k3 = 1\n", "stampgen.toml:1: k3: unknown key (shared keys: port, stamp, calibration"),
    ("\n[build]\nk1 = 'fast'\n", "stampgen.toml:3: [build] k1 = 'fast': 'fast' is not a valid"),
    ("[build]\ntelemetry = 300\n", "stampgen.toml:2: [build] telemetry = 300: 300 is not in"),
    ("[buld]\nk1 = 1\n", "stampgen.toml:1: [buld]: no such command (commands: build,"),
    ("[build]\n\nwarp = 9\n", "stampgen.toml:3: [build] warp: not an option of `stampgen build`"),
    ("[build]\ntarget = 5\n", "stampgen.toml:2: [build] target = 5: must be a list of 2 values"),
    ("[build]\njson = 1\n", "stampgen.toml:2: [build] json = 1: must be true or false"),
    ("k1 = [1, 2]\n", "stampgen.toml:1: k1: must be a single value, got list"),
    ("k1 = \n", "stampgen.toml: invalid TOML: "),
])
def test_a_bad_project_file_is_one_line_naming_the_line(project: Path, text: str,
                                                       message: str) -> None:
    project.write_text(text)
    code, out, err = run("build", "--timing", "model")
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith(f"stampgen: error: {project.resolve().parent}/") and message in err, err


def test_the_environment_wins_over_the_project_file_and_config_says_so(project: Path) -> None:
    project.write_text('port = "bs2sim://"\n')
    code, out, _ = run("config")
    assert code == 0
    assert out.splitlines()[0] == f"project file: {project.resolve()}"
    line = next(x for x in out.splitlines() if x.split()[:2] == ["flash", "--port"])
    assert line.split()[2:] == ["bs2sim://", f"{project.resolve()}:1"]
    code, out, _ = run("config", env={"STAMPGEN_PORT": "/dev/ttyUSB9"})
    line = next(x for x in out.splitlines() if x.split()[:2] == ["monitor", "--port"])
    assert line.split()[2:] == ["/dev/ttyUSB9", "$STAMPGEN_PORT"]
    code, out, _ = run("config", env={"STAMPGEN_PROJECT": "none"})
    assert out.splitlines()[0].startswith("project file: none")


def _hello(folder: Path, directive: str) -> Path:
    src = folder / "hello.bs2"
    src.write_text(f"' {{$STAMP BS2}}\n' {{$PBASIC 2.5}}\n{directive}DEBUG \"hi\"\n")
    return src


def test_the_programs_port_directive_is_the_last_resort(project: Path) -> None:
    src = _hello(project.parent, "' {$PORT COM7}\n")
    # nothing else names a port: the directive's COM7 is tried (and is not on this machine)
    code, _, err = run("flash", str(src), "--no-progress")
    assert code != 0
    assert "port COM7 from the program's {$PORT COM7} directive" in err
    assert "COM7: no such port" in err
    # the project file's port wins over the directive: the virtual Stamp takes the download
    project.write_text('port = "bs2sim://"\n')
    code, _, err = run("flash", str(src), "--no-progress")
    assert code == 0, err
    assert "directive" not in err and "every packet acknowledged" in err


def test_project_defaults_are_not_reported_as_unused_options(project: Path) -> None:
    project.write_text("k1 = 2\n[build]\ntiming = \"model\"\n")
    code, _, err = run("build", "--template", "servo_centering")
    assert code == 0 and "not used by" not in err, err
    code, _, err = run("build", "--template", "servo_centering", "--k2", "3")
    assert "stampgen: warning: --k2: not used by the servo_centering template" in err


def test_the_readme_project_file_is_valid_and_does_what_it_says(project: Path) -> None:
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    section = readme.split("## A project file for a class", 1)[1]
    block = section.split("```toml\n", 1)[1].split("```", 1)[0]
    project.write_text(block)
    code, out, err = run("config", "--json")
    assert code == 0, err
    rows = {(r["command"], r["option"]): r for r in json.loads(out)["settings"]}
    assert rows["flash", "--port"]["value"] == "/dev/ttyUSB0"
    assert rows["sweep", "--calibration"]["value"] == str(project.parent / "mybot.toml")
    assert rows["simulate", "--world"]["value"] == "square_obstacle"
    assert rows["build", "--k1"]["value"] == 1.0
    assert rows["build", "--telemetry"]["value"] == 10
