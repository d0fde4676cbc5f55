"""`stampgen simulate` and `stampgen sweep` through the command line (click's CliRunner)."""

from __future__ import annotations

import csv
import io
import json
import math
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from stampgen.cli import main
from stampgen.errors import StampgenError

CORPUS = Path(__file__).resolve().parents[1].parent / "shared" / "corpus"
FORWARD = str(CORPUS / "boebot_forward.json")  # RBB's 122-loop forward run (a corpus image)


def run(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, list(args))
    return result.exit_code, result.stdout, result.stderr


def test_simulate_an_image_json(tmp_path: Path) -> None:
    world = tmp_path / "line.toml"
    world.write_text("[start]\nx = 0\ny = 0\n[target]\nx = 50\ny = 0\ntolerance_cm = 2\n")
    code, out, err = run("simulate", FORWARD, "--world", str(world), "--json")
    assert code == 0, err
    summary = json.loads(out)
    # 3 s at full speed: ~50 cm, so the 50 cm target is reached (within 2 cm) by dead time alone
    assert summary["reached"] is True and summary["final_error_cm"] < 2.0
    assert summary["ended"] == "end" and summary["collisions"] == 0
    assert summary["min_clearance_cm"] is None  # nothing in this world to keep clear of
    assert {"time_s", "path_length_cm", "virtual_s", "wall_s", "loop_period_ms"} <= set(summary)
    assert summary["k1"] is None  # a bare image: the gains are unknown, no host model overlay


def test_simulate_text_trace_and_plot(tmp_path: Path) -> None:
    trace, plot = tmp_path / "run.csv", tmp_path / "out" / "run.png"
    code, out, err = run(
        "simulate", FORWARD, "--world", "square", "--trace", str(trace), "--plot", str(plot)
    )
    assert code == 1, err  # a failed mission: the trace and plot are still written
    assert out.startswith("square: did NOT reach the target (100, 50)")
    # 122 loops at full speed end ~50 cm along x: sqrt(50² + 50²) ≈ 70.7 cm from (100, 50)
    last = out.splitlines()[-1]
    assert last.startswith("FAIL: did not reach the target: final error 70.")
    assert last.endswith(" cm (tolerance 3 cm); the program ended (END) at 5.00 s")
    rows = list(csv.DictReader(io.StringIO(trace.read_text())))
    assert list(rows[0]) == [
        "t_s",
        "x_cm",
        "y_cm",
        "theta_deg",
        "pulse_left",
        "pulse_right",
        "in9_ir_left",
        "in0_ir_right",
    ]
    assert len(rows) == 123  # one per loop (122), and the robot at rest after the END
    assert {r["pulse_left"] for r in rows[1:-1]} == {"850"}
    assert float(rows[-1]["x_cm"]) == pytest.approx(50.2, abs=0.5)
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "the plot has no host-model path: the gains are unknown" in err  # a bare image


def test_simulate_text_names_an_overlap() -> None:
    """Path following straight through square_obstacle's can: the text says it ran into it."""
    code, out, err = run(
        "simulate", "--k1", "1", "--k2", "10", "--template", "path_following", "--world",
        "square_obstacle",
    )  # fmt: skip
    assert code == 1, err  # it may end at the target, but it hit the can on the way
    assert "the body ran into an obstacle by up to " in out and "1 collision" in out
    assert out.splitlines()[-1].startswith("FAIL: 1 collision (the body touched an obstacle")


def test_simulate_builds_firmware_with_k1_k2() -> None:
    code, out, err = run("simulate", "--k1", "1", "--k2", "10", "--world", "square", "--json")
    assert code == 0, err
    s = json.loads(out)
    assert (s["k1"], s["k2"]) == (1.0, 10.0) and s["firmware"].startswith("path_k1_1_k2_10")
    assert s["host_max_deviation_cm"] < 5.0  # the host model was run for the same gains
    assert s["final_error_cm"] < 10.0 and s["ended"] == "end"  # it drove there and stopped


