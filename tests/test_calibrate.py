"""`stampgen calibrate`: the procedure on simulated robots, the file it writes, the program it
flashes, and the hardware path against the virtual Stamp (bs2sim://)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from stampgen.cli import main
from stampgen.design.calibrate import (
    COUNT_LOOPS,
    PortRig,
    SimRig,
    _dense,
    program_image,
    run_procedure,
    step_period,
)
from stampgen.design.robot import load_calibration
from stampgen.sim.firmware import build_firmware
from stampgen.sim.loop import run_image
from stampgen.sim.population import draw
from stampgen.sim.world import load_world
from stampgen.vm.devices import EventLog
from stampgen.vm.machine import Machine


def run(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, list(args))
    return result.exit_code, result.stdout, result.stderr


def test_calibration_program_drives_n_loops_then_answers_ok() -> None:
    m = Machine(program_image())
    log = m.attach(EventLog())
    m.run(until_us=200_000)
    assert m.debug_output == b"CAL READY\rOK\r"  # ready, and waiting for a command
    m.feed_input(b"851 649 7\r")
    m.run(until_us=2_000_000)
    pulses = [(e[2], e[3]) for e in log.events if e[0] == "pulse"]
    assert pulses == [(13, 1702), (12, 1298)] * 7  # widths in us: 2 per PULSOUT unit
    assert m.debug_output.endswith(b"OK\rOK\r")
    m.feed_input(b"990 100 1\r")  # out of range widths are held to 600..900
    m.run(until_us=3_000_000)
    assert [(e[2], e[3]) for e in log.events if e[0] == "pulse"][-2:] == [(13, 1800), (12, 1200)]


def test_dense_curve_passes_through_the_counts_and_follows_tanh() -> None:
    offs = [2, 4, 7, 10, 15, 22, 35, 60, 100]
    truth = [50 * math.tanh(k / 33.0) for k in offs]
    dense = dict(_dense(offs, truth))
    for k, r in zip(offs, truth, strict=True):
        assert dense[k] == pytest.approx(r, abs=1e-9)
    # between the counts the tanh shape, not a straight line (a chord misses 80 by ~1 rpm)
    assert dense[80] == pytest.approx(50 * math.tanh(80 / 33.0), abs=0.05)
    chord = np.interp(80, [60, 100], [truth[-2], truth[-1]])
    assert abs(chord - 50 * math.tanh(80 / 33.0)) > 0.5


@pytest.mark.parametrize("seed", [3, 11])
def test_procedure_recovers_the_hidden_robot(seed: int) -> None:
    truth = draw(seed)
    cal = run_procedure(SimRig(truth, seed=seed))
    # wheel base to 2 %, each wheel's floor speed (per air rpm of a 6.7 cm wheel) to 1.5 %
    assert cal.wheelbase_cm == pytest.approx(truth.wheelbase_cm, rel=0.02)
    for side in ("left", "right"):
        s = truth.servo(side)
        assert cal.scale[side] == pytest.approx(s.diameter_cm * (1 - s.slip) / 6.7, rel=0.015)
        lo, hi = cal.dead_band[side]
        assert lo - 1 <= s.center <= hi + 1
        # the written curve gives the true floor speed at full speed within 2 %
        robot = truth.robot()
        width = hi + 80 if side == "left" else lo - 80
        got = dict(cal.points[side])[width] * math.pi * 6.7 / 60
        assert got == pytest.approx(robot.wheel_speed(side, [width])[0], rel=0.02)


def test_calibrate_build_simulate_loop(tmp_path: Path) -> None:
    """The issue's loop for one robot: calibrate -> build --calibration -> simulate."""
    out = tmp_path / "cal.toml"
    code, _, err = run("calibrate", "--robot", "random:3", "-o", str(out))
    assert code == 0, err
    assert "wheel base" in err and out.is_file()
    robot = load_calibration(out)
    world = load_world("square")
    fw = build_firmware(1.0, 10.0, world, robot=robot, calibration=str(out))
    truth = draw(3)
    result = run_image(fw.image, world, robot=truth.robot(), params=truth.params())
    assert result.summary.final_error_cm < 5.0  # uncalibrated: 35 cm (test_sim_population)
    code, sim_out, _ = run("simulate", "--k1", "1", "--k2", "10", "--calibration", str(out),
                           "--robot", "random:3")
    assert code == 0 and "robot: random:3" in sim_out


def test_calibrate_option_errors(tmp_path: Path) -> None:
    code, _, err = run("calibrate", "-o", str(tmp_path / "c.toml"))
    assert code == 2 and "--robot SPEC" in err and "--port PORT" in err
    code, _, err = run("calibrate", "--robot", "random:1", "--port", "bs2sim://", "-o", "x")
    assert code == 2
    code, _, err = run("calibrate", "--robot", "random:q", "-o", str(tmp_path / "c.toml"))
    assert code == 2 and err.startswith("stampgen: error: --robot")
    assert not (tmp_path / "c.toml").exists()


def test_step_period_counts_the_pulse_widths() -> None:
    # RBB: 1.7 + 1.3 ms of pulses; a 650/650 spin sends 0.4 ms less per loop
    assert step_period(0.0246, 850, 650) == 0.0246
    assert step_period(0.0246, 650, 650) == pytest.approx(0.0242)
    assert COUNT_LOOPS * step_period(0.025, 850, 750) == pytest.approx(20.16)


def test_port_rig_talks_to_a_stamp(tmp_path: Path) -> None:
    """The hardware path end to end on the virtual Stamp inside stampgen (bs2sim://): flash
    the calibration program, drive it, read the user's answers. Real time: a few seconds."""
    asked: list[str] = []
    answers = iter(["", "201.5", "-3.5", "n"])

    def ask(q: str) -> str:
        asked.append(q)
        return next(answers)

    rig = PortRig("bs2sim://", ask, lambda s: None)
    try:
        assert rig.floor_run(850, 650, 10) == (201.5, -3.5)
        assert rig.wheel_turns("left", 750, 750, 5) is False
    finally:
        rig.close()
    assert "ahead" in asked[1] and "left" in asked[2] and "turn at all" in asked[3]
