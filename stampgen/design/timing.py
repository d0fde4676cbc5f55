"""Eq. (3), the servo loop period, and a per-statement execution-time model for T_exe.

Eq. (3): temp = l_r + l_l + T_exe + T, the time of one pass of the servo loop: both PULSOUT
widths, the time the interpreter spends on every other statement (T_exe) and the PAUSE T.
With 1.3 ms + 1.7 ms pulses, RBB's 1.6 ms overhead and PAUSE 20 it is 24.6 ms, i.e. 40.65 pulses
per second, and 51 cm at 23 cm/s takes 51 / 23 / 0.0246 = 90 pulses (RBB p.83, p.135-136).

T_exe is estimated from the program text with a token-length model (spec/semantics.md 6.2:
the BS2 fetches its program serially from the EEPROM, so a statement costs a fixed part plus
a part per expression element), fitted so that every published BS2 figure comes out: HIGH/LOW
0.14 ms, PULSOUT 0.3 ms + its width, READ 0.55 ms, PAUSE 0.42 ms + its duration, and RBB's
1.6 ms overhead of the FOR/PULSOUT/PULSOUT/PAUSE/NEXT loop; DEBUG adds 1.04 ms per byte at 9600
8N1. What no source gives is marked [estimate] below. A figure measured in the virtual BS2 (or
on a robot, with the straight-run utility) replaces the estimate through the calibration
file's `[timing] t_exe_ms`.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass

#: PULSOUT and PULSIN unit on the BS2, in ms
PULSE_UNIT_MS = 0.002
#: one byte at 9600 baud, 8N1 = 10 bits
DEBUG_BYTE_MS = 10 / 9600 * 1000

# Cost of one statement = base (ms) + ELEMENT_MS per expression element it reads (operands
# and operators of all its arguments; for an assignment the target's write counts, the `=`
# does not). Bases and ELEMENT_MS are fitted so that the published figures come out exactly:
# HIGH 1 = 0.10 + 1 element = 0.14 ms (EME); PULSOUT 13, 850 = 0.22 + 2 = 0.30 ms (RBB: a
# second PULSOUT adds 0.3 ms); READ 0, x = 0.47 + 2 = 0.55 ms (Tracy Allen); PAUSE 20 =
# 0.38 + 1 = 0.42 ms ("almost 1 ms" with the next fetch, M18); NEXT with constant bounds
# 0.58 ms, so FOR / 2 PULSOUT / PAUSE 20 / NEXT overhead = 0.3 + 0.3 + 0.42 + 0.58 = 1.6 ms
# (RBB's 24.6 ms loop). The same structure and numbers as the virtual BS2's cost model
# (stampgen/vm/timing.py), so the firmware's assumed period matches what the VM runs.
_COSTS: dict[str, tuple[float, int]] = {  # keyword -> (base ms, elements not counted)
    "PULSOUT": (0.22, 0),
    "PAUSE": (0.38, 0),
    "NEXT": (0.58, 0),  # re-reads counter, start, end, step: included in the base
    "GOTO": (0.32, 1),  # EME measured 0.29 ms; the label is not an element
    "LOOP": (0.32, 0),  # the jump that closes DO...LOOP
    "HIGH": (0.10, 0), "LOW": (0.10, 0), "TOGGLE": (0.10, 0),
    "INPUT": (0.10, 0), "OUTPUT": (0.10, 0), "REVERSE": (0.10, 0),
    "READ": (0.47, 0),
    "WRITE": (5.92, 0),  # about 6 ms, EEPROM dependent (F-172513)
    "FREQOUT": (0.26, 0),  # + its duration [estimate]
    "DEBUG": (0.20, 0),  # + 1.04 ms per byte; items below [estimate]
    "LET": (0.10, 1),  # `x = 5`: 0.10 + 2 elements = 0.18 ms [estimate]
    "IF": (0.25, 0),  # a conditional jump [estimate]
    "ELSE": (0.32, 0),  # the jump over the other branches, a GOTO
    "FOR": (0.30, 0),
    "GOSUB": (0.36, 1), "RETURN": (0.30, 0),
    "END": (0.10, 0), "STOP": (0.10, 0),
}
ELEMENT_MS = 0.04  # each expression element read from the EEPROM [estimate, fitted above]
SINGLE_LINE_IF_MS = 0.10  # `IF c THEN statement`: the extra skip [estimate, as in the VM]

_TOKEN = re.compile(
    r'"[^"]*"|\$[0-9A-Fa-f]+|%[01]+|\d+|[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z0-9_]+)*'
    r"|\*/|\*\*|//|<<|>>|<=|>=|<>|=<|=>|><|[-+*/&|^~=<>(),:?\\]"
)
_NOT_ELEMENTS = {"(", ")", ",", "THEN", "ELSE", "TO", "STEP", "WORD", "\\", ":"}
_FORMAT = re.compile(r"^(S?DEC|I?S?HEX|I?S?BIN)(\d*)$")
_FORMAT_WIDTH = {"DEC": 5, "SDEC": 6, "HEX": 4, "SHEX": 5, "IHEX": 5, "ISHEX": 6,
                 "BIN": 16, "SBIN": 17, "IBIN": 17, "ISBIN": 18}


def loop_period_ms(pulse_left: float, pulse_right: float, t_exe_ms: float,
                   pause_ms: float) -> float:
    """Eq. (3): temp = l_r + l_l + T_exe + T, pulses in PULSOUT units (2 us), times in ms."""
    return (pulse_left + pulse_right) * PULSE_UNIT_MS + t_exe_ms + pause_ms


def pulses_per_second(period_ms: float) -> float:
    return 1000.0 / period_ms


def pulses_for_distance(distance_cm: float, speed_cm_s: float, period_ms: float) -> int:
    """RBB/eq. (3): pulses = distance / speed / temp, rounded to the nearest whole loop."""
    if speed_cm_s <= 0 or period_ms <= 0:
        raise ValueError("speed and period must be positive")
    return int(round(distance_cm / speed_cm_s / (period_ms / 1000.0)))


def pulses_for_angle(angle_rad: float, turn_rate_rad_s: float, period_ms: float) -> int:
    """Loops of an in-place turn through `angle_rad` at `turn_rate_rad_s`."""
    if turn_rate_rad_s <= 0 or period_ms <= 0:
        raise ValueError("turn rate and period must be positive")
    return int(round(abs(angle_rad) / turn_rate_rad_s / (period_ms / 1000.0)))


# ---- statement timing model ------------------------------------------------------------------

@dataclass(frozen=True)
class PathTime:
    """Time of one path through a piece of program (ms), split the way eq. (3) needs it."""

    exe_ms: float = 0.0  #: T_exe: everything except pulse widths and pause durations
    pause_ms: float = 0.0  #: T: PAUSE durations (FREQOUT durations count as T_exe)
    pulses: int = 0  #: number of PULSOUTs on the path
    debug_bytes: int = 0  #: bytes sent by DEBUG on the path

    def __add__(self, other: PathTime) -> PathTime:
        return PathTime(self.exe_ms + other.exe_ms, self.pause_ms + other.pause_ms,
                        self.pulses + other.pulses, self.debug_bytes + other.debug_bytes)

    @property
    def total_ms(self) -> float:
        return self.exe_ms + self.pause_ms


Outcomes = dict[bool, PathTime]  # slowest path without DEBUG (False) and with DEBUG (True)


def _strip_comment(line: str) -> str:
    out, in_str = [], False
    for ch in line:
        if ch == '"':
            in_str = not in_str
        elif ch == "'" and not in_str:
            break
        out.append(ch)
    return "".join(out).strip()


def _split_statements(line: str) -> list[str]:
    parts, cur, in_str = [], [], False
    for ch in line:
        if ch == '"':
            in_str = not in_str
        if ch == ":" and not in_str:
            parts.append("".join(cur).strip())
            cur = []
        else:
            cur.append(ch)
    parts.append("".join(cur).strip())
    return [p for p in parts if p]


def _tokens(text: str) -> list[str]:
    return _TOKEN.findall(text)


def _elements(tokens: list[str]) -> int:
    return sum(1 for t in tokens if t.upper() not in _NOT_ELEMENTS)


def _debug_bytes(items_text: str) -> tuple[int, int]:
    """(bytes sent, items) of a DEBUG argument list, counting variable-width numbers at most."""
    items = _split_top_level(items_text)
    total = 0
    for item in items:
        toks = _tokens(item)
        if not toks:
            continue
        first = toks[0]
        if first.startswith('"'):
            total += len(first) - 2
            continue
        m = _FORMAT.match(first.upper())
        if m:
            kind, digits = m.group(1), m.group(2)
            if digits:  # fixed width, plus the sign and the $ / % prefix
                width = int(digits) + ("S" in kind) + kind.startswith("I")
            else:
                width = _FORMAT_WIDTH[kind]
            total += width
        else:
            total += 1  # a value sent as one byte (CR, 65, ...)
    return total, len(items)


def _split_top_level(text: str) -> list[str]:
    parts, cur, depth, in_str = [], [], 0, False
    for ch in text:
        if ch == '"':
            in_str = not in_str
        elif not in_str and ch == "(":
            depth += 1
        elif not in_str and ch == ")":
            depth -= 1
        if ch == "," and depth == 0 and not in_str:
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    parts.append("".join(cur))
    return [p.strip() for p in parts if p.strip()]


def statement_time(stmt: str) -> PathTime:
    """Cost of one simple statement (no IF blocks) under the model above."""
    toks = _tokens(stmt)
    if not toks:
        return PathTime()
    word = toks[0].upper()
    if word == "DEBUG":
        nbytes, _ = _debug_bytes(stmt[len("DEBUG"):])
        return PathTime(exe_ms=_COSTS["DEBUG"][0] + _elements(toks[1:]) * ELEMENT_MS
                        + nbytes * DEBUG_BYTE_MS, debug_bytes=nbytes)
    kind = word if word in _COSTS else "LET"
    if kind == "DO":
        return PathTime()
    base, included = _COSTS[kind]
    args = toks[1:] if kind != "LET" else toks
    extra = max(0, _elements(args) - included) * ELEMENT_MS
    t = PathTime(exe_ms=base + extra)
    if kind == "READ" and any(a.upper() == "WORD" for a in args):
        # a Word is two byte reads, the second at address + 1 (two more elements)
        t = PathTime(exe_ms=2 * (base + extra) + 2 * ELEMENT_MS)
    nums = [a for a in _split_top_level(stmt[len(toks[0]):])] if kind != "LET" else []
    if kind == "PAUSE" and nums and nums[0].isdigit():
        t = t + PathTime(pause_ms=float(nums[0]))
    elif kind == "PULSOUT":
        t = t + PathTime(pulses=1)
    elif kind == "FREQOUT" and len(nums) >= 2 and nums[1].isdigit():
        t = t + PathTime(exe_ms=float(nums[1]))
    return t


def _condition_time(cond: str) -> PathTime:
    """An IF or ELSEIF test: the jump plus the condition's elements."""
    return PathTime(exe_ms=_COSTS["IF"][0] + _elements(_tokens(cond)) * ELEMENT_MS)


