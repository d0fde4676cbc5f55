"""`stampgen build`: from the options to the PBASIC program and its JSON record.

The pipeline is: validate the options -> compute every number the firmware needs (fixed-point
gains, tables, eq. (3) timing) -> render the template -> time its servo loop with the statement
model and pick the PAUSE that gives the target period (re-render until the numbers agree) ->
tokenize it with stampgen.pbasic and check RAM and EEPROM -> the record.
Nothing here writes files; `write_build` does, atomically, after everything has succeeded.

The record (NAME.json, and `build --json`): `parameters` (what was asked), `units` (the
firmware's fixed-point units), `gains` (each multiplier: real value, BS2 operator and constant,
shift, represented value, absolute and relative error), `waypoints` (cm, units, rounding
error), `tables` (pulse widths per speed level for each wheel, their speed error, the dead-
reckoning speed units), `limits`, `avoidance` (eq. 5: d_r, beta in degrees and brads, its
error), `timing` (per pass: T_exe, PAUSE, period; the control period; where T_exe came from;
the statement model's prediction next to the virtual BS2's), `robot` (the model used),
`usage` (RAM and EEPROM from the tokenizer, with the BS2's limits) and `warnings`.

Fixed-point design of the navigation templates (see templates/_navigate.bs2.j2):

* position in 1/32 cm (signed words; coordinates within +-500 cm keep every difference inside
  16 bits), with an 8-bit fraction per axis so dead reckoning does not drift from rounding;
* heading in 1/256 brad, so th.HIGHBYTE feeds SIN/COS/ATN directly and wraps for free;
* wheel speed levels of 0.25 cm/s; v and w (= omega L/2) in the same levels;
* gains: Kv = k1/8 (levels per position unit), Ka = k2 (2 pi/256)(L/2)/0.25 (levels per brad),
  Kb = k1 (L/2)/0.25/127^2 (levels per unit of SIN*COS), Kth and Kxy turn wheel levels into the
  heading and position change of one loop period (eq. 2 with the period of eq. 3).
"""

from __future__ import annotations

import functools
import json
import math
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stampgen import __version__
from stampgen.design import control, tables, timing
from stampgen.design.errors import DesignError, DesignValueError
from stampgen.design.fixedpoint import FixedGain, fixed_multiplier, to_brads
from stampgen.design.inputs import load_json, read_text
from stampgen.design.render import is_template_file, render, template_info, template_stem
from stampgen.design.robot import DEFAULT_ROBOT, Robot
from stampgen.design.vmtiming import measure_passes
from stampgen.errors import StampgenError, literal
from stampgen.files import refuse_same_file, write_atomic
from stampgen.pbasic import PBasicError, Program, tokenize

POS_PER_CM = 32
SPEED_UNIT = 0.25  # cm/s per wheel speed level
COORD_LIMIT_CM = 500.0  # |x|, |y| of any goal: 500 * 32 = 16000 < 16383
V_CAP = 8191  # |v| and |w| in levels stay below this, so v +- w fits a signed word
COS_Q16 = 516  # 127 * 516 = 65532: |COS a| * 516 is |cos a| as a ** fraction
TARGET_PERIOD_MS = 23.0  # per pass: under the servos' ~25 ms pulse timeout, with a margin
RAM_LIMIT = 26
EEPROM_LIMIT = 2048
MAX_WAYPOINTS = 16  # wp is a Nib
#: the dead-reckoning speed tables (signed words) hold the fastest wheel speed as this many
#: units: (right - left) * 4 passes * 2 (rounding) = 32512 and (left + right) * 4 stay in 16
#: bits; byte tables (127 units, 0.13 cm/s) made the heading drift by up to 0.17 °/s on a
#: slight turn, as the two wheels' rounding errors differ
DR_PEAK = 2032
K_MAX = 100.0


@dataclass(frozen=True)
class BuildOptions:
    """Everything `stampgen build` takes (cm, s, rad units); defaults are the paper's."""

    template: str = "path_following"
    k1: float = 1.0
    k2: float = 10.0
    fr: float = 100.0
    d: float = 5.0
    targets: tuple[tuple[float, float], ...] = ((100.0, 50.0),)
    waypoints_file: str | None = None
    robot: Robot = field(default_factory=lambda: DEFAULT_ROBOT)
    calibration_file: str | None = None
    telemetry: int = 0
    stop_radius_cm: float = 1.0
    waypoint_radius_cm: float = 5.0
    distance_cm: float = 100.0
    name: str | None = None
    #: where each pass's T_exe comes from: "vm" (measured on the virtual BS2, the statement
    #: model's figures as the starting point) or "model" (the statement model alone)
    timing: str = "vm"
    #: obstacle_avoidance: cycles (A + B, ~46 ms each) to keep steering away after the IR
    #: last saw something, so the robot does not turn straight back into the obstacle
    hold_cycles: int = 4


@dataclass(frozen=True)
class Build:
    name: str
    source: str
    record: dict[str, Any]


# ---- input validation --------------------------------------------------------------------------

def _check_range(name: str, value: float, lo: float, hi: float, *, lo_open: bool = False) -> None:
    bad = not math.isfinite(value) or value > hi or (value <= lo if lo_open else value < lo)
    if bad:
        left = "(" if lo_open else "["
        raise DesignValueError(f"{name} = {value:g}: must be a finite number in "
                               f"{left}{lo:g}, {hi:g}]", name=name, value=value)


