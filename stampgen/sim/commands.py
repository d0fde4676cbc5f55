"""The `simulate` and `sweep` commands' logic (stampgen/cli.py only parses their options)."""

from __future__ import annotations

import bisect
import json
import math
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import replace
from typing import Any

import numpy as np

from stampgen.design.robot import DEFAULT_ROBOT, Robot, load_calibration
from stampgen.errors import UsageError
from stampgen.files import refuse_same_file, same_path, write_atomic

# the firmware's library side lives in stampgen.sim.firmware; these names stay importable here
from stampgen.report import no_progress
from stampgen.sim.firmware import (  # noqa: F401 (re-exported)
    Firmware,
    avoidance_of,
    build_firmware,
    control_period_s,
    default_template,
    dist_cap_of,
    firmware_from_record,
    load_firmware,
)
from stampgen.sim.loop import SimResult, run_image
from stampgen.sim.metrics import collision_points, mission_failure, path_deviation
from stampgen.sim.population import Truth
from stampgen.sim.robot import RobotParams
from stampgen.sim.sweep import SweepResult, host_trajectory, parse_range, sweep
from stampgen.sim.telemetry import rows_to_csv
from stampgen.sim.world import World, WorldError, load_world

Echo = Callable[[str], None]
#: progress(total, label) -> a context manager whose value has update(n) (click.progressbar's)
Progress = Callable[[int, str], AbstractContextManager[Any]]


def world_help() -> str:
    """The world file format (from the world module's documentation) and the bundled worlds."""
    from stampgen.sim import world as world_mod

    doc = world_mod.__doc__ or ""
    text = doc[doc.index("A world is") :].rstrip()
    names = ", ".join(world_mod.bundled_worlds())
    return f"{text}\n\nBundled worlds (use the name as --world): {names}\n"


def robot_model(calibration: str | None) -> Robot:
    """The Boe-Bot the firmware was designed for: the calibration file's, or the defaults."""
    return load_calibration(calibration) if calibration else DEFAULT_ROBOT


def robot_params(
    seed: int | None, noise: bool, trim_left: float, trim_right: float, tau_ms: float | None
) -> RobotParams:
    """The simulated robot's own imperfections (all off unless asked for)."""
    for option, trim in (("--trim-left", trim_left), ("--trim-right", trim_right)):
        if not (math.isfinite(trim) and -50 <= trim <= 50):
            raise UsageError(f"{option} must be in [-50, 50] PULSOUT units, got {trim:g}")
    p = RobotParams(trim_left=trim_left, trim_right=trim_right, seed=seed)
    if noise:
        # robot.md §4.2/§4.3: ~5 % wheel gain spread, a few % IR misses, ~1 % false detections,
        # 0.5°/√s heading walk (carpet)
        p = replace(p, speed_spread=0.05, ir_miss=0.03, ir_false=0.01, heading_walk_deg=0.5)
    if tau_ms is not None:
        if not (math.isfinite(tau_ms) and 0 <= tau_ms <= 1000):
            raise UsageError(f"--tau-ms must be in [0, 1000] ms, got {tau_ms:g}")
        p = replace(p, tau_s=tau_ms / 1000.0)
    return p


def robot_label(truth: Truth | None) -> str:
    """How outputs and captions name the simulated robot."""
    return "ideal robot" if truth is None else truth.name


def robot_truth(spec: str, noise: bool, trims: tuple[float, float], tau_ms: float | None
                ) -> Truth | None:
    """`--robot SPEC` (None = ideal); a real robot brings its own noise, trims and lag."""
    from stampgen.sim.population import parse_robot_spec

    truth = parse_robot_spec(spec)
    if truth is not None and (noise or any(trims) or tau_ms is not None):
        raise UsageError("--noise, --trim-left/--trim-right and --tau-ms apply to the ideal "
                         f"robot only; --robot {spec} has its own")
    return truth