def _seq(a: Outcomes, b: Outcomes) -> Outcomes:
    out: Outcomes = {}
    for ka, ta in a.items():
        for kb, tb in b.items():
            k = ka or kb
            t = ta + tb
            if k not in out or t.total_ms > out[k].total_ms:
                out[k] = t
    return out


def _union(a: Outcomes, b: Outcomes) -> Outcomes:
    out = dict(a)
    for k, t in b.items():
        if k not in out or t.total_ms > out[k].total_ms:
            out[k] = t
    return out


def _single(t: PathTime) -> Outcomes:
    return {t.debug_bytes > 0: t}


def _block(lines: Iterator[str], stop: tuple[str, ...],
           subs: dict[str, str]) -> tuple[Outcomes, str]:
    """Time the statements up to one of the `stop` keywords; returns it (or '' at the end)."""
    acc: Outcomes = {False: PathTime()}
    for line in lines:
        for stmt in _split_statements(line):
            head = stmt.split()[0].upper()
            if head in stop or (head == "ELSEIF" and "ELSEIF" in stop):
                return acc, stmt
            if re.fullmatch(r"[A-Za-z_]\w*:", stmt):
                continue  # a label
            if head == "IF":
                acc = _seq(acc, _if(stmt, lines, subs))
            elif head in ("DO", "FOR"):
                raise ValueError("the timing model does not handle loops inside the timed loop")
            elif head == "GOSUB":
                target = stmt.split()[1].upper()
                if target not in subs:
                    raise ValueError(f"GOSUB {target}: no such subroutine to time")
                acc = _seq(acc, _single(statement_time(stmt)))
                acc = _seq(acc, time_statements(subs[target], subs))
                acc = _seq(acc, _single(statement_time("RETURN")))
            else:
                acc = _seq(acc, _single(statement_time(stmt)))
    return acc, ""


