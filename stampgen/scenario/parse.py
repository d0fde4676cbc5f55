"""Reading scenario files: TOML in, a validated `Scenario` out (format: the package docstring).

`parse_scenario` is pure (text in, Scenario or ScenarioError out); `load_scenario` reads the file
and checks that the program it names exists. TOML readers give no line numbers for keys, so
`KeyLines` finds each key's line in the text itself: every error is `FILE:LINE: key: problem`.
"""

from __future__ import annotations

import math
import re
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from stampgen.errors import StampgenError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on 3.10 only
    import tomli as tomllib


class ScenarioError(StampgenError):
    """An invalid scenario file (the command line: exit code 2, the test could not even
    start)."""


#: step kinds and whether they wait (take a timeout)
STEP_KINDS = {
    "wait_debug": True,
    "send": False,
    "set_pin": False,
    "wait": False,
    "expect_pin": False,
    "expect_pulse": True,
    "expect_reached": True,
    "fail_debug": False,
}


@dataclass(frozen=True)
class Step:
    """One [[step]]: its kind, its value (bytes, number, or a dict of numbers) and its timeout."""

    number: int  #: from 1
    kind: str
    value: Any
    timeout: float
    line: int


@dataclass(frozen=True)
class Scenario:
    """A validated scenario; `program` and a world or robot file are resolved to paths."""

    origin: str
    name: str
    program: str
    timeout: float
    steps: tuple[Step, ...]
    fail_debug: tuple[bytes, ...] = ()
    world: str | None = None
    robot: str = "ideal"
    lines: dict[str, int] = field(default_factory=dict, compare=False)


_HEADER = re.compile(r"^\s*\[\[?\s*([A-Za-z0-9_.\"' -]+?)\s*\]\]?\s*(#.*)?$")
_KEY = re.compile(r"^\s*([A-Za-z0-9_-]+)\s*=")


class KeyLines:
    """Where each key sits in the TOML text: "program" -> 3, "step[2].send" -> 9.

    A simple line scan, good for the files people write (keys at the start of a line, [[step]]
    headers); an inline table's keys are found on the line of the table's key.
    """

    def __init__(self, text: str) -> None:
        self.lines: dict[str, int] = {}
        prefix = ""
        steps = 0
        for n, raw in enumerate(text.splitlines(), start=1):
            header = _HEADER.match(raw)
            if header and raw.lstrip().startswith("["):
                name = header.group(1).strip().strip("\"'")
                if raw.lstrip().startswith("[[") and name == "step":
                    steps += 1
                    prefix = f"step[{steps}]"
                elif name.startswith("step."):
                    prefix = f"step[{steps}].{name[5:]}"
                else:
                    prefix = name
                self.lines.setdefault(prefix, n)
                continue
            key = _KEY.match(raw)
            if key:
                full = f"{prefix}.{key.group(1)}" if prefix else key.group(1)
                self.lines.setdefault(full, n)

    def of(self, key: str) -> int:
        """The line of `key`, else of the nearest enclosing key that was found, else 1."""
        while key:
            if key in self.lines:
                return self.lines[key]
            if key.endswith("]") and "[" in key:  # fail_debug[0] -> fail_debug
                key = key[: key.rindex("[")]
            else:
                key = key.rsplit(".", 1)[0] if "." in key else ""
        return 1


_ESCAPE = re.compile(r"\\(x[0-9A-Fa-f]{2}|[rnt\\0]|.|$)")
_SIMPLE = {"r": "\r", "n": "\n", "t": "\t", "\\": "\\", "0": "\0"}


def unescape(text: str) -> bytes:
    """The bytes a scenario text stands for: \\r \\n \\t \\\\ \\0 \\xNN expanded, Latin-1.

    ValueError names the bad escape or character.
    """

    def one(m: re.Match[str]) -> str:
        code = m.group(1)
        if code.startswith("x") and len(code) == 3:
            return chr(int(code[1:], 16))
        if code in _SIMPLE:
            return _SIMPLE[code]
        raise ValueError(f"unknown escape \\{code} (allowed: \\r \\n \\t \\\\ \\0 \\xNN)")

    out = _ESCAPE.sub(one, text)
    bad = next((c for c in out if ord(c) > 255), None)
    if bad is not None:
        raise ValueError(f"{bad!r} is not a byte (use \\xNN for 128..255)")
    return out.encode("latin-1")