def check_gain_ranges(k1s: np.ndarray, k2s: np.ndarray, k1_spec: str, k2_spec: str) -> None:
    """Sweep ranges within what `build` accepts (k1 in (0, K_MAX], k2 in [0, K_MAX])."""
    from stampgen.design.plan import K_MAX

    for option, spec, values, lo_open in (("--k1", k1_spec, k1s, True),
                                          ("--k2", k2_spec, k2s, False)):
        low, high = float(values.min()), float(values.max())
        if high > K_MAX or (low <= 0 if lo_open else low < 0):
            allowed = f"{'(' if lo_open else '['}0, {K_MAX:g}]"
            bad = high if high > K_MAX else low
            raise UsageError(f"{option} {spec!r}: {option[2:]} = {bad:g} is outside what "
                             f"build accepts, {allowed} (1/s)")


def resolve_firmware(
    firmware: str | None,
    k1: float | None,
    k2: float | None,
    world_spec: str,
    **build_options: Any,
) -> Firmware:
    """PROGRAM, or a build from --k1/--k2 for the world; exactly one of the two."""
    if firmware is not None:
        if k1 is not None or k2 is not None:
            raise UsageError("give PROGRAM or --k1/--k2 (to build one), not both")
        fw = load_firmware(firmware)
    elif k1 is None or k2 is None:
        raise UsageError("give PROGRAM, or both --k1 and --k2 to build firmware for the world")
    else:
        fw = build_firmware(k1, k2, mission_world(world_spec), **build_options)
    calibration = build_options.get("calibration")
    return replace(fw, sources=fw.sources + ((calibration,) if calibration else ()))


def mission_world(spec: str) -> World:
    """The world of a `simulate` run: a bad world is a usage error (exit 2), so that exit 1
    always means the mission ran and failed."""
    try:
        return load_world(spec)
    except WorldError as exc:
        raise UsageError(exc.message) from None


# ---- simulate -----------------------------------------------------------------------------------


def simulate_firmware(
    firmware: Firmware,
    world: World,
    *,
    max_time: float,
    robot: Robot,
    params: RobotParams,
) -> SimResult:
    if not (math.isfinite(max_time) and max_time > 0):
        raise UsageError(f"--max-time must be a positive number of seconds, got {max_time:g}")
    return run_image(firmware.image, world, max_time_s=max_time, robot=robot, params=params)


def loop_period_s(result: SimResult) -> float | None:
    """Median time between left-servo pulses in the run (the firmware's loop period)."""
    t = [s.t_s for s in result.samples[:-1]]
    if len(t) < 3:
        return None
    return float(np.median(np.diff(t)))


def report(
    firmware: Firmware, world: World, result: SimResult, robot: Robot
) -> tuple[dict[str, Any], tuple[np.ndarray, np.ndarray, np.ndarray] | None]:
    """The JSON summary, and the host model's path when the gains are known."""
    summary = result.summary.as_dict()
    period = loop_period_s(result)
    out: dict[str, Any] = {
        **summary,
        "world": world.name,
        "firmware": firmware.label,
        "k1": firmware.k1,
        "k2": firmware.k2,
        "ended": result.reason,
        "virtual_s": round(result.virtual_s, 3),
        "wall_s": round(result.wall_s, 4),
        "speedup": round(result.speedup) if math.isfinite(result.speedup) else None,
        "statements": result.statements,
        "loop_period_ms": round(period * 1000, 3) if period else None,
    }
    failure = mission_failure(
        result.summary, world.tolerance_cm, result.reason, result.virtual_s, result.crash
    )
    out["passed"] = failure is None
    out["failure"] = failure
    host = None
    control = control_period_s(firmware.record) or period
    if firmware.k1 is not None and firmware.k2 is not None and control:
        host = host_trajectory(
            firmware.k1,
            firmware.k2,
            world,
            duration_s=max(result.virtual_s, 1.0),
            period_s=control,
            robot=robot,
            stop_radius_cm=firmware.stop_radius_cm,
            avoidance=avoidance_of(firmware.record),
            dist_cap_cm=dist_cap_of(firmware),
        )
        _, x, y, _ = result.arrays()
        out["host_max_deviation_cm"] = round(path_deviation(x, y, host[1], host[2]), 3)
    return out, host