def _if(stmt: str, lines: Iterator[str], subs: dict[str, str]) -> Outcomes:
    m = re.match(r"(?i)IF\s+(.*?)\s+THEN\b\s*(.*)$", stmt)
    if not m:
        raise ValueError(f"cannot time {stmt!r}")
    cond, rest = m.group(1), m.group(2)
    test = _condition_time(cond)
    if re.fullmatch(r"[A-Za-z_]\w*", rest):  # IF cond THEN label: just the jump
        return _single(test)
    if rest:  # single-line IF: THEN part [ELSE part]; its skip costs a little more
        test = test + PathTime(exe_ms=SINGLE_LINE_IF_MS)
        parts = re.split(r"(?i)\bELSE\b", rest, maxsplit=1)
        then_text, else_text = parts[0], (parts[1] if len(parts) > 1 else "")
        then_t: Outcomes = {False: PathTime()}
        for s in _split_statements(then_text):
            then_t = _seq(then_t, _single(statement_time(s)))
        else_t: Outcomes = {False: PathTime()}
        for s in _split_statements(else_text):
            else_t = _seq(else_t, _single(statement_time(s)))
        if else_text.strip():
            then_t = _seq(then_t, _single(PathTime(exe_ms=_COSTS["ELSE"][0])))
        return _seq(_single(test), _union(then_t, else_t))
    branches: Outcomes | None = None
    has_else = False
    while True:
        body, ended = _block(lines, ("ELSE", "ELSEIF", "ENDIF"), subs)
        if not ended:
            raise ValueError("IF without ENDIF in the timed loop")
        head = ended.split()[0].upper()
        if head != "ENDIF":  # leaving this branch jumps over the rest
            body = _seq(body, _single(PathTime(exe_ms=_COSTS["ELSE"][0])))
        branches = body if branches is None else _union(branches, body)
        if head == "ELSEIF":
            branches = _seq(branches, _single(_condition_time(ended[6:].rsplit("THEN", 1)[0])))
        if head == "ELSE":
            has_else = True
        if head == "ENDIF":
            break
    assert branches is not None
    if not has_else:
        branches = _union(branches, {False: PathTime()})
    return _seq(_single(test), branches)