@pytest.mark.parametrize(
    ("args", "code", "needle"),
    [
        (["simulate"], 2, "give PROGRAM, or both --k1 and --k2"),
        (["simulate", FORWARD, "--k1", "1"], 2, "not both"),
        (["simulate", "--k1", "1"], 2, "both --k1 and --k2"),
        (["simulate", FORWARD, "--world", "mars"], 2, "mars: no such file, and not a bundled"),
        (["simulate", FORWARD, "--max-time", "0"], 2, "--max-time must be a positive"),
        (["simulate", FORWARD, "--tau-ms", "-5"], 2, "--tau-ms must be in [0, 1000]"),
        (["simulate", FORWARD, "--trim-left", "nan"], 2, "--trim-left must be in [-50, 50]"),
        (["simulate", "--k1", "-1", "--k2", "10"], 2, "--k1"),
        (["simulate", "--k1", "1", "--k2", "10", "--hold", "0"], 2, "--hold = 0: must be 1..15"),
        (["sweep", "--k1", "1:2", "--k2", "1"], 2, "--k1 '1:2': expected A:B:N"),
        (["sweep", "--k1", "1", "--k2", "1", "--period-ms", "0.1"], 2, "--period-ms must be"),
        (["sweep", "--k1", "1", "--k2", "1", "--world", "nope"], 2, "not a bundled world"),
    ],
)
def test_bad_input(args: list[str], code: int, needle: str) -> None:
    got, out, err = run(*args)
    assert got == code
    assert needle in err and err.startswith("stampgen: error: ")
    assert "Traceback" not in err and out == ""


def test_simulate_exit_codes_follow_the_mission(tmp_path: Path) -> None:
    """0 only for target reached without collision; 1 (reason on the last line) for a miss, a
    crash or a program that waits for input that never comes; 2 for a usage error."""
    head = "' {$STAMP BS2}\n' {$PBASIC 2.5}\n"
    line = tmp_path / "line.toml"
    line.write_text("[start]\nx = 0\ny = 0\n[target]\nx = 50\ny = 0\ntolerance_cm = 2\n")
    code, out, _ = run("simulate", FORWARD, "--world", str(line))
    assert code == 0 and out.splitlines()[-1] == "PASS: reached the target with no collision"
    crash = tmp_path / "crash.bs2"  # overwrites its first instruction, then loops back to it
    crash.write_text(head + "DO\n WRITE 2046, 255\n WRITE 2045, 255\nLOOP\n")
    code, out, _ = run("simulate", str(crash), "--world", str(line))
    assert code == 1 and out.splitlines()[-1].startswith("FAIL: the program crashed at 0.")
    assert "did not reach the target: final error 50.0 cm (tolerance 2 cm)" in out  # never moved
    waits = tmp_path / "waits.bs2"
    waits.write_text(head + "n VAR Byte\nDEBUGIN DEC n\n")
    code, out, err = run("simulate", str(waits), "--world", str(line), "--json")
    assert code == 1 and json.loads(out)["passed"] is False
    assert err.strip() == (
        "stampgen: mission failed: did not reach the target: final error 50.0 cm "
        "(tolerance 2 cm); the program stopped waiting for serial input that never came at "
        "0.00 s"
    )
    code, _, err = run("simulate", FORWARD, "--max-time", "-1")
    assert code == 2 and err.startswith("stampgen: error: --max-time")


def test_bad_world_file_names_the_key(tmp_path: Path) -> None:
    world = tmp_path / "w.toml"
    world.write_text(
        '[start]\nx = 0\ny = 0\n[target]\nx = 5\ny = 0\n[[obstacles]]\ntype = "circle"\n'
    )
    code, _, err = run("simulate", FORWARD, "--world", str(world))
    assert code == 2  # a usage error, not a failed mission
    assert (
        err.strip()
        == f"stampgen: error: {world}: obstacles[0]: a circle needs center = [x, y] and radius"
    )