def summary_text(out: dict[str, Any], world: World) -> str:
    """The human-readable summary `simulate` prints."""
    gx, gy = world.target
    lines = []
    if out["reached"]:
        lines.append(
            f"{world.name}: reached the target ({gx:g}, {gy:g}) at {out['time_s']:.2f} s of "
            f"virtual time, final error {out['final_error_cm']:.1f} cm"
        )
    else:
        lines.append(
            f"{world.name}: did NOT reach the target ({gx:g}, {gy:g}): final error "
            f"{out['final_error_cm']:.1f} cm (tolerance {world.tolerance_cm:g} cm)"
        )
    if "robot" in out:
        lines.append(f"robot: {out['robot']}")
    if out["min_clearance_cm"] is not None:
        gap = out["min_clearance_cm"]
        near = (
            f"closest approach to an obstacle {gap:.1f} cm"
            if gap >= 0
            else f"the body ran into an obstacle by up to {-gap:.1f} cm"
        )
        lines.append(
            f"{near}, {out['collisions']} collision{'s' if out['collisions'] != 1 else ''}"
        )
    elif out["collisions"]:
        lines.append(f"left the platform {out['collisions']} time(s)")
    if "host_max_deviation_cm" in out:
        lines.append(
            "largest distance from the host float model's path "
            f"{out['host_max_deviation_cm']:.1f} cm"
        )
    period = f", loop period {out['loop_period_ms']:.2f} ms" if out["loop_period_ms"] else ""
    lines.append(
        f"path {out['path_length_cm']:.1f} cm; the program ran {out['virtual_s']:.2f} s of "
        f"virtual time (ended: {out['ended']}){period}; {out['wall_s']:.3f} s wall"
    )
    lines.append(verdict_line(out))
    return "\n".join(lines)


def verdict_line(out: dict[str, Any]) -> str:
    """The last line `simulate` prints: PASS, or FAIL and why (what the exit code says)."""
    if out["passed"]:
        return "PASS: reached the target with no collision"
    return f"FAIL: {out['failure']}"


def mission_exit_code(out: dict[str, Any]) -> int:
    """0 when the mission succeeded, 1 when it failed (usage errors exit 2 before a run)."""
    return 0 if out["passed"] else 1


#: the trace's columns (the issue's t, x, y, θ, both pulse widths, the IR readings), in order
TRACE_COLUMNS = (
    "t_s",
    "x_cm",
    "y_cm",
    "theta_deg",
    "pulse_left",
    "pulse_right",
    "in9_ir_left",
    "in0_ir_right",
)


def trace_csv(result: SimResult, pos_per_cm: float | None) -> str:
    """Robot truth per left-servo pulse, with the firmware's own telemetry estimate beside it.

    The estimate is the last telemetry line completed by then (est_t_s), in world axes.
    """
    _, tlm = result.serial.telemetry(pos_per_cm=pos_per_cm)
    tlm_t = [r["t_s"] for r in tlm]
    rows = []
    for s in result.samples:
        row: dict[str, Any] = {
            "t_s": round(s.t_s, 6),
            "x_cm": round(s.x, 3),
            "y_cm": round(s.y, 3),
            "theta_deg": round(math.degrees(s.theta), 3),
            "pulse_left": int(s.left_width),
            "pulse_right": int(s.right_width),
            "in9_ir_left": s.ir_left,
            "in0_ir_right": s.ir_right,
        }
        k = bisect.bisect_right(tlm_t, s.t_s) - 1
        if k >= 0:
            est = tlm[k]
            if pos_per_cm:  # the firmware counts from its start pose: back to world axes
                ex, ey = result.world.from_robot_frame((est["x_cm"], est["y_cm"]))
                row["est_x_cm"], row["est_y_cm"] = round(ex, 3), round(ey, 3)
            start_deg = math.degrees(result.world.start.theta)
            row["est_heading_deg"] = round((est["heading_deg"] + start_deg) % 360.0, 3)
            row["est_t_s"] = est["t_s"]
        rows.append(row)
    cols = list(TRACE_COLUMNS)
    if tlm:
        cols += (["est_x_cm", "est_y_cm"] if pos_per_cm else []) + ["est_heading_deg", "est_t_s"]
    return rows_to_csv(cols, rows)