def time_statements(source: str, subs: dict[str, str] | None = None) -> Outcomes:
    """Slowest path through a straight piece of PBASIC (IF blocks allowed, no loops).

    Returns {False: slowest path without DEBUG, True: slowest path with DEBUG (if any)}.
    A `GOSUB label` costs its own time plus that of the subroutine in `subs` (label -> body).
    """
    lines = iter(_strip_comment(raw) for raw in source.splitlines())
    out, _ = _block(lines, (), subs or {})
    return out


def main_loop_body(source: str, label: str | None = "Main") -> str:
    """The body of the first DO...LOOP or FOR...NEXT after `label:` (the servo loop).

    With `label=None` the program's first loop. The closing LOOP / NEXT is kept (it costs
    time every pass); the opening line is not (a plain DO compiles to nothing, a FOR runs once).
    """
    lines = source.splitlines()
    start = -1
    if label is not None:
        try:
            start = next(i for i, raw in enumerate(lines) if _strip_comment(raw) == f"{label}:")
        except StopIteration:
            raise ValueError(f"no {label}: label in the program") from None
    depth, body = 0, []
    for raw in lines[start + 1:]:
        text = _strip_comment(raw)
        head = text.split()[0].upper() if text else ""
        if head in ("DO", "FOR"):
            depth += 1
            if depth == 1:
                continue
        elif head in ("LOOP", "NEXT"):
            depth -= 1
            if depth == 0:
                body.append(head)
                return "\n".join(body)
        if depth:
            body.append(raw)
    raise ValueError(f"no DO...LOOP or FOR...NEXT after {label}:")


