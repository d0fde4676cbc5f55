"""`calibrate --port` end to end on the virtual Stamp with a simulated robot on its pins
(bs2sim://?robot=...): the flashed calibration program drives the robot, a scripted user reads
the robot as a person would (wheel turns to 1/8, a ruler to +-0.5 cm, an angle to +-3 degrees,
the errors `calibrate --robot` gives its readings), and the file comes out as the simulated
procedure's does."""

from __future__ import annotations

import math
import random
import time
from pathlib import Path

import pytest
import serial
from click.testing import CliRunner

from stampgen.bridge import register_url_handlers
from stampgen.bridge.urlhandler import protocol_bs2sim
from stampgen.cli import main
from stampgen.design.calibrate import (
    MOVE_RPM,
    calibrate_command,
    program_image,
    program_source,
)
from stampgen.design.robot import load_calibration


class User:
    """Answers calibrate's questions from the robot on the shared virtual Stamp `name`."""

    def __init__(self, name: str, seed: int) -> None:
        self.name = name
        self.rng = random.Random(seed)
        self.mark = (0.0, 0.0, 0.0)
        self.turns0 = 0.0
        self.asked: list[str] = []

    def robot(self):  # type: ignore[no-untyped-def]
        return protocol_bs2sim.stamps.get(self.name).robot

    def answer(self, q: str) -> str:
        self.asked.append(q)
        bot = self.robot()
        side = 0 if "left wheel" in q or "the left servo" in q else 1
        p = bot.pose
        if "did the" in q:
            return "y" if abs(bot.rpm[side]) > MOVE_RPM else "n"
        if "press Enter to start" in q:
            self.turns0 = bot.turns[side]
            return ""
        if q.startswith("turns of the"):
            return f"{round((bot.turns[side] - self.turns0) * 8) / 8:g}"
        if "press Enter" in q:  # a floor run or a spin: mark the pose
            self.mark = (p.x, p.y, p.theta)
            return ""
        x0, y0, th0 = self.mark
        dx, dy = p.x - x0, p.y - y0
        if "ahead" in q:
            ahead = dx * math.cos(th0) + dy * math.sin(th0)
            return f"{ahead + self.rng.uniform(-0.5, 0.5):.1f}"
        if "to the left" in q:
            left = -dx * math.sin(th0) + dy * math.cos(th0)
            return f"{left + self.rng.uniform(-0.5, 0.5):.1f}"
        if "total angle" in q:
            return f"{math.degrees(p.theta - th0) + self.rng.uniform(-3, 3):.0f}"
        raise AssertionError(f"unexpected question {q!r}")


def test_the_robot_on_the_pins_moves_with_the_program(tmp_path: Path) -> None:
    """A drive command over bs2sim:// moves the robot: 850/650 (full speed ahead) for 40
    loops (~1 s at 25 ms) takes the ideal robot some 15 cm (its 15 cm/s, minus the lag)."""
    program = tmp_path / "calibration.bs2"
    program.write_text(program_source(), encoding="utf-8")
    register_url_handlers()
    port = serial.serial_for_url(f"bs2sim://movetest?robot=ideal&speed=20&image={program}",
                                 timeout=5)
    try:
        stamp = protocol_bs2sim.stamps.get("movetest")
        deadline = time.monotonic() + 60
        buf = b""
        while b"OK\r" not in buf and time.monotonic() < deadline:
            buf += port.read(1)
        port.write(b"850 650 40\r")
        while buf.count(b"OK\r") < 2 and time.monotonic() < deadline:
            buf += port.read(1)
        assert buf.count(b"OK\r") == 2, buf
        pose = stamp.robot.pose
        assert 10.0 < pose.x < 20.0 and abs(pose.y) < 0.5  # the ideal robot goes straight
        assert stamp.robot.turns[0] == pytest.approx(stamp.robot.turns[1], rel=0.01)
        assert stamp.robot.turns[0] == pytest.approx(pose.x / (math.pi * 6.7), rel=0.05)
    finally:
        port.close()
        protocol_bs2sim.stamps.forget("movetest")


def test_calibrate_port_against_a_simulated_robot(tmp_path: Path) -> None:
    """The whole procedure (~16 minutes of robot time) at 200x: the file is close to the one
    `calibrate --robot random:7` writes: dead bands within a unit, the wheel base and each
    wheel's full-speed floor speed within 1.5 %."""
    sim = tmp_path / "sim.toml"
    result = CliRunner().invoke(main, ["calibrate", "--robot", "random:7", "-o", str(sim)])
    assert result.exit_code == 0, result.output
    sim_cal = calibrate_command("random:7", None, str(tmp_path / "again.toml"), None,
                                say=lambda s: None, ask=input)
    assert (tmp_path / "again.toml").read_text() == sim.read_text()
    user = User("cal7", seed=7)
    out = tmp_path / "port.toml"
    try:
        cal = calibrate_command(None, "bs2sim://cal7?robot=random:7&speed=200", str(out), None,
                                say=lambda s: None, ask=user.answer)
    finally:
        protocol_bs2sim.stamps.forget("cal7")
    assert out.read_text().startswith("# stampgen calibrate (robot on bs2sim://cal7")
    assert sum("did the" in q for q in user.asked) == 2 * 41  # every centring look was asked
    assert cal.wheelbase_cm == pytest.approx(sim_cal.wheelbase_cm, rel=0.015)
    a, b = load_calibration(sim), load_calibration(out)
    for side in ("left", "right"):
        for edge in (0, 1):
            assert abs(cal.dead_band[side][edge] - sim_cal.dead_band[side][edge]) <= 1
        assert cal.scale[side] == pytest.approx(sim_cal.scale[side], rel=0.015)
        w = 850 if side == "left" else 650
        assert b.wheel_speed(side, [w])[0] == pytest.approx(a.wheel_speed(side, [w])[0],
                                                            rel=0.015)


def test_robot_options_are_checked() -> None:
    register_url_handlers()
    for url, words in (("bs2sim://?speed=fast", "speed='fast'"),
                       ("bs2sim://?speed=0", "0.01 to 1000"),
                       ("bs2sim://?world=square", "world= needs robot="),
                       ("bs2sim://?robot=random:x", "robot 'random:x'")):
        with pytest.raises(serial.SerialException) as info:
            serial.serial_for_url(url)
        assert words in str(info.value)
    result = CliRunner().invoke(main, ["virtual-stamp", "--pty", "--world", "square"])
    assert result.exit_code == 2
    assert result.stderr.startswith("stampgen: error: --world W needs --robot SPEC")


def test_robot_reports_once_when_it_comes_to_rest() -> None:
    """What `virtual-stamp --robot` tells its operator: one line per stop, none while it moves
    or stands still."""
    from stampgen.bridge.simrobot import parse_robot
    from stampgen.vm.machine import Machine

    robot = parse_robot("ideal", None)
    m = Machine(program_image())
    robot.attach(m)
    m.run(until_us=200_000)
    assert robot.report_if_settled() is None  # never moved
    m.feed_input(b"850 650 40\r")
    m.run(until_us=600_000)
    assert robot.report_if_settled() is None  # driving
    m.run(until_us=3_000_000)
    line = robot.report_if_settled()
    assert line is not None and line.startswith("robot at rest: x 1")
    assert robot.report_if_settled() is None
