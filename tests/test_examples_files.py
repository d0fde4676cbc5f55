"""The files in examples/ work as their comments say: a waypoint tour, a calibration file, a
world with a tin, and a custom template built from outside stampgen's own templates."""

from __future__ import annotations

import json
import re
from pathlib import Path

from click.testing import CliRunner

from stampgen.cli import main
from stampgen.vm import emulate

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def run(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, list(args), prog_name="stampgen")
    return result.exit_code, result.stdout, result.stderr


def test_custom_template_builds_with_the_robots_numbers_and_runs(tmp_path: Path) -> None:
    code, out, err = run("build", "--template", str(EXAMPLES / "square_dance.bs2.j2"),
                         "--distance", "30", "--timing", "model", "-o", str(tmp_path))
    assert code == 0, err
    assert "not used by" not in err  # a user's template may read any option
    source = (tmp_path / "square_dance.bs2").read_text()
    assert source.startswith("' {$STAMP BS2}\n")  # stampgen's own header, included
    assert "from template square_dance.bs2.j2." in source
    assert "--template " in source and "--distance 30" in source  # how to regenerate it
    record = json.loads((tmp_path / "square_dance.json").read_text())
    # eq. (3): 30 cm at the default robot's top speed, 16.50 cm/s, in passes of 24.6 ms
    # (1.7 + 1.3 ms of pulses, 1.6 ms of statements, PAUSE 20): 30 / 16.50 / 0.0246 = 73.9 -> 74
    assert abs(record["timing"]["period_ms"] - 24.6) < 0.05
    assert re.search(r"^SidePulses\s+CON 74\b", source, flags=re.M)
    debug = emulate(source, max_time=40).debug.decode()
    assert debug.startswith("Square dance: 4 sides of 74 pulses\r")
    assert debug.endswith("side 4 done\r")


def test_a_custom_template_without_its_header_or_loop_is_one_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.bs2.j2"
    bad.write_text("' {$STAMP BS2}\nDEBUG \"x\"\n")
    code, _, err = run("build", "--template", str(bad), "-o", str(tmp_path))
    assert code == 2 and err.strip() == (
        f"stampgen: error: {bad}:1: first line must be '{{#- stampgen: KIND | summary -#}}' "
        "with KIND navigation or utility")
    bad.write_text("{#- stampgen: utility | no loop -#}\n{% include \"_header.bs2.j2\" %}\n"
                   "DEBUG \"x\"\nEND\n")
    code, _, err = run("build", "--template", str(bad), "-o", str(tmp_path))
    assert code == 2 and "needs a 'Main:' label right before its servo loop" in err
    code, _, err = run("build", "--template", str(tmp_path / "none.bs2.j2"))
    assert code == 2 and err.strip().endswith("none.bs2.j2: no such file")
    assert not list(tmp_path.glob("*.bs2"))  # nothing written


def test_waypoint_and_calibration_examples(tmp_path: Path) -> None:
    code, _, err = run("build", "--waypoints", str(EXAMPLES / "square.txt"), "--calibration",
                       str(EXAMPLES / "mybot.toml"), "--timing", "model", "-o", str(tmp_path))
    assert code == 0, err
    name = "path_k1_1_k2_10_wp_square_timing_model_cal_mybot.json"
    record = json.loads((tmp_path / name).read_text())
    assert [w["cm"] for w in record["waypoints"]] == [[60, 0], [60, 60], [0, 60], [0, 0]]
    assert record["robot"]["wheelbase_cm"] == 10.5
    assert "mybot.toml" in record["robot"]["source"]


def test_the_tin_world_is_driven_around() -> None:
    code, out, err = run("simulate", "--k1", "1", "--k2", "10", "--world",
                         str(EXAMPLES / "can_world.toml"), "--json")
    assert code == 0, err
    summary = json.loads(out)
    assert summary["reached"] and summary["collisions"] == 0
