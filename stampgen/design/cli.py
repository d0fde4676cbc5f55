"""The logic behind `stampgen build` (cli.py only parses the options and calls this)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from stampgen.design import robot as robot_mod
from stampgen.design.plan import BuildOptions, build, load_waypoints, write_build
from stampgen.errors import UsageError
from stampgen.report import Reporter


def calibration_help() -> str:
    """The calibration file format, from the robot module's documentation."""
    doc = robot_mod.__doc__ or ""
    start = doc.index("Calibration files")
    return doc[start:].rstrip() + "\n"


def build_command(*, k1: float, k2: float, fr: float, d: float, hold: int = 4,
                  target: tuple[float, float] | None, waypoints: str | None, template: str,
                  calibration: str | None, telemetry: int, stop_radius: float, distance: float,
                  name: str | None, output: str, as_json: bool, timing: str = "vm",
                  echo: Callable[[str], None], echo_err: Callable[[str], None],
                  given: frozenset[str] = frozenset()) -> None:
    """Build one program and write it; every failure is a StampgenError (one line, no file).

    `given` names the options typed on the command line: those the template does not read are
    reported, never silently dropped.
    """
    if target is not None and waypoints is not None:
        raise UsageError("--target and --waypoints: give one or the other")
    if waypoints is not None:
        goals = load_waypoints(waypoints)
    else:
        goals = (tuple(target) if target is not None else (100.0, 50.0),)
    robot = robot_mod.load_calibration(calibration) if calibration else robot_mod.DEFAULT_ROBOT
    opts = BuildOptions(template=template, k1=k1, k2=k2, fr=fr, d=d,
                        targets=tuple((float(x), float(y)) for x, y in goals),
                        waypoints_file=waypoints, robot=robot, calibration_file=calibration,
                        telemetry=telemetry, stop_radius_cm=stop_radius, distance_cm=distance,
                        name=name, timing=timing, hold_cycles=hold)
    from stampgen.design.plan import unused_options
    from stampgen.design.render import template_info

    result = build(opts)  # validates first: a bad value is an error, not an "unused" warning
    report = Reporter(out=echo, err=echo_err)
    ignored = [o for o in unused_options(template, template_info(template).kind) if o in given]
    if ignored:
        flags = ", ".join("--" + o.replace("_", "-") for o in ignored)
        report.warning(f"{flags}: not used by the {template} template (ignored)")
    bs2_path, json_path = write_build(result, output, inputs=(waypoints, calibration))
    for warning in result.record["warnings"]:
        report.warning(warning)
    for note in result.record.get("notes", []):
        report.note(note)
    if as_json:
        report.result(json.dumps(result.record, indent=2))
        return
    usage = result.record["usage"]
    t = result.record["timing"]
    report.result(f"wrote {bs2_path} and {json_path}")
    report.result(f"  EEPROM {usage['eeprom_bytes']} of {usage['eeprom_limit']} bytes, RAM "
                  f"{usage['ram_bytes']} of {usage['ram_limit']} bytes ({usage['source']})")
    cycle = t.get("control_period_ms")  # navigation only: a utility has no passes A and B
    cycle_text = f", control cycle {cycle:.2f} ms (passes A + B)" if cycle else ""
    report.result(f"  loop period {t['period_ms']:.2f} ms per pass ({t['pulses_per_s']:.2f} "
                  f"passes/s){cycle_text}, T_exe {t['t_exe_ms']:.2f} ms")
    for g in result.record.get("gains", []):
        operation = f"{g['op']} {g['constant']}" + (f" >> {g['shift']}" if g["shift"] else "")
        report.result(f"  {g['name']:4s} {operation:<14s} = {g['represented']:.6g} "
                      f"(wanted {g['value']:.6g}, error {100 * g['rel_error']:.3f} %)")
    from stampgen.verbosity import detail

    detail(f"stampgen: the firmware is {Path(bs2_path).resolve()}")  # -v: where, exactly
    detail(f"stampgen: its build record is {Path(json_path).resolve()}")