def simulate_command(
    firmware: Firmware,
    world_spec: str,
    *,
    max_time: float,
    trace: str | None,
    plot: str | None,
    as_json: bool,
    robot: Robot,
    params: RobotParams,
    echo: Echo,
    echo_err: Echo | None = None,
    truth: Truth | None = None,
) -> dict[str, Any]:
    """Run, then print the summary (text or JSON) and write the trace and plot if asked.

    `truth`: the robot as it really is (`--robot random:SEED|FILE`); None = the ideal robot,
    the very model (`robot`) the firmware was built from. The text summary ends with the verdict
    line; with JSON the verdict is the `passed` and `failure` fields, and a failure is also said
    on stderr (stdout stays one JSON object).
    """
    refuse_same_file([("--trace", trace), ("--plot", plot)], [*firmware.sources, world_spec])
    if trace and plot and same_path(trace, plot):
        raise UsageError(f"--trace and --plot both name {trace}; give each its own file")
    world = mission_world(world_spec)
    warning = check_firmware_target(firmware, world)
    if warning and echo_err:
        echo_err(f"stampgen: {warning}")
    if plot:
        from stampgen.sim.plot import plot_format, pyplot

        plot_format(plot)  # a bad name fails before the run, not after it
        pyplot()  # fail before the run, not after it, when matplotlib is missing
    c0, w0 = time.process_time(), time.perf_counter()  # the run itself, VM compile included
    if truth is None:
        result = simulate_firmware(firmware, world, max_time=max_time, robot=robot,
                                   params=params)
    else:
        result = simulate_firmware(firmware, world, max_time=max_time, robot=truth.robot(),
                                   params=truth.params(params))
    cpu_s, wall_s = time.process_time() - c0, time.perf_counter() - w0
    out, host = report(firmware, world, result, robot)
    out.update(cpu_s=round(cpu_s, 4), wall_s=round(wall_s, 4),
               speedup=round(result.virtual_s / wall_s) if wall_s > 0 else None,
               speedup_cpu=round(result.virtual_s / cpu_s) if cpu_s > 0 else None)
    out["robot"] = robot_label(truth)
    if trace:
        write_atomic(trace, trace_csv(result, firmware.pos_per_cm))
    if plot:
        plot_run(plot, firmware, world, result, host, params, robot_name=out["robot"])
        if host is None and echo_err:
            echo_err(
                "stampgen: note: the plot has no host-model path: the gains are unknown "
                "(no build record NAME.json beside the firmware)"
            )
    echo(json.dumps(out) if as_json else summary_text(out, world))
    if as_json and not out["passed"] and echo_err:
        echo_err(f"stampgen: mission failed: {out['failure']}")
    return out


def plot_run(
    path: str,
    firmware: Firmware,
    world: World,
    result: SimResult,
    host: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
    params: RobotParams,
    title: str | None = None,
    robot_name: str = "ideal robot",
) -> None:
    from stampgen.sim.plot import Track, plot_tracks

    t, x, y, _ = result.arrays()
    tracks = [Track("emulated firmware (virtual BS2)", x, y, "-", "tab:blue", t=t)]
    if host is not None:
        tracks.append(Track("host float model", host[1], host[2], "--", "tab:orange"))
    if firmware.pos_per_cm:
        _, tlm = result.serial.telemetry(pos_per_cm=firmware.pos_per_cm)
        if tlm:  # the firmware's own dead-reckoned pose, in the world frame
            est = [world.from_robot_frame((r["x_cm"], r["y_cm"])) for r in tlm]
            ex, ey = (np.array(v) for v in zip(*est, strict=True))
            tracks.append(Track("firmware's estimate (telemetry)", ex, ey, ":", "tab:green"))
    marks = [(s.x, s.y) for s in result.samples if s.ir_left == 0 or s.ir_right == 0]
    gains = f"k1={firmware.k1:g}, k2={firmware.k2:g}" if firmware.k1 is not None else firmware.label
    s = result.summary
    outcome = f"reached the target at {s.time_s:.2f} s" if s.reached and s.time_s else "missed"
    touches = {0: "no collision", 1: "1 collision"}.get(s.collisions, f"{s.collisions} collisions")
    note = f"{outcome}, final error {s.final_error_cm:.1f} cm, {touches}"
    if host is not None and len(host[1]):
        note += f", at most {path_deviation(x, y, host[1], host[2]):.1f} cm from the float model"
    plot_tracks(
        path,
        world,
        tracks,
        title=f"{title or f'{world.name}: {gains}'} "
        f"({robot_name if robot_name == 'ideal robot' else 'robot ' + robot_name})",
        body_radius=params.body_radius_cm,
        marks=marks,
        note=note,
        # solid obstacles push the body back before a trace row is taken: the robot itself
        # says where each contact began; an overlap in the trace is one too
        collisions=list(result.bot.contact_points)
        + collision_points(world, x, y, params.body_radius_cm),
    )