def validate(opts: BuildOptions) -> None:
    """Refuse bad values with one line naming the field (a DesignValueError's `name`) and the
    allowed values; the command line says the field's option instead."""
    _check_range("k1", opts.k1, 0.0, K_MAX, lo_open=True)
    _check_range("k2", opts.k2, 0.0, K_MAX)
    _check_range("fr", opts.fr, 0.0, COORD_LIMIT_CM, lo_open=True)
    _check_range("d", opts.d, 0.0, COORD_LIMIT_CM)
    _check_range("stop_radius_cm", opts.stop_radius_cm, 0.5, 50.0)
    _check_range("distance_cm", opts.distance_cm, 1.0, 1000.0)
    if not 0 <= opts.telemetry <= 255:
        raise DesignValueError(f"telemetry = {opts.telemetry}: must be 0 (off) or 1..255 "
                               "control cycles", name="telemetry", value=opts.telemetry)
    if not opts.targets:
        raise DesignValueError("targets: at least one goal is needed", name="targets", value=())
    # a bad target is a refused value (the CLI: exit 2); bad contents of a waypoint file are
    # not (exit 1, like a calibration file's)
    from_file = opts.waypoints_file is not None
    if len(opts.targets) > MAX_WAYPOINTS:
        if from_file:
            raise DesignError(f"{opts.waypoints_file}: {len(opts.targets)} goals, "
                              f"at most {MAX_WAYPOINTS} fit")
        raise DesignValueError(f"waypoints: {len(opts.targets)} goals, at most {MAX_WAYPOINTS} "
                               "fit", name="waypoints", value=opts.targets)
    for i, (x, y) in enumerate(opts.targets):
        for axis, v in (("x", x), ("y", y)):
            if not math.isfinite(v) or abs(v) > COORD_LIMIT_CM:
                why = (f"{axis} = {v:g} cm is outside what 16-bit fixed point holds "
                       f"at 1/{POS_PER_CM} cm (allowed -{COORD_LIMIT_CM:g}..{COORD_LIMIT_CM:g} cm)")
                if from_file:
                    raise DesignError(f"{opts.waypoints_file}: goal {i + 1}: {why}")
                raise DesignValueError(f"target: {why}", name="target", value=(x, y))
    if not 1 <= opts.hold_cycles <= 15:
        raise DesignValueError(f"hold_cycles = {opts.hold_cycles}: must be 1..15 control cycles",
                               name="hold_cycles", value=opts.hold_cycles)
    if opts.timing not in ("model", "vm"):
        raise DesignValueError(f"timing {opts.timing!r}: choose 'model' or 'vm'",
                               name="timing", value=opts.timing)
    if opts.name is not None and not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", opts.name):
        raise DesignValueError(f"name {opts.name!r}: use letters, digits, '_', '-' and '.'",
                               name="name", value=opts.name)


#: short prefixes of the navigation templates in output names
NAME_PREFIX = {"path_following": "path", "obstacle_avoidance": "avoid"}


def _num(value: float) -> str:
    """A number as it reads in a file name: 1.0 -> '1', 0.25 -> '0.25' (shortest exact form)."""
    text = repr(float(value))
    return text[:-2] if text.endswith(".0") else text


def _stem(path: str) -> str:
    """A file's stem reduced to the characters an output name may hold."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", Path(path).stem).strip("-.") or "file"


def default_name(opts: BuildOptions) -> str:
    """The output name that says what is inside: `path_k1_1_k2_10`, `avoid_k1_1_k2_10_fr_100_d_5`.

    Every option that changes the program and differs from its default is part of the name,
    so two different designs never overwrite each other's files in one folder.
    """
    defaults = BuildOptions()
    custom_navigation = (is_template_file(opts.template)
                         and template_info(opts.template).kind == "navigation")
    if opts.template in NAME_PREFIX or custom_navigation:
        prefix = NAME_PREFIX.get(opts.template) or template_stem(opts.template)
        parts = [prefix, "k1", _num(opts.k1), "k2", _num(opts.k2)]
        if opts.template == "obstacle_avoidance":
            parts += ["fr", _num(opts.fr), "d", _num(opts.d)]
            if opts.hold_cycles != defaults.hold_cycles:
                parts += ["hold", str(opts.hold_cycles)]
        if opts.waypoints_file is not None:
            parts += ["wp", _stem(opts.waypoints_file)]
        elif opts.targets != defaults.targets:
            parts += ["to", *(_num(v) for goal in opts.targets for v in goal)]
        if opts.stop_radius_cm != defaults.stop_radius_cm:
            parts += ["stop", _num(opts.stop_radius_cm)]
        if opts.telemetry:
            parts += ["tlm", str(opts.telemetry)]
        if opts.timing != defaults.timing:
            parts += ["timing", opts.timing]
    elif opts.template == "straight_run":
        parts = ["straight_run", f"{_num(opts.distance_cm)}cm"]
    else:
        parts = [template_stem(opts.template)]
    if opts.calibration_file is not None:
        parts += ["cal", _stem(opts.calibration_file)]
    return "_".join(parts)


def load_waypoints(path: str | Path) -> tuple[tuple[float, float], ...]:
    """Goals from a text file (one `x y` or `x, y` per line, cm, '#' comments) or JSON [[x, y]]."""
    p = Path(path)
    text = read_text(p, "waypoint file")
    if p.suffix.lower() == ".json":
        data = load_json(p, text)
        if not isinstance(data, list) or not data:
            raise DesignError(f"{p}: must be a non-empty list of [x, y] pairs in cm")
        out = []
        for i, pair in enumerate(data):
            ok = isinstance(pair, list) and len(pair) == 2 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in pair)
            if not ok:
                raise DesignError(f"{p}: item {i + 1}: expected [x, y] in cm, "
                                    f"got {json.dumps(pair)}")
            out.append((float(pair[0]), float(pair[1])))
        return tuple(out)
    goals = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = [f for f in re.split(r"[,\s]+", line) if f]
        try:
            if len(fields) != 2:
                raise ValueError
            goals.append((float(fields[0]), float(fields[1])))
        except ValueError:
            raise DesignError(f"{p}:{lineno}: expected 'x y' in cm, got {raw.strip()!r}") \
                from None
    if not goals:
        raise DesignError(f"{p}: no waypoints in the file")
    return tuple(goals)


# ---- the numbers ------------------------------------------------------------------------------

def _gains(opts: BuildOptions, period_ms: float,
           dr_unit: float) -> dict[str, FixedGain | None]:
    """The firmware's multipliers; `dr_unit` is the cm/s of one unit of the *Speed tables."""
    r = opts.robot
    half_l = r.wheelbase_cm / 2
    per_k1_v = 1.0 / POS_PER_CM / SPEED_UNIT
    per_k2 = (2 * math.pi / 256) * half_l / SPEED_UNIT
    per_k1_w = half_l / SPEED_UNIT / 127**2
    t = period_ms / 1000.0
    kv = fixed_multiplier("Kv", "k1, levels per position unit", opts.k1 * per_k1_v,
                          param="k1", per_param=per_k1_v)
    ka = None if opts.k2 == 0 else fixed_multiplier(
        "Ka", "k2 L/2, levels per brad", opts.k2 * per_k2, param="k2", per_param=per_k2)
    kb = fixed_multiplier("Kb", "k1 L/2, levels per SIN*COS", opts.k1 * per_k1_w,
                          param="k1", per_param=per_k1_w)
    kth = fixed_multiplier("Kth", "heading change per pass per speed unit", dr_unit * t
                           / r.wheelbase_cm * 256 / (2 * math.pi) * 256,
                           param="wheel base / period")
    kxy = fixed_multiplier("Kxy", "travel per pass per speed unit", dr_unit * t
                           * POS_PER_CM * 256 / 2, param="loop period")
    w_peak = 128 * (ka.represented if ka else 0.0) + 127 * 127 * kb.represented
    if w_peak > V_CAP:
        limit = (V_CAP - 127 * 127 * kb.represented) / 128 / per_k2
        raise DesignValueError(f"{{k2}} = {opts.k2:g} with {{k1}} = {opts.k1:g}: the turning "
                               f"term would overflow 16 bits; allowed {{k2}} up to "
                               f"{max(limit, 0):.4g} for this k1", name="k2", value=opts.k2,
                               names=("k2", "k1"))
    return {"kv": kv, "ka": ka, "kb": kb, "kth": kth, "kxy": kxy}