def test_sweep_text_json_csv(tmp_path: Path) -> None:
    out_csv = tmp_path / "grid.csv"
    code, out, err = run(
        "sweep",
        "--k1",
        "0.001:2:3",
        "--k2",
        "5:10:2",
        "--world",
        "square",
        "--max-time",
        "30",
        "--period-ms",
        "46",
        "--csv",
        str(out_csv),
    )
    assert code == 0, err
    # k1 = 0.001 barely moves (v = k1 d cos α, 0.1 cm/s at 112 cm; build refuses k1 = 0): 4 of
    # the 6 pairs succeed
    assert "6 (k1, k2) pairs" in out and "4 reach the target" in out
    rows = list(csv.DictReader(io.StringIO(out_csv.read_text())))
    assert len(rows) == 6 and {r["reached"] for r in rows if r["k1"] == "0.001"} == {"0"}
    code, out, _ = run(
        "sweep",
        "--k1",
        "0.001:2:3",
        "--k2",
        "5:10:2",
        "--max-time",
        "30",
        "--period-ms",
        "46",
        "--json",
        "--top",
        "2",
    )
    doc = json.loads(out)
    assert doc["pairs"] == 6 and doc["succeeded"] == 4 and len(doc["best"]) == 2
    assert doc["best"][0]["time_s"] <= doc["best"][1]["time_s"]


def test_sweep_verify_runs_the_best_pair_in_the_emulator() -> None:
    code, out, err = run(
        "sweep", "--k1", "1:2:2", "--k2", "10", "--max-time", "30", "--verify", "1", "--json"
    )
    assert code == 0, err
    doc = json.loads(out)
    (check,) = doc["verified"]
    assert (check["k1"], check["k2"]) == (doc["best"][0]["k1"], doc["best"][0]["k2"])
    assert {"host_time_s", "reached", "final_error_cm", "collisions"} <= set(check)
    assert check["final_error_cm"] < 10.0  # the built firmware drove to the target


def test_sweep_plot(tmp_path: Path) -> None:
    png = tmp_path / "sweep.png"
    code, _, err = run(
        "sweep",
        "--k1",
        "0.5:5:4",
        "--k2",
        "0:10:3",
        "--period-ms",
        "46",
        "--max-time",
        "20",
        "--plot",
        str(png),
    )
    assert code == 0, err
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_missing_matplotlib_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    from stampgen.sim.plot import pyplot

    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(StampgenError, match=r"pip install 'stampgen\[plot\]'"):
        pyplot()