# ---- sweep ----------------------------------------------------------------------------------


def sweep_command(
    k1_spec: str,
    k2_spec: str,
    world_spec: str,
    *,
    max_time: float,
    period_ms: float | None,
    stop_radius: float | None,
    robot: Robot,
    calibration: str | None = None,
    top: int = 10,
    as_json: bool = False,
    csv_path: str | None = None,
    plot: str | None = None,
    verify: int = 0,
    echo: Echo,
    progress: Progress | None = None,
) -> SweepResult:
    """Sweep the grid on the host model, report the fastest pairs, optionally verify them.

    The host model copies the firmware `--verify` builds for the world (default gains): its
    control period (unless `period_ms` is given) and, in a world with obstacles, its eq. (5)
    avoidance. `progress(total, label)`, if given, makes a bar (a context manager with
    `update(n)`) for the sweep and for the verification runs.
    """
    refuse_same_file([("--csv", csv_path), ("--plot", plot)], [world_spec, calibration])
    if csv_path and plot and same_path(csv_path, plot):
        raise UsageError(f"--csv and --plot both name {csv_path}; give each its own file")
    world = load_world(world_spec)
    k1s, k2s = parse_range(k1_spec, "k1"), parse_range(k2_spec, "k2")
    check_gain_ranges(k1s, k2s, k1_spec, k2_spec)
    if stop_radius is None:
        from stampgen.design.plan import BuildOptions

        stop_radius = BuildOptions.stop_radius_cm
    if period_ms is not None and not (math.isfinite(period_ms) and 1.0 <= period_ms <= 1000.0):
        raise UsageError(f"--period-ms must be in [1, 1000], got {period_ms:g}")
    if plot:
        from stampgen.sim.plot import plot_format, pyplot

        plot_format(plot)  # a bad name fails before the run, not after it
        pyplot()
    reference = reference_firmware(world, robot, calibration, stop_radius)
    if period_ms is None:
        period_ms = firmware_period_ms(reference)
    avoidance = avoidance_of(reference.record)
    bar = progress or no_progress
    with bar(len(k1s) * len(k2s), "sweep") as pairs:
        result = sweep(
            k1s,
            k2s,
            world,
            duration_s=max_time,
            period_s=period_ms / 1000.0,
            robot=robot,
            stop_radius_cm=stop_radius,
            avoidance=avoidance,
            progress=pairs.update if progress else None,
        )
    ranked = result.ranked()
    if csv_path:
        write_atomic(csv_path, sweep_csv(result))
    checks = []
    if verify:
        with bar(min(verify, len(ranked)), "verify") as runs:
            for k1, k2, t in ranked[:verify]:
                checks.append(
                    verify_pair(
                        k1,
                        k2,
                        t,
                        world,
                        max_time=max_time,
                        stop_radius=stop_radius,
                        robot=robot,
                        calibration=calibration,
                    )
                )
                runs.update(1)
    if plot:  # after --verify, whose runs it marks
        from stampgen.sim.plot import plot_sweep

        title = (
            f"{world.name}: host model, {max_time:g} s per pair, control cycle {period_ms:.1f} ms"
        )
        marked = [(c["k1"], c["k2"], bool(c["reached"])) for c in checks]
        plot_sweep(plot, result, title=title, verified=marked)
    best = [{"k1": a, "k2": b, "time_s": round(t, 3)} for a, b, t in ranked[:top]]
    if as_json:
        echo(
            json.dumps(
                {
                    "world": world.name,
                    "pairs": int(result.reached.size),
                    "succeeded": int(result.success.sum()),
                    "refused_by_build": int(result.refused.sum())
                    if result.refused is not None else 0,
                    "period_ms": round(period_ms, 3),  # kept for old scripts
                    "control_cycle_ms": round(period_ms, 3),
                    "best": best,
                    "verified": checks,
                }
            )
        )
        return result
    model = "host model" + (", swerving by eq. (5)" if avoidance else "")
    echo(
        f"{world.name}: {result.reached.size} (k1, k2) pairs, {max_time:g} s each, control "
        f"cycle {period_ms:.2f} ms ({model}): {int(result.success.sum())} reach the target "
        "without a collision"
        + (f" ({int(result.refused.sum())} pairs left out: build refuses their gains)"
           if result.refused is not None and result.refused.any() else "")
    )
    if ranked:
        echo(f"fastest {len(best)} (host model):")
        echo("      k1       k2   time_s")
        for row in best:
            echo(f"{row['k1']:8.3f} {row['k2']:8.3f} {row['time_s']:8.2f}")
    if checks:
        echo("verified on the virtual BS2 (built firmware, simulated robot):")
        echo("      k1       k2  host_s  emulated_s  final_cm  collisions  reached")
        for c in checks:
            emu = "-" if c["time_s"] is None else f"{c['time_s']:.2f}"
            echo(
                f"{c['k1']:8.3f} {c['k2']:8.3f} {c['host_time_s']:7.2f} {emu:>11} "
                f"{c['final_error_cm']:9.1f} {c['collisions']:11d}  {c['reached']}"
            )
    return result