def gain_grid(k1s: Any, k2s: Any,
              robot: Robot = DEFAULT_ROBOT) -> tuple[np.ndarray, np.ndarray]:
    """What `build` makes of each (k1, k2): DistCap in cm per k1 (NaN where k1 is refused) and
    a (len(k2s), len(k1s)) mask of the pairs `build` refuses.

    `sweep` uses it so it neither ranks pairs `build` refuses nor models a different law: the
    firmware caps d at DistCap in v = k1 d cos(alpha) (205 cm at k1 = 10, 20.5 cm at 100).
    The same checks as `_gains` (the multipliers Kv, Ka, Kb, the turning term's 16 bits),
    separated by gain so that a million-pair grid costs one check per value.
    """
    half_l = robot.wheelbase_cm / 2
    per_k1_v = 1.0 / POS_PER_CM / SPEED_UNIT
    per_k2 = (2 * math.pi / 256) * half_l / SPEED_UNIT
    per_k1_w = half_l / SPEED_UNIT / 127**2
    k1a, k2a = np.asarray(k1s, dtype=float), np.asarray(k2s, dtype=float)
    caps, kb_rep = np.full(k1a.shape, np.nan), np.full(k1a.shape, np.inf)
    for i, k1 in enumerate(k1a):
        try:
            _check_range("k1", float(k1), 0.0, K_MAX, lo_open=True)
            kv = fixed_multiplier("Kv", "", k1 * per_k1_v)
            kb = fixed_multiplier("Kb", "", k1 * per_k1_w)
        except DesignValueError:
            continue
        caps[i] = min(65535, int(V_CAP / kv.represented)) / POS_PER_CM
        kb_rep[i] = kb.represented
    ka_rep = np.full(k2a.shape, np.inf)
    for j, k2 in enumerate(k2a):
        try:
            _check_range("k2", float(k2), 0.0, K_MAX)
            ka_rep[j] = 0.0 if k2 == 0 else fixed_multiplier("Ka", "", k2 * per_k2).represented
        except DesignValueError:
            continue
    with np.errstate(invalid="ignore"):
        peak = 128 * ka_rep[:, None] + 127 * 127 * kb_rep[None, :]
    return caps, ~(peak <= V_CAP)


def _period(pulse_sum: float, exe_ms: float, pause_ms: float) -> float:
    return pulse_sum * timing.PULSE_UNIT_MS + exe_ms + pause_ms