def parse_scenario(text: str, origin: str, base: Path | None = None) -> Scenario:
    """Validate a scenario document; paths in it are resolved against `base` (its folder)."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        where = re.search(r"\(at line (\d+), column (\d+)\)", msg)
        if where:
            msg = msg[: where.start()].strip()
            raise ScenarioError(
                f"{origin}:{where.group(1)}:{where.group(2)}: invalid TOML: {msg}"
            ) from None
        raise ScenarioError(f"{origin}: invalid TOML: {msg}") from None
    return _Validator(origin, KeyLines(text), base or Path(".")).build(doc)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; its program (and world or robot file) must exist."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read ({exc.strerror or exc})") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{p}: not UTF-8 text (byte {exc.start})") from None
    sc = parse_scenario(text, str(p), p.parent)
    if sc.world is not None and (p.parent / sc.world).is_file():
        sc = replace(sc, world=str(p.parent / sc.world))
    if sc.world is not None:
        from stampgen.sim.world import load_world

        try:
            load_world(sc.world)
        except StampgenError as exc:
            raise ScenarioError(f"{p}:{sc.lines.get('world', 1)}: world: {exc.message}") from None
    if sc.robot not in ("ideal", "noisy"):
        from stampgen.design.robot import load_calibration

        try:
            load_calibration(sc.robot)
        except StampgenError as exc:
            raise ScenarioError(f"{p}:{sc.lines.get('robot', 1)}: robot: {exc.message}") from None
    if not Path(sc.program).is_file():
        raise ScenarioError(
            f"{p}:{sc.lines.get('program', 1)}: program: no such file: {sc.program}"
        )
    return sc


class _Validator:
    """Turns the parsed TOML into a Scenario, naming the line and key of every problem."""

    def __init__(self, origin: str, lines: KeyLines, base: Path) -> None:
        self.origin, self.key_lines, self.base = origin, lines, base

    def fail(self, key: str, problem: str) -> ScenarioError:
        return ScenarioError(f"{self.origin}:{self.key_lines.of(key)}: {key}: {problem}")

    def known(self, doc: dict[str, Any], key: str, allowed: set[str]) -> None:
        extra = sorted(set(doc) - allowed)
        if extra:
            raise self.fail(
                f"{key}.{extra[0]}" if key else extra[0],
                f"unknown key (allowed: {', '.join(sorted(allowed))})",
            )

    def number(self, value: Any, key: str, *, minimum: float = 0.0, strict: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(key, f"must be a number, got {_kind(value)}")
        v = float(value)
        if not math.isfinite(v) or v < minimum or (strict and v <= minimum):
            sign = ">" if strict else ">="
            raise self.fail(key, f"must be a finite number {sign} {minimum:g}, got {value}")
        return v

    def integer(self, value: Any, key: str, lo: int, hi: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise self.fail(key, f"must be an integer {lo}..{hi}, got {_short(value)}")
        return value

    def text(self, value: Any, key: str, *, empty: bool = False) -> bytes:
        if not isinstance(value, str):
            raise self.fail(key, f"must be a string, got {_kind(value)}")
        try:
            data = unescape(value)
        except ValueError as exc:
            raise self.fail(key, str(exc)) from None
        if not data and not empty:
            raise self.fail(key, "must not be empty")
        return data

    def table(self, value: Any, key: str, required: set[str], optional: set[str]) -> dict:
        if not isinstance(value, dict):
            keys = ", ".join(sorted(required) + sorted(optional))
            raise self.fail(key, f"must be an inline table {{ }} of {keys}, got {_kind(value)}")
        self.known(value, key, required | optional)
        missing = sorted(required - set(value))
        if missing:
            raise self.fail(f"{key}.{missing[0]}", "missing")
        return value

    def path(self, value: Any, key: str) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(key, f"must be a file name, got {_kind(value)}")
        return str(self.base / value)

    def build(self, doc: dict[str, Any]) -> Scenario:
        top = {"name", "program", "timeout", "fail_debug", "world", "robot", "step"}
        self.known(doc, "", top)
        if "program" not in doc:
            raise self.fail("program", "missing (the .bs2 source or image to run)")
        program = self.path(doc["program"], "program")
        name = doc.get("name", Path(self.origin).stem)
        if not isinstance(name, str) or not name:
            raise self.fail("name", "must be a non-empty string")
        timeout = 5.0
        if "timeout" in doc:
            timeout = self.number(doc["timeout"], "timeout", strict=True)
        fails = doc.get("fail_debug", [])
        if isinstance(fails, str):
            fails = [fails]
        if not isinstance(fails, list):
            raise self.fail("fail_debug", f"must be a string or a list of strings, got "
                                          f"{_kind(fails)}")
        fail_debug = tuple(self.text(t, f"fail_debug[{i}]") for i, t in enumerate(fails))
        world = None
        if "world" in doc:
            w = doc["world"]
            if not isinstance(w, str) or not w:
                raise self.fail("world", "must be a world file or the name of a bundled world")
            world = w  # a file relative to the scenario, or a bundled name: load_scenario
        robot = doc.get("robot", "ideal")
        if "robot" in doc:
            if world is None:
                raise self.fail("robot", "only with world (the robot drives in it)")
            if not isinstance(robot, str) or not robot:
                raise self.fail("robot", 'must be "ideal", "noisy" or a calibration file')
            if robot not in ("ideal", "noisy"):
                robot = self.path(robot, "robot")
        raw_steps = doc.get("step")
        if "step" in doc and not isinstance(raw_steps, list):
            raise self.fail("step", f"must be [[step]] tables (an array), got {_kind(raw_steps)}")
        if not isinstance(raw_steps, list) or not raw_steps:
            raise self.fail("step", "missing: give at least one [[step]]")
        steps = tuple(
            self.step(s, i, timeout, world is not None) for i, s in enumerate(raw_steps, 1)
        )
        return Scenario(
            origin=self.origin,
            name=name,
            program=program,
            timeout=timeout,
            steps=steps,
            fail_debug=fail_debug,
            world=world,
            robot=robot,
            lines=dict(self.key_lines.lines),
        )

    def step(self, doc: Any, n: int, default_timeout: float, has_world: bool) -> Step:
        key = f"step[{n}]"
        if not isinstance(doc, dict):
            raise self.fail(key, f"must be a table, got {_kind(doc)}")
        self.known(doc, key, set(STEP_KINDS) | {"timeout"})
        kinds = [k for k in doc if k in STEP_KINDS]
        if len(kinds) != 1:
            got = ", ".join(kinds) if kinds else "none"
            raise self.fail(key, f"needs exactly one of {', '.join(STEP_KINDS)} (got {got})")
        kind = kinds[0]
        k = f"{key}.{kind}"
        timeout = default_timeout
        if "timeout" in doc:
            if not STEP_KINDS[kind]:
                raise self.fail(f"{key}.timeout", f"a {kind} step does not wait: no timeout")
            timeout = self.number(doc["timeout"], f"{key}.timeout", strict=True)
        v = doc[kind]
        value: Any
        if kind in ("wait_debug", "fail_debug", "send"):
            value = self.text(v, k)
        elif kind == "wait":
            value = self.number(v, k)
        elif kind == "set_pin":
            t = self.table(v, k, {"pin", "level"}, set())
            value = {
                "pin": self.integer(t["pin"], f"{k}.pin", 0, 15),
                "level": self.integer(t["level"], f"{k}.level", -1, 1),
            }
        elif kind == "expect_pin":
            t = self.table(v, k, {"pin", "level"}, set())
            value = {
                "pin": self.integer(t["pin"], f"{k}.pin", 0, 15),
                "level": self.integer(t["level"], f"{k}.level", 0, 1),
            }
        elif kind == "expect_pulse":
            t = self.table(v, k, {"pin"}, {"min_us", "max_us"})
            lo = self.number(t.get("min_us", 0.0), f"{k}.min_us")
            hi = self.number(t.get("max_us", 131070.0), f"{k}.max_us")
            if lo > hi:
                raise self.fail(f"{k}.max_us", f"must be >= min_us ({lo:g}), got {hi:g}")
            value = {"pin": self.integer(t["pin"], f"{k}.pin", 0, 15), "min_us": lo, "max_us": hi}
        else:  # expect_reached
            if not has_world:
                raise self.fail(k, "needs world = ... (a robot that can reach a target)")
            t = self.table(v, k, set(), {"within_cm"})
            within = None
            if "within_cm" in t:
                within = self.number(t["within_cm"], f"{k}.within_cm", strict=True)
            value = {"within_cm": within}
        return Step(n, kind, value, timeout, self.key_lines.of(key))


def _kind(value: Any) -> str:
    return {dict: "a table", list: "a list", str: "a string", bool: "a boolean"}.get(
        type(value), type(value).__name__
    )


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."