def reference_firmware(
    world: World, robot: Robot, calibration: str | None, stop_radius: float
) -> Firmware:
    """The firmware `build` makes for this world with the default gains (k1 = 1, k2 = 10).

    The sweep's host model copies its control period and, in a world with obstacles, its
    eq. (5) avoidance: the gains change neither.
    """
    return build_firmware(
        1.0, 10.0, world, robot=robot, calibration=calibration, stop_radius=stop_radius
    )


def firmware_period_ms(firmware: Firmware) -> float:
    """The firmware's control period (ms) from its build record; RBB's 24.6 ms without one."""
    period = control_period_s(firmware.record)
    return 1000.0 * period if period else 24.6


def verify_pair(
    k1: float,
    k2: float,
    host_time: float,
    world: World,
    *,
    max_time: float,
    stop_radius: float,
    robot: Robot,
    calibration: str | None,
) -> dict[str, Any]:
    """Build one pair's firmware and run it in closed loop: does the emulator agree?"""
    fw = build_firmware(
        k1, k2, world, robot=robot, calibration=calibration, stop_radius=stop_radius
    )
    result = run_image(fw.image, world, max_time_s=max_time, robot=robot)
    return {"k1": k1, "k2": k2, "host_time_s": round(host_time, 3), **result.summary.as_dict()}


def sweep_csv(result: SweepResult) -> str:
    rows = []
    for j, k2 in enumerate(result.k2):
        for i, k1 in enumerate(result.k1):
            t = result.time_s[j, i]
            rows.append(
                {
                    "k1": round(float(k1), 6),
                    "k2": round(float(k2), 6),
                    "reached": int(result.reached[j, i]),
                    "collided": int(result.collided[j, i]),
                    "time_s": "" if math.isnan(t) else round(float(t), 4),
                    "final_error_cm": round(float(result.final_error_cm[j, i]), 3),
                    "min_clearance_cm": ""
                    if result.min_clearance_cm is None
                    else round(float(result.min_clearance_cm[j, i]), 3),
                }
            )
    cols = ["k1", "k2", "reached", "collided", "time_s", "final_error_cm", "min_clearance_cm"]
    return rows_to_csv(cols, rows)


def check_firmware_target(firmware: Firmware, world: World) -> str | None:
    """A warning when the build record's goals are not the world's (seen from its start)."""
    goals = ((firmware.record or {}).get("parameters") or {}).get("goals_cm")
    if not isinstance(goals, list) or not goals:
        return None
    want = [world.to_robot_frame(p) for p in world.waypoints]
    try:
        got = [(float(g[0]), float(g[1])) for g in goals]
    except (TypeError, ValueError, IndexError):
        return None
    if len(got) != len(want) or any(
        math.hypot(a[0] - b[0], a[1] - b[1]) > 0.5 for a, b in zip(got, want, strict=True)
    ):
        shown = ", ".join(f"({x:g}, {y:g})" for x, y in got)
        wanted = ", ".join(f"({x:.4g}, {y:.4g})" for x, y in want)
        return (
            f"warning: the firmware drives to {shown} cm from its start, but in world "
            f"{world.name} the goals are at {wanted} from the start pose"
        )
    return None