def _parameters(opts: BuildOptions, info_kind: str, extra: list[tuple[str, str]]) \
        -> list[tuple[str, str]]:
    r = opts.robot
    rows: list[tuple[str, str]] = []
    if info_kind == "navigation":
        rows += [("k1", f"{opts.k1:g} 1/s"), ("k2", f"{opts.k2:g} 1/s")]
        if opts.template == "obstacle_avoidance":
            rows += [("f_r", f"{opts.fr:g} cm"), ("d", f"{opts.d:g} cm"),
                     ("avoidance hold", f"{opts.hold_cycles} cycles after a sighting")]
        goals = "  ".join(f"({x:g}, {y:g})" for x, y in opts.targets)
        rows += [("goals (cm)", goals), ("stop radius", f"{opts.stop_radius_cm:g} cm")]
        if len(opts.targets) > 1:
            rows.append(("waypoint radius", f"{opts.waypoint_radius_cm:g} cm"))
        rows.append(("telemetry", f"every {opts.telemetry} cycles (A + B)" if opts.telemetry
                     else "off"))
    rows += [
        ("robot", r.source if opts.calibration_file is None else Path(r.source).name),
        ("wheel diameter", f"{r.wheel_diameter_cm:g} cm"),
        ("wheel base L", f"{r.wheelbase_cm:g} cm"),
        ("pulse window", f"{r.pulse_min}..{r.pulse_max} (2 us units)"),
    ]
    for side, servo in (("left", r.left), ("right", r.right)):
        if servo.points:
            desc = f"measured, {len(servo.points)} points"
        else:
            desc = (f"center {servo.center:g}, {servo.rpm_max:g} rpm max, tanh scale "
                    f"{servo.delta0:g}, dead band {servo.dead_band:g}")
        rows.append((f"servo {side}", desc))
    rows.append(("top wheel speed", f"{r.v_max_cm_s:.2f} cm/s"))
    return rows + extra


def _command(opts: BuildOptions, kind: str) -> str:
    parts = ["stampgen build", f"--template {opts.template}"]
    if kind == "navigation":
        parts += [f"--k1 {opts.k1:g}", f"--k2 {opts.k2:g}"]
        if opts.template == "obstacle_avoidance":
            parts += [f"--fr {opts.fr:g}", f"--d {opts.d:g}"]
            if opts.hold_cycles != 4:
                parts.append(f"--hold {opts.hold_cycles}")
        if opts.waypoints_file:
            parts.append(f"--waypoints {Path(opts.waypoints_file).name}")
        else:
            parts.append("--target {:g} {:g}".format(*opts.targets[0]))
        if opts.stop_radius_cm != 1.0:
            parts.append(f"--stop-radius {opts.stop_radius_cm:g}")
        if opts.telemetry:
            parts.append(f"--telemetry {opts.telemetry}")
        if opts.timing != "vm":
            parts.append(f"--timing {opts.timing}")
    if kind == "utility" and (opts.template == "straight_run" or is_template_file(opts.template)):
        parts.append(f"--distance {opts.distance_cm:g}")
    if opts.calibration_file:
        parts.append(f"--calibration {Path(opts.calibration_file).name}")
    if opts.name:
        parts.append(f"--name {opts.name}")
    return " ".join(parts)


#: PAUSE pads that make both ways through an IF take as long (dead reckoning assumes every
#: pass of a kind lasts the same): constant name -> the IF line it evens out
PADS = {"AvoidPad": "IF avoid > 0 THEN", "SeenPad": "IF irL = 0 OR irR = 0 THEN"}


def _pads(source: str, pads: dict[str, int]) -> dict[str, int]:
    """Each pad = the slower branch's time - the faster one's (the pad's own wait excluded)."""
    out = dict(pads)
    for name, header in PADS.items():
        if f"PAUSE {name}" not in source:
            continue
        times = [t.exe_ms for t in timing.branch_times(source, header)]
        out[name] = max(0, int(round(max(times) - min(times))))
    return out


