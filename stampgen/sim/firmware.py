"""Firmware for the simulator: a built or loaded image and what its build record says.

The library side of `simulate`: `build_firmware` designs and tokenizes a program for a world's
goals in memory (the benches, the figures and the tests call it); `load_firmware` reads one
from a file. Nothing here knows about options or prints.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from stampgen.design.reference import Avoidance
from stampgen.design.robot import DEFAULT_ROBOT, Robot
from stampgen.sim.world import World


@dataclass(frozen=True)
class Firmware:
    """An image to simulate and what is known about how it was built."""

    image: bytes
    label: str
    k1: float | None = None
    k2: float | None = None
    pos_per_cm: float | None = None
    stop_radius_cm: float = 1.0
    record: dict[str, Any] | None = None
    #: the files it was read or built from, which no output may overwrite
    sources: tuple[str, ...] = ()


def load_firmware(path: str) -> Firmware:
    """A .bs2 source, 2048-byte image or corpus JSON, with NAME.json beside it if a build record."""
    from stampgen.vm.emulate import load_program

    image = load_program(path)
    record = None
    sources = (path,)
    side = Path(path).with_suffix(".json")
    if side.is_file() and side != Path(path):
        try:
            doc = json.loads(side.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            doc = None
        if isinstance(doc, dict) and "eeprom" not in doc:
            record = doc
            sources += (str(side),)
    return replace(firmware_from_record(image, Path(path).name, record), sources=sources)


def firmware_from_record(image: bytes, label: str, record: dict[str, Any] | None) -> Firmware:
    """Pick the gains and units the plot and the host model need out of a build record."""
    if not record:
        return Firmware(image=image, label=label)
    params = record.get("parameters") or {}
    units = record.get("units") or {}

    def num(src: dict[str, Any], key: str) -> float | None:
        v = src.get(key)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return float(v)
        return None

    return Firmware(
        image=image,
        label=label,
        k1=num(params, "k1"),
        k2=num(params, "k2"),
        pos_per_cm=num(units, "position_per_cm"),
        stop_radius_cm=num(params, "stop_radius_cm") or 1.0,
        record=record,
    )


def control_period_s(record: dict[str, Any] | None) -> float | None:
    """How often the firmware evaluates its control law (s), from its build record."""
    timing = (record or {}).get("timing") or {}
    for key in ("control_period_ms", "period_ms"):
        v = timing.get(key)
        if isinstance(v, (int, float)) and v > 0:
            return float(v) / 1000.0
    return None


def avoidance_of(record: dict[str, Any] | None) -> Avoidance | None:
    """Eq. (5)'s parameters for the host model when the firmware avoids obstacles, else None."""
    rec = (record or {}).get("avoidance")
    if not isinstance(rec, dict):
        return None
    hold = ((record or {}).get("parameters") or {}).get("hold_cycles", Avoidance.hold)
    return Avoidance(fr=float(rec["f_r_cm"]), d=float(rec["d_cm"]), hold=int(hold))


def dist_cap_of(firmware: Firmware) -> float | None:
    """The firmware's DistCap in cm from its build record (None: unknown)."""
    cap = ((firmware.record or {}).get("limits") or {}).get("dist_cap_units")
    if isinstance(cap, (int, float)) and firmware.pos_per_cm:
        return float(cap) / firmware.pos_per_cm
    return None


def default_template(world: World) -> str:
    """Obstacle avoidance where there is something to avoid, plain path following otherwise."""
    sees = bool(world.obstacles) or (world.bounds is not None and world.bounds.walls)
    return "obstacle_avoidance" if sees else "path_following"


def build_firmware(
    k1: float,
    k2: float,
    world: World,
    *,
    template: str | None = None,
    fr: float = 100.0,
    d: float = 5.0,
    hold: int = 4,
    telemetry: int = 0,
    stop_radius: float | None = None,
    robot: Robot = DEFAULT_ROBOT,
    calibration: str | None = None,
) -> Firmware:
    """`stampgen build` for the world's goals seen from its start pose, tokenized, in memory."""
    from stampgen.design.plan import BuildOptions, build
    from stampgen.pbasic import tokenize

    goals = tuple(world.to_robot_frame(p) for p in world.waypoints)
    check_world_goals(world, goals)
    opts = BuildOptions(
        template=template or default_template(world),
        k1=k1,
        k2=k2,
        fr=fr,
        d=d,
        hold_cycles=hold,
        targets=tuple((round(x, 3), round(y, 3)) for x, y in goals),
        robot=robot,
        calibration_file=calibration,
        telemetry=telemetry,
        stop_radius_cm=BuildOptions.stop_radius_cm if stop_radius is None else stop_radius,
    )
    result = build(opts)
    image = tokenize(result.source).eeprom
    return firmware_from_record(bytes(image), f"{result.name}.bs2 (built)", result.record)


def check_world_goals(world: World, goals: tuple[tuple[float, float], ...]) -> None:
    """The world's goals must fit the firmware's fixed point; say so about the world, not about
    a --target nobody typed."""
    from stampgen.design.plan import COORD_LIMIT_CM
    from stampgen.sim.world import WorldError

    for i, ((x, y), (wx, wy)) in enumerate(zip(goals, world.waypoints, strict=True)):
        if max(abs(x), abs(y)) > COORD_LIMIT_CM:
            what = "target" if i == len(goals) - 1 else f"waypoint {i + 1}"
            raise WorldError(
                f"world {world.name}: the {what} ({wx:g}, {wy:g}) is ({x:.4g}, {y:.4g}) cm from "
                f"the start pose; the firmware holds goals within -{COORD_LIMIT_CM:g}.."
                f"{COORD_LIMIT_CM:g} cm of its start")