@pytest.mark.parametrize(
    "args",
    [
        ["simulate", FORWARD, "--plot", "{dir}/run.png", "--trace", "{dir}/run.csv"],
        ["sweep", "--k1", "1", "--k2", "10", "--plot", "{dir}/sweep.png", "--csv", "{dir}/g.csv"],
    ],
)
def test_missing_matplotlib_through_the_cli(
    args: list[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Without matplotlib (the import fails): one line naming the extra, exit 1, and nothing
    written, not even the trace or CSV that needed no plotting (the check comes first)."""
    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # `import matplotlib` raises ImportError
    code, out, err = run(*[a.format(dir=tmp_path) for a in args])
    assert code == 1 and out == ""
    assert err == (
        "stampgen: error: plotting needs matplotlib, which is not installed: "
        "pip install 'stampgen[plot]'\n"
    )
    assert list(tmp_path.iterdir()) == []


def test_sweep_progress_bars_count_pairs_and_verify_runs() -> None:
    """The sweep's bar advances to the grid size, the verify bar by one per emulated run."""
    from contextlib import contextmanager

    from stampgen.design.robot import DEFAULT_ROBOT
    from stampgen.sim.commands import sweep_command

    seen: dict[str, list[int]] = {}

    @contextmanager
    def progress(total: int, label: str):  # type: ignore[no-untyped-def]
        steps = seen.setdefault(label, [total])

        class Bar:
            def update(self, n: int) -> None:
                steps.append(n)

        yield Bar()

    sweep_command(
        "1:2:2", "10", "square", max_time=20.0, period_ms=None, stop_radius=None,
        robot=DEFAULT_ROBOT, verify=2, echo=lambda _: None, progress=progress,
    )  # fmt: skip
    assert seen["sweep"][0] == 2 and sum(seen["sweep"][1:]) == 2
    assert seen["verify"] == [2, 1, 1]


def test_progress_bars_only_on_a_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    """stderr a terminal: a click bar that ends at 100 %; not a terminal: no bar at all."""
    from stampgen.cli import _terminal_progress

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    screen = Terminal()
    monkeypatch.setattr(sys, "stderr", screen)
    bar = _terminal_progress()
    assert bar is not None
    with bar(40_000, "sweep") as pairs:
        pairs.update(20_000)
        pairs.update(20_000)
    assert "sweep" in screen.getvalue() and "100%" in screen.getvalue()
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    assert _terminal_progress() is None


def test_sweep_in_a_world_with_an_obstacle_swerves_like_the_firmware() -> None:
    """square_obstacle: the can is on the start-target line. The firmware --verify builds there
    avoids it by eq. (5), so the host model does too: k1 = 1, k2 = 10 succeeds in both."""
    code, out, err = run(
        "sweep", "--k1", "1", "--k2", "10", "--world", "square_obstacle", "--max-time", "30",
        "--verify", "1", "--json",
    )  # fmt: skip
    assert code == 0, err
    doc = json.loads(out)
    assert doc["succeeded"] == 1
    (check,) = doc["verified"]
    assert check["reached"] and check["collisions"] == 0
    code, out, _ = run("sweep", "--k1", "1", "--k2", "10", "--world", "square_obstacle")
    assert "swerving by eq. (5)" in out


def test_help_texts_have_examples() -> None:
    for cmd in ("simulate", "sweep"):
        code, out, _ = run(cmd, "--help")
        assert code == 0 and "Examples:" in out and "--world" in out
    code, out, _ = run("simulate", "--help-world")
    assert code == 0 and "[[obstacles]]" in out and "square_obstacle" in out


def test_figures_command_writes_three_pngs(tmp_path: Path) -> None:
    from stampgen.sim.figures import main as figures_main

    assert figures_main([str(tmp_path / "docs")]) == 0
    for n in (6, 7, 8):
        assert (tmp_path / "docs" / f"figure{n}.png").read_bytes()[:4] == b"\x89PNG"


def test_trace_carries_the_firmwares_telemetry_estimate(tmp_path: Path) -> None:
    """Built with --telemetry 5: the trace shows the firmware's dead-reckoned pose beside the
    simulated truth, in world axes (the world below starts at (20, 10) facing +y)."""
    world = tmp_path / "w.toml"
    world.write_text("[start]\nx = 20\ny = 10\ntheta_deg = 90\n[target]\nx = 0\ny = 90\n")
    trace, png = tmp_path / "t.csv", tmp_path / "t.png"
    code, out, err = run(
        "simulate",
        "--k1",
        "1",
        "--k2",
        "10",
        "--telemetry",
        "5",
        "--world",
        str(world),
        "--trace",
        str(trace),
        "--plot",
        str(png),
        "--json",
    )
    assert code == 0, err
    assert "note" not in err  # built here: the host model's path is on the plot
    rows = [r for r in csv.DictReader(io.StringIO(trace.read_text())) if r["est_x_cm"]]
    assert len(rows) > 50
    # the estimate tracks the truth to within a few cm all the way (dead reckoning is good
    # on a clean floor), and ends near the target that the firmware believes it reached
    worst = max(
        math.hypot(float(r["est_x_cm"]) - float(r["x_cm"]), float(r["est_y_cm"]) - float(r["y_cm"]))
        for r in rows
    )
    assert worst < 3.0
    last = rows[-1]
    assert math.hypot(float(last["est_x_cm"]) - 0.0, float(last["est_y_cm"]) - 90.0) < 1.5
    assert json.loads(out)["final_error_cm"] < 3.0


def test_simulate_a_built_program_reads_its_record(tmp_path: Path) -> None:
    """`stampgen build` writes NAME.bs2 and NAME.json; simulate takes the gains from the JSON
    and warns when the firmware's target is not the world's."""
    code, _, err = run(
        "build", "--k1", "1", "--k2", "10", "--target", "100", "50", "-o", str(tmp_path)
    )
    assert code == 0, err
    bs2 = str(tmp_path / "path_k1_1_k2_10.bs2")
    code, out, err = run("simulate", bs2, "--world", "square", "--json")
    assert code == 0 and "warning" not in err
    s = json.loads(out)
    assert (s["k1"], s["k2"]) == (1.0, 10.0) and "host_max_deviation_cm" in s
    code, out, err = run("simulate", bs2, "--world", "waypoints_box", "--json")
    assert code == 1  # it drives to its own (100, 50), not to the box's waypoints
    assert "warning: the firmware drives to (100, 50) cm from its start" in err
    assert json.loads(out)["passed"] is False
    assert err.splitlines()[-1].startswith("stampgen: mission failed: did not reach the target")