def _navigation(opts: BuildOptions, period_ms: float, pauses: dict[str, int],
                exes: dict[str, float],
                pads: dict[str, int] | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """(template context `nav`, record fragment) for a loop period of `period_ms`."""
    r = opts.robot
    vmax = int(math.floor(r.v_max_cm_s / SPEED_UNIT + 1e-9))
    if not 4 <= vmax <= 255:
        raise DesignError(f"{r.source}: top wheel speed {r.v_max_cm_s:.2f} cm/s gives {vmax} "
                            f"speed levels of {SPEED_UNIT} cm/s; 4..255 are supported")
    left = tables.speed_table(r, "left", SPEED_UNIT, vmax)
    right = tables.speed_table(r, "right", SPEED_UNIT, vmax)
    # dead reckoning integrates what each sent width really does (the servo model), in units
    # that make the fastest wheel speed fit a signed byte
    peak = max(float(np.max(np.abs(left.model_speed))), float(np.max(np.abs(right.model_speed))))
    dr_unit = peak / DR_PEAK
    left_dr = [int(round(v / dr_unit)) for v in left.model_speed]
    right_dr = [int(round(v / dr_unit)) for v in right.model_speed]
    g = _gains(opts, period_ms, dr_unit)
    kv = g["kv"]
    assert kv is not None
    dist_cap = min(65535, int(V_CAP / kv.represented))
    waypoints = [(int(round(x * POS_PER_CM)), int(round(y * POS_PER_CM))) for x, y in opts.targets]
    d_r = math.hypot(opts.fr, opts.d)
    beta_rad = control.avoidance_angle(opts.fr, opts.d)
    beta = to_brads(beta_rad)
    if not 1 <= beta <= 63:  # pragma: no cover - atan(f_r/d_r) lies in (0, 45] degrees
        raise DesignValueError(f"{{fr}}/{{d}}: beta = {math.degrees(beta_rad):.1f} deg is "
                               "not usable", name="fr", value=opts.fr, names=("fr", "d"))
    dr_pos = int(round(d_r * POS_PER_CM))
    if dr_pos > 65535:  # pragma: no cover - fr, d <= 500 cm
        raise DesignValueError("{fr}/{d}: d_r does not fit 16 bits", name="fr", value=opts.fr,
                               names=("fr", "d"))
    nav = {
        "pos_per_cm": POS_PER_CM, "speed_unit": SPEED_UNIT, "vmax": vmax, "dist_cap": dist_cap,
        "stop_radius": int(round(opts.stop_radius_cm * POS_PER_CM)),
        "stop_radius_cm": opts.stop_radius_cm,
        "wp_radius": int(round(opts.waypoint_radius_cm * POS_PER_CM)),
        "wp_radius_cm": opts.waypoint_radius_cm,
        "last_wp": len(waypoints) - 1, "waypoints": waypoints,
        "pulse_base": tables.PULSE_BASE,
        "left_table": left.data_bytes(), "right_table": right.data_bytes(),
        "left_speed": left_dr, "right_speed": right_dr,
        "dr_unit": dr_unit,
        # a pass lasts 2 us longer per PULSOUT unit the two widths add up beyond 1500
        # (3.0 ms, what `period_ms` assumes): 8 * 65536 * 2 us / period, for the heading
        "width_zero": 2 * 750 - 2 * tables.PULSE_BASE,
        "width_kp": int(round(8 * 65536 * timing.PULSE_UNIT_MS / period_ms)),
        "center_left": int(left.widths[vmax]), "center_right": int(right.widths[vmax]),
        "gains": [x for x in g.values() if x is not None],
        "kv": g["kv"], "ka": g["ka"], "kb": g["kb"], "kth": g["kth"], "kxy": g["kxy"],
        "pauses": pauses, "period_ms": period_ms, "target_ms": TARGET_PERIOD_MS,
        "telemetry": opts.telemetry, "goal_indent": 6,
        "d_r_cm": d_r, "beta": beta, "beta_deg": math.degrees(beta_rad),
        "dr_pos": dr_pos, "hold": opts.hold_cycles,
        "pads": pads or {name: 0 for name in PADS},
    }
    v_av, w_av = control.avoidance(opts.fr, opts.d, opts.k1, opts.k2)
    rec = {
        "units": {"position_per_cm": POS_PER_CM, "speed_level_cm_s": SPEED_UNIT,
                  "heading": "1/256 brad", "speed_levels": vmax},
        "gains": [x.record() for x in g.values() if x is not None],
        "waypoints": [{"cm": [x, y], "units": [wx, wy],
                       "error_cm": [wx / POS_PER_CM - x, wy / POS_PER_CM - y]}
                      for (x, y), (wx, wy) in zip(opts.targets, waypoints, strict=True)],
        "tables": {
            "speed_level_cm_s": SPEED_UNIT,
            "left_pulse": left.widths.tolist(), "right_pulse": right.widths.tolist(),
            "left_max_error_cm_s": left.max_error, "right_max_error_cm_s": right.max_error,
            "dead_reckoning_unit_cm_s": dr_unit, "left_speed_units": left_dr,
            "right_speed_units": right_dr,
        },
        "limits": {"dist_cap_units": dist_cap, "v_cap_levels": V_CAP},
    }
    if opts.template == "obstacle_avoidance":
        rec["avoidance"] = {
            "f_r_cm": opts.fr, "d_cm": opts.d, "d_r_cm": d_r, "d_r_units": dr_pos,
            "beta_deg": math.degrees(beta_rad), "beta_brads": beta,
            "beta_error_deg": beta * 360 / 256 - math.degrees(beta_rad),
            "v_cm_s": float(v_av), "w_rad_s": float(w_av),
            "both_sides": "virtual goal at 180 deg - beta (back away, turning)",
        }
    return nav, rec


def _round_floats(obj: Any, digits: int = 6) -> Any:
    """Round floats in the record so it is the same on every platform's libm."""
    if isinstance(obj, float):
        return float(f"{obj:.{digits}g}") if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _round_floats(v, digits) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_round_floats(v, digits) for v in obj]
    if isinstance(obj, np.generic):
        return _round_floats(obj.item(), digits)
    return obj


# ---- RAM / EEPROM ------------------------------------------------------------------------------

@functools.lru_cache(maxsize=4)
def _compile(source: str) -> Program:
    """The tokenizer's image of `source`, once: the VM timing and the usage check both need it."""
    return tokenize(source)


def _usage(name: str, source: str) -> dict[str, Any]:
    """RAM and EEPROM use from the tokenizer; refuse what does not compile or does not fit."""
    try:
        program = _compile(source)
    except PBasicError as exc:
        if exc.code in (126, 127):  # Out of variable space / EEPROM full
            raise DesignError(f"{name}: does not fit the BS2 ({exc.message}): it has "
                                f"{RAM_LIMIT} bytes of RAM and {EEPROM_LIMIT} of EEPROM; "
                                "use fewer waypoints") from None
        raise DesignError(
            f"{name}.bs2:{exc.line}:{exc.column}: the generated program does not compile "
            f"({exc.message}); this is a stampgen template bug, please report it") from None
    flags = bytes(program.flags)
    counts = list(program.var_counts)
    usage = {"source": "tokenizer",
             "eeprom_bytes": sum(1 for f in flags if f & 3),
             "program_bytes": sum(1 for f in flags if f & 3 == 3),
             "ram_bytes": (counts[0] + 4 * counts[1] + 8 * counts[2] + 16 * counts[3] + 7) // 8,
             "var_counts": counts, "ram_limit": RAM_LIMIT, "eeprom_limit": EEPROM_LIMIT}
    check_fit(name, usage)
    return usage


def check_fit(name: str, usage: dict[str, Any]) -> None:
    """Refuse a program whose RAM or EEPROM use exceeds the BS2's."""
    if usage["ram_bytes"] > RAM_LIMIT:
        raise DesignError(f"{name}: needs {usage['ram_bytes']} bytes of variable RAM, the BS2 "
                            f"has {RAM_LIMIT}")
    if usage["eeprom_bytes"] > EEPROM_LIMIT:
        raise DesignError(f"{name}: needs {usage['eeprom_bytes']} bytes of EEPROM, the BS2 has "
                            f"{EEPROM_LIMIT}; use fewer waypoints")