def subroutines(source: str) -> dict[str, str]:
    """Label -> the statements from `label:` to its RETURN, for timing GOSUBs."""
    subs: dict[str, str] = {}
    current: str | None = None
    body: list[str] = []
    for raw in source.splitlines():
        text = _strip_comment(raw)
        m = re.fullmatch(r"([A-Za-z_]\w*):", text)
        if m:
            current, body = m.group(1).upper(), []
            continue
        if current is None:
            continue
        if text.upper() == "RETURN":
            subs[current] = "\n".join(body)
            current = None
        else:
            body.append(raw)
    return subs


def loop_timing(source: str, label: str | None = "Main") -> Outcomes:
    """Slowest pass through the program's servo loop, with and without DEBUG output."""
    return time_statements(main_loop_body(source, label), subroutines(source))


def _slowest(outcomes: Outcomes) -> PathTime:
    return max(outcomes.values(), key=lambda t: t.total_ms)


def loop_passes(source: str, label: str | None = "Main") -> list[PathTime]:
    """Time of each kind of pass through a servo loop built as one IF/ELSEIF chain.

    A loop `DO <pre> IF c0 THEN <b0> ELSEIF c1 THEN <b1> ... ENDIF <post> LOOP` does one
    branch per pass; each pass costs pre + the tests up to its branch + the branch (+ the jump
    over the rest) + post. A loop without such a chain is one kind of pass (its slowest path).
    """
    body = main_loop_body(source, label).splitlines()
    subs = subroutines(source)
    texts = [_strip_comment(raw) for raw in body]
    start = next((i for i, t in enumerate(texts)
                  if re.fullmatch(r"(?i)IF\s+.+\s+THEN", t)), None)
    if start is None:
        return [_slowest(time_statements("\n".join(body), subs))]
    depth = 0
    branches: list[tuple[str, list[str]]] = []  # (condition or "", lines)
    end = None
    for i in range(start, len(texts)):
        t = texts[i]
        head = t.split()[0].upper() if t else ""
        multi_if = head == "IF" and re.fullmatch(r"(?i)IF\s+.+\s+THEN", t) is not None
        if multi_if:
            depth += 1
            if depth == 1:
                branches.append((t[2:].rsplit("THEN", 1)[0].strip(), []))
                continue
        elif head == "ENDIF":
            depth -= 1
            if depth == 0:
                end = i
                break
        elif depth == 1 and head == "ELSEIF":
            branches.append((t[6:].rsplit("THEN", 1)[0].strip(), []))
            continue
        elif depth == 1 and head == "ELSE":
            branches.append(("", []))
            continue
        branches[-1][1].append(body[i])
    if end is None:
        raise ValueError("IF without ENDIF in the servo loop")
    pre = _slowest(time_statements("\n".join(body[:start]), subs))
    post = _slowest(time_statements("\n".join(body[end + 1:]), subs))
    passes: list[PathTime] = []
    tests = PathTime()
    for k, (cond, lines) in enumerate(branches):
        if cond:
            tests = tests + _condition_time(cond)
        branch = _slowest(time_statements("\n".join(lines), subs))
        jump = PathTime(exe_ms=_COSTS["ELSE"][0]) if k < len(branches) - 1 else PathTime()
        passes.append(pre + tests + branch + jump + post)
    return passes


def branch_times(source: str, header: str) -> list[PathTime]:
    """Slowest path through each branch of the IF block whose line reads `header`.

    Used to pad a short branch with a PAUSE so that every path through a pass takes the same
    time (dead reckoning assumes a fixed pass period).
    """
    lines = source.splitlines()
    texts = [_strip_comment(raw) for raw in lines]
    try:
        start = texts.index(header)
    except ValueError:
        raise ValueError(f"no line {header!r} in the program") from None
    subs = subroutines(source)
    depth, branches = 0, [[]]  # type: tuple[int, list[list[str]]]
    for i in range(start, len(texts)):
        t = texts[i]
        head = t.split()[0].upper() if t else ""
        if head == "IF" and re.fullmatch(r"(?i)IF\s+.+\s+THEN", t):
            depth += 1
            if depth == 1:
                continue
        elif head == "ENDIF":
            depth -= 1
            if depth == 0:
                return [_slowest(time_statements("\n".join(b), subs)) for b in branches]
        elif depth == 1 and head in ("ELSE", "ELSEIF"):
            branches.append([])
            continue
        branches[-1].append(lines[i])
    raise ValueError(f"{header!r}: IF without ENDIF")
