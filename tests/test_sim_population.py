"""The robot population (stampgen.sim.population) and `simulate --robot/--robots`."""

from __future__ import annotations

import json
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from stampgen.cli import main
from stampgen.cli_errors import exit_code, message
from stampgen.design.robot import DEFAULT_ROBOT
from stampgen.sim.errors import SimValueError
from stampgen.sim.population import (
    ServoTruth,
    Truth,
    draw,
    parse_robot_spec,
    truth_from_mapping,
    truth_toml,
)
from stampgen.sim.robot import BoeBot, RobotParams
from stampgen.sim.world import load_world

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib


def run(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, list(args))
    return result.exit_code, result.stdout, result.stderr


def test_draw_is_deterministic_per_seed_and_seeds_differ() -> None:
    assert draw(5) == draw(5)
    assert draw(5) != draw(6)
    raw = draw(5, centred=False)
    # centring moves only the centres: every other hidden parameter is the same robot's
    assert replace(raw, name="x", left=replace(raw.left, center=0), right=replace(
        raw.right, center=0)) == replace(draw(5), name="x", left=replace(
            draw(5).left, center=0), right=replace(draw(5).right, center=0))


def test_population_stays_in_the_documented_ranges() -> None:
    robots = [draw(s) for s in range(300)]
    for t in robots:
        assert 10.3 <= t.wheelbase_cm <= 10.9 and 30 <= t.tau_ms <= 150
        assert 0 <= t.battery_sag_per_min <= 0.03 and 0.005 <= t.jitter <= 0.03
        assert 0.2 <= t.heading_walk_deg <= 1.0
        for side, s in (("left", t.left), ("right", t.right)):
            assert 1 <= s.dead_forward <= 4 and 1 <= s.dead_reverse <= 4
            assert 25 <= s.delta0_forward <= 45 and 25 <= s.delta0_reverse <= 45
            # level 44..60, ×(1 ± 0.10) per servo, ×(1 ± 0.06) per direction
            assert 44 * 0.9 * 0.94 <= s.rpm_forward <= 60 * 1.1 * 1.06
            assert 6.5 * 0.995 <= s.diameter_cm <= 6.9 * 1.005 and 0 <= s.slip <= 0.02
            # centred: 750 lies inside the dead band, so the wheel stands still at 750
            lo, hi = ((-s.dead_forward, s.dead_reverse) if side == "left"
                      else (-s.dead_reverse, s.dead_forward))
            assert lo <= s.center - 750 <= hi
    for s in range(300):
        raw = draw(s, centred=False)
        assert all(abs(x.center - 750) <= 15 for x in (raw.left, raw.right))
    # the spread is real: left/right top speeds differ by more than 5 % on many robots
    mismatch = [abs(t.left.rpm_forward / t.right.rpm_forward - 1) for t in robots]
    assert 0.2 < np.mean(np.array(mismatch) > 0.05) < 0.8


def test_centred_robot_stands_still_at_750_uncentred_creeps() -> None:
    creeping = 0
    for seed in range(40):
        t = draw(seed).robot()
        assert t.wheel_speed("left", [750])[0] == 0 and t.wheel_speed("right", [750])[0] == 0
        u = draw(seed, centred=False).robot()
        creeping += abs(u.wheel_speed("left", [750])[0]) > 0
    assert creeping > 30  # |offset| up to 15 units vs a dead band of 1..4: most creep


def test_truth_speed_curve_against_hand_values() -> None:
    s = ServoTruth(center=752, rpm_forward=50, rpm_reverse=40, delta0_forward=30,
                   delta0_reverse=20, dead_forward=2, dead_reverse=3, diameter_cm=6.0,
                   slip=0.1)
    c = math.pi * 6.0 * 0.9 / 60  # cm/s per rpm after slip
    # left (forward = wider): 800 is 48 units forward, 2 of them dead band
    assert s.speed(1, np.array([800]))[0] == pytest.approx(50 * math.tanh(46 / 30) * c)
    assert s.speed(1, np.array([700]))[0] == pytest.approx(-40 * math.tanh(49 / 20) * c)
    assert s.speed(1, np.array([753.9, 749.1]))[0] == 0  # inside the asymmetric dead band
    # right (forward = narrower): 700 drives forward
    assert s.speed(-1, np.array([700]))[0] == pytest.approx(50 * math.tanh(50 / 30) * c)


def test_default_truth_is_the_design_model() -> None:
    """Truth() has the ideal robot's numbers: its tables equal the design model's curve."""
    widths = np.arange(600, 900)
    t = Truth().robot()
    for side in ("left", "right"):
        got = t.wheel_speed(side, widths)
        assert np.allclose(got, DEFAULT_ROBOT.wheel_speed(side, widths), atol=1e-9)