# ---- build -------------------------------------------------------------------------------------

def _pause_for(exe_ms: float, pulse_sum: float) -> int:
    return max(0, int(round(TARGET_PERIOD_MS - pulse_sum * timing.PULSE_UNIT_MS - exe_ms)))


def build(opts: BuildOptions) -> Build:
    """Validate, design, render and check one program.

    A value out of range is a DesignValueError naming the BuildOptions field; a program that
    does not fit the BS2 a DesignError; a template that does not compile a PBasicError.
    """
    validate(opts)
    info = template_info(opts.template)
    name = opts.name or default_name(opts)
    r = opts.robot
    base = {"version": __version__, "template": template_stem(opts.template), "name": name,
            "summary": info.summary, "command": _command(opts, info.kind)}
    record: dict[str, Any] = {"stampgen": __version__, "template": opts.template, "name": name,
                              "kind": info.kind}
    warnings: list[str] = []
    notes: list[str] = []  # parameters the fixed-point firmware cannot tell apart
    if info.kind == "navigation":
        straight = 2 * 750.0  # complementary pulses always sum to 3.0 ms (robot.md 1.4)
        names = ["A", "B", "T1", "T2"] if opts.telemetry else ["A", "B"]
        exes = {n: 10.0 for n in names}
        pauses = {n: 10 for n in names}
        measured: dict[str, float] | None = None
        predicted: dict[str, float] | None = None  # the statement model's, for the record
        avoiding = opts.template == "obstacle_avoidance"
        pads = {name: 0 for name in PADS}  # ms of PAUSE evening out the branches of a pass
        for _ in range(8):  # render, time each pass, choose the pauses, until nothing changes
            periods = {n: _period(straight, exes[n], pauses[n]) for n in names}
            period = (periods["A"] + periods["B"]) / 2  # what dead reckoning integrates
            nav, nav_rec = _navigation(opts, period, pauses, exes, pads)
            how = "virtual BS2" if measured else ("measured" if r.t_exe_ms is not None
                                                   else "statement model")
            ctx = dict(base, parameters=_parameters(opts, info.kind, _timing_rows(
                exes, pauses, periods, how)), nav=nav)
            source = render(opts.template, ctx)
            if measured is None:
                passes = timing.loop_passes(source)
                if len(passes) != len(names):  # pragma: no cover - a template bug
                    raise DesignError(f"template {opts.template}: {len(passes)} passes, "
                                        f"expected {len(names)}")
                new_exes = {n: round(t.exe_ms, 3) for n, t in zip(names, passes, strict=True)}
                if r.t_exe_ms is not None:  # measured T_exe of the heavier pass A
                    scale = r.t_exe_ms / new_exes["A"]
                    new_exes = {n: round(v * scale, 3) for n, v in new_exes.items()}
            else:
                new_exes = measured
            new_pauses = {n: _pause_for(new_exes[n], straight) for n in names}
            new_pads = _pads(source, pads) if measured is None else pads
            if (new_exes, new_pauses, new_pads) != (exes, pauses, pads):
                exes, pauses, pads = new_exes, new_pauses, new_pads
                continue
            if avoiding and measured is not None:  # AvoidPad from the VM: avoiding vs seeking
                seen = _measure_on_vm(source, names, opts.telemetry, pauses, warnings,
                                      ir_level=0)
                if seen is not None:
                    new_pad = max(0, pads["AvoidPad"] + int(round(measured["A"] - seen["A"])))
                    if new_pad != pads["AvoidPad"]:
                        pads = dict(pads, AvoidPad=new_pad)
                        continue
            if opts.timing == "vm" and measured is None and r.t_exe_ms is None:
                predicted = dict(periods)  # (a T_exe measured on the robot wins over the VM)
                measured = _measure_on_vm(source, names, opts.telemetry, pauses, warnings)
                if measured is not None:
                    continue
            break
        else:  # pragma: no cover - the model converges in two or three passes
            raise DesignError("timing model did not converge")
        p_loop = max(periods.values())
        if p_loop > 25.0:
            warnings.append(f"a servo loop pass takes {p_loop:.1f} ms, more than the servos' "
                            "~25 ms pulse timeout: they slow down between pulses")
        cycle = periods["A"] + periods["B"]
        if opts.k2 == 0:
            warnings.append("k2 = 0: the bearing never decays (docs/tour.md): the robot keeps "
                            "its initial bearing and spirals in; a goal at 90 degrees to the "
                            "side is never reached")
        if opts.template == "obstacle_avoidance":
            v_av, w_av = control.avoidance(opts.fr, opts.d, opts.k1, opts.k2)
            notes.append(beta_quantisation_note(opts.fr, opts.d))
            radius = abs(float(v_av / w_av)) if w_av else math.inf
            if radius > 50:  # the IR sees ~25 cm ahead: a wider swerve cannot miss the object
                warnings.append(f"eq. (5) swerves on a {radius:.0f} cm radius with these gains "
                                "(v / w; k2 adds the turning): too wide to miss what the IR "
                                "headlights see at ~25 cm")
        for gain_name, k in (("k1", opts.k1), ("k2", opts.k2)):
            if k * cycle / 1000 >= 1:
                warnings.append(f"{gain_name} * control period = {k * cycle / 1000:.2f} >= 1: "
                                "the sampled loop overshoots (>= 2 oscillates)")
        record["parameters"] = {"k1": opts.k1, "k2": opts.k2, "goals_cm": opts.targets,
                                "stop_radius_cm": opts.stop_radius_cm,
                                "waypoint_radius_cm": opts.waypoint_radius_cm,
                                "telemetry_every": opts.telemetry}
        if opts.template == "obstacle_avoidance":
            record["parameters"].update({"f_r_cm": opts.fr, "d_cm": opts.d,
                                         "hold_cycles": opts.hold_cycles})
        record.update(nav_rec)
        record["timing"] = {
            "model": "virtual BS2 (build --timing vm)" if measured else
            "measured (calibration)" if r.t_exe_ms is not None else
            "statement model (stampgen/design/timing.py)",
            "target_pass_ms": TARGET_PERIOD_MS, "pulses_ms": straight * timing.PULSE_UNIT_MS,
            "passes": {n: {"t_exe_ms": exes[n], "pause_ms": pauses[n], "period_ms": periods[n]}
                       for n in names},
            "t_exe_ms": exes["A"], "period_ms": period, "pulses_per_s": 1000 / period,
            "control_period_ms": cycle, "pads_ms": pads,
            "telemetry_bytes": 19 if opts.telemetry else 0,
        }
        if measured and predicted:  # issue 6: predicted and emulated side by side, within 2 %
            cycle_pred = predicted["A"] + predicted["B"]
            agree = abs(cycle_pred - cycle) <= 0.02 * cycle
            record["timing"]["predicted_vs_emulated"] = {
                "predicted_control_period_ms": cycle_pred, "emulated_control_period_ms": cycle,
                "predicted_passes_ms": predicted, "agree_within_2_percent": agree}
            if not agree:
                warnings.append(f"the statement model's control period {cycle_pred:.2f} ms is "
                                f"more than 2 % off the virtual BS2's {cycle:.2f} ms")
    else:
        source, util_rec = _utility(opts, base)
        record["parameters"] = util_rec.pop("parameters")
        record.update(util_rec)
    record["robot"] = _robot_record(r)
    usage = _usage(name, source)
    record["usage"] = usage
    record["warnings"] = warnings
    record["notes"] = notes
    return Build(name, source, _round_floats(record))


#: build options that only some templates read (every template reads --calibration, --name, ...)
_NAVIGATION_ONLY = ("k1", "k2", "target", "waypoints", "telemetry", "stop_radius")
_AVOIDANCE_ONLY = ("fr", "d", "hold")


def unused_options(template: str, kind: str) -> tuple[str, ...]:
    """The build options that have no effect on this template, so a user who gives one is told."""
    unused: list[str] = []
    if is_template_file(template):  # a user's template may read any of them
        return ()
    if kind != "navigation":
        unused += [*_NAVIGATION_ONLY, *_AVOIDANCE_ONLY]
    elif template != "obstacle_avoidance":
        unused += _AVOIDANCE_ONLY
    if template != "straight_run":
        unused.append("distance")
    return tuple(unused)


def beta_quantisation_note(fr: float, d: float) -> str:
    """Say which obstacle distances d give the same eq. (5) beta in binary radians as this one.

    beta = atan(f_r / sqrt(f_r^2 + d^2)) is 45 deg at d = 0 and changes slowly with d, while the
    firmware keeps it in brads (1.41 deg each): a whole range of d gives identical steering.
    """
    beta = to_brads(control.avoidance_angle(fr, d))
    step = 2 * math.pi / 256
    def d_at(angle: float) -> float:  # inverse of beta(d) on (0, 45] deg, clipped to d >= 0
        if angle >= math.pi / 4:
            return 0.0
        return fr * math.sqrt(max(0.0, 1 / math.tan(angle) ** 2 - 1))
    lo = d_at((beta + 0.5) * step)
    hi = min(d_at((beta - 0.5) * step), 500.0)
    return (f"--d {d:g}: beta = {math.degrees(control.avoidance_angle(fr, d)):.2f} deg is "
            f"{beta} brads ({beta * 360 / 256:.2f} deg) in the firmware, the same for every d "
            f"from {lo:.1f} to {hi:.1f} cm at --fr {fr:g}; within that range only d_r changes")


def _timing_rows(exes: dict[str, float], pauses: dict[str, int], periods: dict[str, float],
                 how: str) -> list[tuple[str, str]]:
    rows = [(f"pass {n}", f"3.00 + T_exe {exes[n]:.2f} + PAUSE {pauses[n]} = {periods[n]:.2f} ms")
            for n in exes]
    return [("eq. (3) per pass", f"l_r + l_l + T_exe + T (T_exe: {how})"), *rows]


def _measure_on_vm(source: str, names: list[str], telemetry: int, pauses: dict[str, int],
                   warnings: list[str], ir_level: int = 1) -> dict[str, float] | None:
    """T_exe of each pass on the virtual BS2, or None (with a warning) if it cannot be seen."""
    sequence = ["A", "B"] * max(telemetry, 1) + (["T1", "T2"] if telemetry else [])
    try:
        got = measure_passes(_compile(source).eeprom, sequence, pauses, ir_level=ir_level)
    except StampgenError as exc:  # a program the tokenizer or the VM refuses: say so, go on
        warnings.append(f"--timing vm: the virtual BS2 could not run the program ({exc}); "
                        "kept the statement model")
        return None
    if got is None:
        warnings.append("--timing vm: the program ended before every pass ran; "
                        "kept the statement model")
        return None
    return {n: round(got[n], 3) for n in names}


def _robot_record(r: Robot) -> dict[str, Any]:
    def servo(s: Any) -> dict[str, Any]:
        if s.points:
            return {"points": [list(p) for p in s.points]}
        return {"center": s.center, "rpm_max": s.rpm_max, "delta0": s.delta0,
                "dead_band": s.dead_band}

    return {"source": Path(r.source).name if r.source.endswith((".toml", ".json")) else r.source,
            "wheel_diameter_cm": r.wheel_diameter_cm, "wheelbase_cm": r.wheelbase_cm,
            "pulse_min": r.pulse_min, "pulse_max": r.pulse_max,
            "left": servo(r.left), "right": servo(r.right), "v_max_cm_s": r.v_max_cm_s,
            "w_max_rad_s": r.w_max_rad_s, "t_exe_ms": r.t_exe_ms}