def test_truth_file_round_trip_and_errors(tmp_path: Path) -> None:
    t = draw(11)
    assert truth_from_mapping(tomllib.loads(truth_toml(t)), "x") == t
    f = tmp_path / "bot.toml"
    f.write_text("wheelbase_cm = 10.2\n[left]\ncenter = 760\n")
    got = parse_robot_spec(str(f))
    assert got is not None and got.wheelbase_cm == 10.2 and got.left.center == 760
    assert got.right == ServoTruth()
    f.write_text("[left]\ncentre = 760\n")
    with pytest.raises(SimValueError, match=r"left.centre: unknown key"):
        parse_robot_spec(str(f))
    f.write_text("wheelbase_cm = 40\n")
    with pytest.raises(SimValueError, match=r"wheelbase_cm: must be a number in \[8, 14\]"):
        parse_robot_spec(str(f))
    for bad in ("random:", "random:x", "random:1:raw", "nonesuch.toml"):
        with pytest.raises(SimValueError, match=f"^robot {bad!r}: ") as err:
            parse_robot_spec(bad)
        assert message(err.value).startswith(f"--robot {bad!r}: ") and exit_code(err.value) == 2
    assert parse_robot_spec("ideal") is None
    assert parse_robot_spec("random:4:uncentred") == draw(4, centred=False)


def test_battery_sag_and_jitter_scale_each_pulse() -> None:
    world = load_world("square")
    base = BoeBot(world, DEFAULT_ROBOT, RobotParams())
    sag = BoeBot(world, DEFAULT_ROBOT, RobotParams(sag_per_s=0.01))
    for bot in (base, sag):
        bot.pulse(10e6, 13, 1700.0)  # width 850 at t = 10 s
    assert sag._pending[0][2] == pytest.approx(base._pending[0][2] * 0.9)  # 1 - 0.01 * 10
    speeds = []
    for seed in range(200):
        jit = BoeBot(world, DEFAULT_ROBOT, RobotParams(seed=seed, jitter=0.02))
        jit.pulse(0.0, 13, 1700.0)
        speeds.append(jit._pending[0][2] / base._pending[0][2])
    assert np.std(speeds) == pytest.approx(0.02, rel=0.25) and abs(np.mean(speeds) - 1) < 0.005


def test_simulate_says_ideal_robot_and_random_robot_misses() -> None:
    code, out, err = run("simulate", "--k1", "1", "--k2", "10", "--json")
    assert code == 0, err
    assert json.loads(out)["robot"] == "ideal robot"
    code, out, err = run("simulate", "--k1", "1", "--k2", "10")
    assert "robot: ideal robot" in out
    code, out, err = run("simulate", "--k1", "1", "--k2", "10", "--robot", "random:3", "--json")
    doc = json.loads(out)
    # robot 3's servos differ by ~10 % in top speed: uncalibrated it curves far off
    assert doc["robot"] == "random:3" and not doc["reached"] and doc["final_error_cm"] > 10


def test_simulate_robots_summary_and_exit_codes(tmp_path: Path) -> None:
    plot = tmp_path / "pop.png"
    code, out, err = run("simulate", "--k1", "1", "--k2", "10", "--robots", "3", "--seed", "2",
                         "--json", "--plot", str(plot))
    assert code == 1
    doc = json.loads(out)
    assert doc["robots"] == 3 and doc["seeds"] == [2, 4]
    assert set(doc["final_error_cm"]) == {"median", "p90", "max"}
    assert len(doc["failed_seeds"]) == 3 - doc["reached"]
    assert err.strip().splitlines()[-1].startswith("FAILED:")
    assert plot.read_bytes()[:4] == b"\x89PNG"
    # each robot of the population is the one --robot random:SEED replays
    _, one, _ = run("simulate", "--k1", "1", "--k2", "10", "--robot", "random:3", "--json")
    _, pop, _ = run("simulate", "--k1", "1", "--k2", "10", "--robots", "1", "--seed", "3",
                    "--json")
    assert json.loads(pop)["final_error_cm"]["max"] == json.loads(one)["final_error_cm"]
    code, out, _ = run("simulate", "--k1", "1", "--k2", "10", "--robots", "2",
                       "--min-success", "0")
    assert code == 0 and out.strip().splitlines()[-1].startswith("ok:")
    code, _, err = run("simulate", "--k1", "1", "--k2", "10", "--robots", "2",
                       "--min-success", "1.5")
    assert code == 2 and "--min-success must be a fraction" in err


def test_simulate_robot_option_errors() -> None:
    code, _, err = run("simulate", "--k1", "1", "--k2", "10", "--robot", "random:zz")
    assert code == 2 and err.startswith("stampgen: error: --robot")
    code, _, err = run("simulate", "--k1", "1", "--k2", "10", "--robot", "random:1",
                       "--trim-left", "5")
    assert code == 2 and "ideal robot only" in err
    code, out, _ = run("simulate", "--help-robot")
    assert code == 0 and "random:SEED" in out and "Dead band" in out and "[left]" in out