def _utility(opts: BuildOptions, base: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """Render a utility template; its only loop is timed for eq. (3) too."""
    r = opts.robot
    left = tables.speed_table(r, "left", SPEED_UNIT, int(r.v_max_cm_s / SPEED_UNIT))
    right = tables.speed_table(r, "right", SPEED_UNIT, int(r.v_max_cm_s / SPEED_UNIT))
    vmax = left.levels
    center_l, center_r = int(left.widths[vmax]), int(right.widths[vmax])
    fwd_l, fwd_r = int(left.widths[-1]), int(right.widths[-1])
    spin_l, spin_r = int(left.widths[0]), int(right.widths[-1])
    speed = vmax * SPEED_UNIT
    turn_rate = 2 * speed / r.wheelbase_cm
    util: dict[str, Any] = {"center_left": center_l, "center_right": center_r,
                            "fwd_left": fwd_l, "fwd_right": fwd_r,
                            "spin_left": spin_l, "spin_right": spin_r, "pause_ms": 20,
                            "distance_cm": opts.distance_cm, "speed_cm_s": speed,
                            "wheelbase_cm": r.wheelbase_cm, "turn_rate": turn_rate}
    # the servo pulses of one loop pass (eq. 3's l_r + l_l); a user's template is taken to drive
    pulse_sum = {"servo_centering": center_l + center_r, "straight_run": fwd_l + fwd_r,
                 "ir_test": 0}.get(opts.template, fwd_l + fwd_r)
    exe = 0.0
    period = 0.0
    for _ in range(3):
        period = _period(pulse_sum, exe, 20 if opts.template != "ir_test" else 100)
        util.update(period_ms=period, run_pulses=timing.pulses_for_distance(
            opts.distance_cm, speed, period), turn_pulses=timing.pulses_for_angle(
            2 * math.pi, turn_rate, period),
            distance_table=tables.distance_table([10, 25, 50, 100, 200], speed, period),
            angle_table=tables.angle_table([15, 30, 45, 90, 180, 360], turn_rate, period))
        extra = [("T_exe", f"{exe:.2f} ms (statement model)"),
                 ("eq. (3) period", f"{period:.2f} ms ({1000 / period:.2f} loops/s)")]
        if opts.template == "straight_run" or is_template_file(opts.template):
            extra.insert(0, ("distance", f"{opts.distance_cm:g} cm"))
        ctx = dict(base, parameters=_parameters(opts, "utility", extra), util=util)
        source = render(opts.template, ctx)
        try:
            new_exe = max(t.exe_ms for t in timing.loop_timing(source).values())
        except ValueError:  # a user's template without the loop eq. (3) times
            raise DesignValueError(
                f"template {opts.template}: a utility template needs a 'Main:' label right "
                "before its servo loop, a DO...LOOP or FOR...NEXT with no loop inside (eq. (3) "
                "times one pass of it)", name="template", value=opts.template) from None
        if r.t_exe_ms is not None and opts.template == "straight_run":
            new_exe = r.t_exe_ms
        if new_exe == exe:
            break
        exe = new_exe
    rec: dict[str, Any] = {
        "parameters": {"distance_cm": opts.distance_cm}
        if opts.template == "straight_run" or is_template_file(opts.template) else {},
        "timing": {"t_exe_ms": exe, "period_ms": period, "pulses_per_s": 1000 / period},
        "pulses": {k: util[k] for k in ("center_left", "center_right", "fwd_left", "fwd_right",
                                        "spin_left", "spin_right")},
    }
    if opts.template == "straight_run":
        rec["tables"] = {"distance_cm_to_pulses": util["distance_table"],
                         "angle_deg_to_pulses": util["angle_table"],
                         "speed_cm_s": speed, "turn_rate_rad_s": turn_rate,
                         "run_pulses": util["run_pulses"], "turn_pulses": util["turn_pulses"]}
    return source, rec


def write_build(result: Build, out_dir: str | Path,
                inputs: Iterable[str | Path | None] = ()) -> tuple[Path, Path]:
    """Write NAME.json and NAME.bs2 into out_dir, both or neither (each one atomically).

    A target that cannot be a file is refused before anything is written; if the .bs2 still
    fails (a full disk), the .json goes back to what it was, so the pair never disagrees.
    """
    folder = Path(out_dir)
    if folder.exists() and not folder.is_dir():
        raise DesignError(f"{literal(folder)}: not a folder ({{out_dir}} names the folder to write "
                          "NAME.bs2 and NAME.json into; it is created if missing)",
                          name="out_dir", value=str(folder), names=("out_dir",))
    json_path, bs2_path = folder / f"{result.name}.json", folder / f"{result.name}.bs2"
    refuse_same_file([("build output", json_path), ("build output", bs2_path)], inputs)
    for target in (json_path, bs2_path):
        if target.exists() and not target.is_file():
            raise DesignError(f"{literal(target)}: exists and is not a file; choose another "
                              "{name} or {out_dir}", value=str(target), names=("name", "out_dir"))
    old_json = json_path.read_bytes() if json_path.is_file() else None
    write_atomic(json_path, json.dumps(result.record, indent=2) + "\n")
    try:
        write_atomic(bs2_path, result.source)
    except StampgenError:
        if old_json is None:
            json_path.unlink(missing_ok=True)
        else:
            write_atomic(json_path, old_json)
        raise
    return bs2_path, json_path
