#!/usr/bin/env python3
"""Differential fuzzing of stampgen's PBASIC tokenizer against Parallax's tokenizer 1.30.

The oracle is the npm package ``pbasic-tokenizer`` (an emscripten build of Parallax's tokenizer
1.30), driven by ``tools/pbasic_oracle.js`` in one long-lived node process. It is a developer
tool, not a CI dependency: the tests in ``tests/`` hold what it found as fixed corpus-style cases.

    python tools/difffuzz.py --check-corpus             # trust the oracle first: it must agree
    python tools/difffuzz.py --count 5000 --seed 1      # seeded programs, differences by class
    python tools/difffuzz.py --count 500 --save out/    # also write each difference as a case

The package is looked for in ``--oracle-dir`` (default ``$PBASIC_ORACLE_DIR`` or
``tools/.oracle``, gitignored) and installed there with ``npm install`` when it is missing.
Exit code: 0 when nothing differs, 1 when something does, 2 when the oracle cannot be run.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import random
import re
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

from stampgen.pbasic import PBasicError, tokenize  # noqa: E402

CORPUS = ROOT.parent / "shared" / "corpus"
ORACLE_JS = HERE / "pbasic_oracle.js"
PACKAGE = "pbasic-tokenizer"
TIMEOUT = 20.0  # seconds for one program in the oracle (a hang is reported as a difference)


# ---- the two tokenizers, one result shape ------------------------------------------------------
def line_col(source: str, start: int) -> tuple[int, int]:
    """1-based line and column of a 0-based offset, CR, LF and CRLF each ending one line."""
    head = source[:start].replace("\r\n", "\n").replace("\r", "\n")
    return head.count("\n") + 1, len(head) - (head.rfind("\n") + 1) + 1


def ours(source: str) -> dict:
    """stampgen's result for *source* in the corpus JSON shape (line/col left out)."""
    try:
        p = tokenize(source)
    except PBasicError as exc:
        return {"ok": False, "code": exc.code, "message": exc.message,
                "start": exc.start, "length": exc.length}
    except Exception as exc:  # a crash of ours is a difference too  # noqa: BLE001
        return {"ok": False, "code": -1, "message": f"crash: {exc!r}", "start": 0, "length": 0}
    return {"ok": True, "module": p.module, "language": p.language, "eeprom": p.eeprom.hex(),
            "flags": p.flags.hex(), "packets": len(p.packets),
            "packet_bytes": p.packet_bytes.hex(), "var_counts": list(p.var_counts),
            "debug": p.debug}


def from_oracle(raw: dict) -> dict:
    """The oracle's raw record in the corpus JSON shape."""
    if "crash" in raw:
        return {"ok": False, "code": -2, "message": raw["crash"], "start": 0, "length": 0}
    if raw["ok"]:
        return {k: raw[k] for k in ("module", "language", "eeprom", "flags", "packets",
                                    "packet_bytes", "var_counts", "debug")} | {"ok": True}
    m = re.match(r"(\d+)-(.*)\Z", raw["error"], re.S)
    code, message = (int(m.group(1)), m.group(2)) if m else (0, raw["error"])
    return {"ok": False, "code": code, "message": message, "start": raw["start"],
            "length": raw["length"]}


class Oracle:
    """One node process running Parallax's tokenizer 1.30; restarted after a hang or crash."""

    def __init__(self, package_dir: Path) -> None:
        self.package_dir = package_dir
        self.proc: subprocess.Popen[str] | None = None
        self.lines: queue.Queue[str] = queue.Queue()

    def _start(self) -> None:
        self.proc = subprocess.Popen(
            ["node", str(ORACLE_JS), str(self.package_dir)], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, text=True, encoding="utf-8", bufsize=1)
        self.lines = queue.Queue()
        out = self.proc.stdout
        threading.Thread(target=lambda: [self.lines.put(x) for x in out], daemon=True).start()

    def close(self) -> None:
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait()
            self.proc = None

    def run_fresh(self, source: str) -> dict:
        """The result in a new process. 1.30 keeps some tables from one compile to the next
        (error 124 reads DATA spans a former program may have left), so every difference is
        confirmed on a fresh tokenizer, as a single compile in the editor would give it."""
        self.close()
        return self.run(source)

    def run(self, source: str) -> dict:
        if self.proc is None or self.proc.poll() is not None:
            self._start()
        assert self.proc is not None and self.proc.stdin is not None
        self.proc.stdin.write(json.dumps(source) + "\n")
        self.proc.stdin.flush()
        try:
            line = self.lines.get(timeout=TIMEOUT)
        except queue.Empty:
            self.close()
            return {"crash": f"oracle timeout after {TIMEOUT:.0f} s"}
        raw = json.loads(line)
        if "crash" in raw:
            self.close()  # the emscripten heap may be left inconsistent
        return raw


def ensure_package(package_dir: Path) -> None:
    """Install the npm package into *package_dir* unless it is there already."""
    if (package_dir / "node_modules" / PACKAGE / "index.js").exists():
        return
    package_dir.mkdir(parents=True, exist_ok=True)
    print(f"installing {PACKAGE} into {package_dir}", file=sys.stderr)
    subprocess.run(["npm", "install", "--prefix", str(package_dir), "--no-save", PACKAGE],
                   check=True, stdout=subprocess.DEVNULL)


def differing(a: dict, b: dict) -> list[str]:
    """The fields in which two results differ."""
    return [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]


def classify(mine: dict, theirs: dict) -> str:
    """A short class for a difference: what each side did and which fields disagree."""
    def side(r: dict) -> str:
        return "ok" if r["ok"] else str(r["code"])
    fields = differing(mine, theirs)
    if mine.get("code") == 0 or theirs.get("module", 2) != 2:
        return "out of scope: a module other than the BS2"
    if theirs.get("code") == -2:
        return f"1.30 fails: {theirs['message']}"
    if mine["ok"] != theirs["ok"] or mine.get("code") != theirs.get("code"):
        return f"ours {side(mine)} / 1.30 {side(theirs)}"
    return f"{side(mine)}: {'+'.join(fields)}"


# ---- generators ------------------------------------------------------------------------------
EDGE = ["0", "1", "2", "15", "16", "31", "32", "33", "40", "63", "64", "127", "128", "255", "256",
        "257", "1000", "2047", "2048", "2049", "32767", "32768", "65534", "65535", "65536",
        "99999", "$FF", "$100", "$FFFF", "$10000", "%1", "%10000000", "%1111111111111111",
        "-1", "-32768", "-65535", "1234567890123456", "12345678901234567", "0000000000000001",
        "\"A\"", "\"\"", "\"AB\""]
BUILTIN_CONSTS = ["CR", "LF", "CLS", "HOME", "TAB", "BELL", "BKSP", "MSBFIRST", "LSBFIRST",
                  "MSBPRE", "LSBPOST", "CRSRXY", "CLRDN", "CLREOL", "$STAMP", "$PBASIC", "$PORT",
                  "BS2", "BS2E", "BS2SX", "BS2P", "BS2PE", "Dir0", "IN0", "INS", "W0", "B0"]
CC_OPS = ["+", "-", "*", "/", "//", "<<", ">>", "&", "|", "^", "=", "<>", "<", ">", "<=", ">=",
          "AND", "OR", "XOR", "*/", "**", "MIN", "MAX", "&/", "|/", "^/"]
CC_UNARY = ["-", "NOT ", "~", "ABS ", "SQR ", ""]
ODD_CHARS = list("*<>?|{}~!#$%&'()+-./:;=@[\\]^_`,\" \t") + ["\x7f", "\x80", "\xa0", "\xff",
                                                           "\x00", "\x01", "\x1b", "\r"]
TOKENS = ["DEBUG", "GOTO", "GOSUB", "RETURN", "IF", "THEN", "ELSE", "ENDIF", "FOR", "TO", "NEXT",
          "DO", "LOOP", "WHILE", "UNTIL", "SELECT", "CASE", "ENDSELECT", "DATA", "VAR", "CON",
          "PIN", "Word", "Byte", "Nib", "Bit", "HIGH", "LOW", "PAUSE", "END", "STOP", "DEC",
          "HEX", "STR", "?", ",", ":", "(", ")", "[", "]", "@", "=", "#IF", "#THEN", "#ELSE",
          "#ENDIF", "#DEFINE", "#ERROR", "#SELECT", "#CASE", "#ENDSELECT", "\\", "."] + EDGE
LEX = re.compile(r'"[^"\n]*"?|\$[0-9A-Fa-f]+|%[01]+|#?\w+|<>|<=|>=|<<|>>|\*/|\*\*|//|\S')

HEADER25 = "' {$STAMP BS2}\n' {$PBASIC 2.5}\n"


def corpus_sources() -> list[tuple[str, str]]:
    return [(p.stem, p.read_bytes().decode("latin-1")) for p in sorted(CORPUS.glob("*.bs2"))]


def cc_expr(rng: random.Random, names: list[str], depth: int = 0) -> str:
    """A conditional-compile expression: edge constants, #DEFINE'd names, every operator."""
    if depth > 2 or rng.random() < 0.35:
        pool = EDGE[:34] + BUILTIN_CONSTS[:17] + (names or ["X"])
        atom = rng.choice(pool)
        return rng.choice(CC_UNARY) + atom if rng.random() < 0.2 else atom
    left, right = cc_expr(rng, names, depth + 1), cc_expr(rng, names, depth + 1)
    text = f"{left} {rng.choice(CC_OPS)} {right}"
    return f"({text})" if rng.random() < 0.3 else text


def cc_error_args(rng: random.Random) -> str:
    parts = []
    for _ in range(rng.randint(1, 4)):
        r = rng.random()
        if r < 0.3:
            text = "".join(rng.choice("ab Z!9") for _ in range(rng.randint(0, 4)))
            parts.append(f'"{text}"')
        elif r < 0.6:
            parts.append(rng.choice(EDGE[:30]))
        else:
            parts.append(rng.choice(BUILTIN_CONSTS))
    return ", ".join(parts)


def directive_program(rng: random.Random) -> str:
    """A PBASIC 2.5 program made mostly of conditional-compile directives."""
    names: list[str] = []
    lines = [HEADER25.rstrip("\n")]
    depth: list[str] = []
    for _ in range(rng.randint(2, 14)):
        r = rng.random()
        if r < 0.22:
            name = rng.choice(["Flag", "Mode", "X", "Y", "Lvl"]) + str(rng.randint(0, 3))
            names.append(name)
            lines.append(f"#DEFINE {name}" + (f" = {cc_expr(rng, names)}" if rng.random() < 0.8
                                                else ""))
        elif r < 0.42:
            lines.append(f"#IF {cc_expr(rng, names)} #THEN")
            depth.append("#ENDIF")
        elif r < 0.5 and depth and depth[-1] == "#ENDIF":
            lines.append("#ELSE")
        elif r < 0.6:
            lines.append(f"#SELECT {cc_expr(rng, names, 2)}")
            for _ in range(rng.randint(1, 3)):
                v = rng.choice(EDGE[:30])
                lines.append(rng.choice([f"#CASE {v}", f"#CASE {v} TO {rng.choice(EDGE[:30])}",
                                         f"#CASE {v}, {rng.choice(EDGE[:30])}",
                                         f"#CASE < {v}"]))
                lines.append(f"  DEBUG {rng.choice(EDGE[:20])}")
            if rng.random() < 0.5:
                lines.append("#CASE #ELSE")
                lines.append("  DEBUG \"e\"")
            lines.append("#ENDSELECT")
        elif r < 0.68 and depth:
            lines.append(depth.pop())
        elif r < 0.76:
            lines.append(f"#ERROR {cc_error_args(rng)}")
        elif r < 0.86:
            lines.append(f"k{len(lines)} CON {cc_expr(rng, [], 1)}")
        else:
            lines.append(f"DEBUG DEC {cc_expr(rng, [], 1)}, CR")
    lines += list(reversed(depth))
    if rng.random() < 0.1:  # an unterminated or stray directive now and then
        lines.append(rng.choice(["#ENDIF", "#ELSE", "#IF 1 #THEN", "#ENDSELECT", "#CASE 1"]))
    lines += ["DEBUG \"end\"", "END"]
    return "\n".join(lines) + "\n"


def edge_program(rng: random.Random) -> str:
    """Declarations and DATA at the edges: CON arithmetic, DATA addresses, sizes, words."""
    lines = [HEADER25.rstrip("\n") if rng.random() < 0.7 else "' {$STAMP BS2}"]
    for i in range(rng.randint(1, 8)):
        r = rng.random()
        if r < 0.3:
            lines.append(f"c{i} CON {cc_expr(rng, [], 1)}")
        elif r < 0.6:
            addr = f"@{rng.choice(EDGE[:25])}, " if rng.random() < 0.5 else ""
            vals = ", ".join(rng.choice([rng.choice(EDGE[:30]), f"Word {rng.choice(EDGE[:30])}",
                                         f"({rng.choice(EDGE[:10])})", '"xy"'])
                             for _ in range(rng.randint(1, 4)))
            lines.append(f"{rng.choice(['', 'Tbl', 'Lo', 'Hi'])}{i} DATA {addr}{vals}")
        elif r < 0.8:
            lines.append(f"v{i} VAR {rng.choice(['Bit', 'Nib', 'Byte', 'Word'])}"
                         + (f"({rng.choice(EDGE[:14])})" if rng.random() < 0.3 else ""))
        else:
            lines.append(f"DEBUG DEC {cc_expr(rng, [], 1)}")
    lines.append(rng.choice(["END", "STOP", "DEBUG CR", "GOTO Main\nMain: END"]))
    return "\n".join(lines) + "\n"


def editor_directive_program(rng: random.Random) -> str:
    """Editor directives ({$STAMP}, {$PBASIC}, {$PORT}) with odd characters, spacing, order."""
    def noisy(word: str) -> str:
        if rng.random() < 0.4:
            k = rng.randint(0, len(word))
            word = word[:k] + rng.choice(ODD_CHARS) + word[k:]
        return word
    parts = [noisy(rng.choice(["{$STAMP BS2}", "{$STAMP BS2", "{$STAMP BS2*}", "{$STAMP bs2}",
                               "{$STAMP BS2, a.bs2}", "{$STAMP BS2e}", "{ $STAMP BS2 }",
                               "{$STAMP}", "{$STAMP \"BS2\"}"]))]
    if rng.random() < 0.7:
        parts.append(noisy(rng.choice(["{$PBASIC 2.5}", "{$PBASIC 2.0}", "{$PBASIC 2.6}",
                                       "{$PBASIC 25}", "{$PBASIC 2.5 }", "{$PBASIC}"])))
    if rng.random() < 0.4:
        parts.append(noisy(rng.choice(["{$PORT COM1}", "{$PORT COM99}", "{$PORT /dev/tty}",
                                       "{$PORT com2}", "{$PORT}"])))
    if rng.random() < 0.2:
        parts.append(parts[0])
    rng.shuffle(parts)
    body = rng.choice(["DEBUG \"x\"\nEND", "x VAR Byte\nx = 3\nDEBUG DEC x\nEND",
                       "' a comment {$odd}\nEND", "#IF 1 #THEN\nEND\n#ENDIF"])
    return "\n".join("' " + p for p in parts) + "\n" + body + "\n"


def mutate(rng: random.Random, source: str) -> str:
    """One to three token-level mutations of a corpus program."""
    lines = source.split("\n")
    for _ in range(rng.randint(1, 3)):
        i = rng.randrange(len(lines))
        toks = LEX.findall(lines[i])
        r = rng.random()
        if r < 0.25 and toks:
            nums = [k for k, t in enumerate(toks) if re.fullmatch(r"\d+|\$\w+|%[01]+", t)]
            if nums:
                toks[rng.choice(nums)] = rng.choice(EDGE)
        elif r < 0.4 and toks:
            del toks[rng.randrange(len(toks))]
        elif r < 0.55:
            toks.insert(rng.randint(0, len(toks)), rng.choice(TOKENS))
        elif r < 0.65 and len(toks) > 1:
            k = rng.randrange(len(toks) - 1)
            toks[k], toks[k + 1] = toks[k + 1], toks[k]
        elif r < 0.72:
            k = rng.randint(0, len(lines[i]))
            lines[i] = lines[i][:k] + rng.choice(ODD_CHARS) + lines[i][k:]
            continue
        elif r < 0.8:
            lines.insert(i, lines[i])
            continue
        elif r < 0.9 and "2.5" in source:
            j = rng.randint(i, min(len(lines), i + 5))
            guard = cc_expr(rng, [])
            block = lines[i:j]
            alt = ["#ELSE"] + block[::-1] if rng.random() < 0.4 else []
            lines[i:j] = [f"#IF {guard} #THEN"] + block + alt + ["#ENDIF"]
            continue
        else:
            lines.insert(i, edge_program(rng).split("\n")[rng.randint(1, 3)])
            continue
        lines[i] = " ".join(toks)
    return "\n".join(lines)


def _nest(rng: random.Random, depth: int) -> list[str]:
    """*depth* nested blocks of one kind, closed (or, now and then, not)."""
    kind = rng.choice(["IF", "FOR", "DO", "SELECT", "#IF", "#SELECT", "ELSEIF", "CASE",
                       "EXIT", "GOSUB"])
    if kind == "IF":
        body = [f"IF x = {k} THEN" for k in range(depth)] + ["x = 1"] + ["ENDIF"] * depth
    elif kind == "FOR":
        body = [f"FOR x{k % 4} = 1 TO 2" for k in range(depth)] + ["x = 1"] + ["NEXT"] * depth
    elif kind == "DO":
        body = ["DO"] * depth + ["EXIT"] + ["LOOP"] * depth
    elif kind == "SELECT":
        body = [f"SELECT x\nCASE {k}" for k in range(depth)] + ["x = 1"] + ["ENDSELECT"] * depth
    elif kind == "#IF":
        body = [f"#IF {k} #THEN" for k in range(1, depth + 1)] + ["x = 1"] + ["#ENDIF"] * depth
    elif kind == "#SELECT":
        body = [f"#SELECT {k}\n#CASE {k}" for k in range(depth)] + ["x = 1"]
        body += ["#ENDSELECT"] * depth
    elif kind == "ELSEIF":
        body = ["IF x = 0 THEN"] + [f"ELSEIF x = {k} THEN" for k in range(depth)]
        body += ["ELSE", "x = 1", "ENDIF"]
    elif kind == "CASE":
        body = ["SELECT x"] + [f"CASE {k}\nx = {k}" for k in range(depth)] + ["ENDSELECT"]
    elif kind == "EXIT":
        body = ["DO"] + ["IF x THEN EXIT"] * depth + ["LOOP"]
    else:
        body = [f"GOSUB S{k}" for k in range(depth)] + ["END"]
        body += [f"S{k}: RETURN" for k in range(depth)]
    if rng.random() < 0.15:
        del body[-1]
    return body


def _symbols_or_data(rng: random.Random) -> list[str]:
    """Many names (the 1024-entry symbol table) or much DATA (2 KB, overlaps, full)."""
    if rng.random() < 0.5:
        n = rng.choice([500, 620, 627, 628, 629, 640, 700])
        out = [f"c{k} CON {k}" for k in range(n)]
        return out + [f"L{k}:" for k in range(rng.randint(0, 8))]
    out = []
    for k in range(rng.randint(1, 40)):
        addr = f"@{rng.randint(0, 2047)}, " if rng.random() < 0.3 else ""
        count = rng.choice([1, 16, 50, 100, 255, 600])
        out.append(f"D{k} DATA {addr}{rng.choice(['', 'Word '])}{rng.randint(0, 300)}({count})")
    return out


def limits_program(rng: random.Random) -> str:
    """Programs at the tokenizer's limits: nesting, GOSUBs, names, digits, sizes, RAM, EEPROM."""
    lines = [HEADER25.rstrip("\n"), "x VAR Byte", "x0 VAR Nib", "x1 VAR Nib", "x2 VAR Nib",
             "x3 VAR Nib"]
    r = rng.random()
    if r < 0.35:
        lines += _nest(rng, rng.choice([1, 6, 15, 16, 17, 254, 255, 256]))
    elif r < 0.45:
        n = rng.choice([31, 32, 33])
        name = rng.choice("ABCxyz_") + "".join(rng.choice("abcXYZ019_") for _ in range(n - 1))
        lines += [f"{name} {rng.choice(['VAR Word', 'CON 5', 'DATA 1'])}", f"DEBUG DEC {name}"]
    elif r < 0.55:
        digits = "".join(rng.choice("0123456789") for _ in range(rng.choice([15, 16, 17])))
        prefix = rng.choice(["", "$", "%", ""])
        if prefix == "%":
            digits = digits.translate(str.maketrans("23456789", "01010101"))
        lines += [f"k CON {prefix}{digits}", "DEBUG DEC k"]
    elif r < 0.7:
        lines += [f"v{k} VAR {rng.choice(['Bit', 'Nib', 'Byte', 'Word'])}"
                  for k in range(rng.randint(20, 60))]
    elif r < 0.85:
        n = rng.choice([60, 120, 200, 240, 260])
        lines += [f'DEBUG "{"x" * rng.randint(1, 9)}", DEC x' for _ in range(n)]
        if rng.random() < 0.5:
            lines.insert(2, f"T DATA @{rng.choice([1000, 1500, 1800, 1900, 2000])}, 1, 2, 3")
    elif r < 0.9:
        lines += _symbols_or_data(rng)
    elif r < 0.95:
        depth = rng.choice([5, 7, 8, 9, 12, 20, 40])
        expr = "(" * depth + "x" + "".join(f" {rng.choice(CC_OPS[:11])} {k})" for k in range(depth))
        lines.append(rng.choice([f"x = {expr}", f"IF {expr} THEN Done", f"DEBUG DEC {expr}"]))
        lines.append("Done:")
    else:
        n = rng.choice([255, 256, 257, 300])
        lines.append(f'DEBUG "{"y" * n}"' if rng.random() < 0.5 else
                     "LOOKUP x, [" + ", ".join(str(k % 256) for k in range(n)) + "], x")
    lines.append("END")
    return "\n".join(lines) + "\n"


def big_program(rng: random.Random, corpus: list[tuple[str, str]]) -> str:
    """Near-full EEPROM: the body of a random valid corpus program repeated (its labels renamed
    in each copy) to 4-16 KB of source, with DATA now and then, so EEPROM full (127) and DATA
    clashes (124) meet every kind of statement."""
    source = rng.choice([src for name, src in corpus if name.startswith("rand_")])
    lines = source.split("\n")
    decls = [x for x in lines if x.startswith("'") or " VAR " in x or " CON " in x]
    body = [x for x in lines if x and x not in decls]
    labels = re.findall(r"^(\w+):", "\n".join(body), re.M)
    pattern = re.compile(r"\b(" + "|".join(labels) + r")\b") if labels else None
    out: list[str] = []
    size, copy = rng.randint(4000, 16000), 0
    while sum(len(x) for x in out) < size:
        copy += 1
        text = "\n".join(body)
        suffix = f"_{copy}"
        out.append(pattern.sub(lambda m, s=suffix: m.group(1) + s, text) if pattern else text)
    if rng.random() < 0.3:
        decls.append(f"T DATA @{rng.randint(1200, 2047)}, {rng.randint(0, 255)}")
    return "\n".join(decls + out) + "\n"


def scramble(rng: random.Random, source: str) -> str:
    """Character-level damage: odd bytes anywhere, other line ends, cut-off text, crossover."""
    r = rng.random()
    if r < 0.4:
        for _ in range(rng.randint(1, 3)):
            k = rng.randint(0, len(source))
            source = source[:k] + rng.choice(ODD_CHARS) + source[k:]
    elif r < 0.55:
        source = source.replace("\n", rng.choice(["\r\n", "\r", "\n\r", "\n\n"]))
    elif r < 0.7:
        source = source[: rng.randint(0, len(source))]
    else:
        lines = source.split("\n")
        k = rng.randrange(len(lines))
        lines[k] = lines[k].upper() if rng.random() < 0.5 else lines[k].lower()
        j = rng.randrange(len(lines))
        lines[k], lines[j] = lines[j], lines[k]
        source = "\n".join(lines)
    return source


GENERATORS: dict[str, Callable[[random.Random, list[tuple[str, str]]], str]] = {
    "limits": lambda rng, corpus: limits_program(rng),
    "big": big_program,
    "scramble": lambda rng, corpus: scramble(rng, rng.choice(corpus)[1]),
    "mutation": lambda rng, corpus: mutate(rng, rng.choice(corpus)[1]),
    "directives": lambda rng, corpus: directive_program(rng),
    "edge": lambda rng, corpus: edge_program(rng),
    "editor": lambda rng, corpus: editor_directive_program(rng),
}
WEIGHTS = {"mutation": 5, "directives": 3, "edge": 2, "editor": 1, "limits": 2, "scramble": 3,
           "big": 1}


# ---- the runs --------------------------------------------------------------------------------
def check_corpus(oracle: Oracle) -> int:
    """Run every golden corpus program through the oracle; it must give the recorded result."""
    bad = 0
    cases = sorted(CORPUS.glob("*.json"))
    for case in cases:
        want = json.loads(case.read_text())
        source = case.with_suffix(".bs2").read_bytes().decode("latin-1")
        got = from_oracle(oracle.run(source))
        want = {k: v for k, v in want.items() if k not in ("line", "col")}
        if got != want:
            bad += 1
            print(f"{case.stem}: oracle differs from the corpus in {differing(got, want)}")
    print(f"oracle vs golden corpus: {len(cases) - bad} of {len(cases)} identical")
    return bad


def case_json(source: str, result: dict, note: str) -> dict:
    """A corpus-style record of the oracle's result (line/col derived from its start)."""
    out = dict(result)
    if not out["ok"]:
        out["line"], out["col"] = line_col(source, out["start"])
    return out | {"origin": note}


def fuzz(oracle: Oracle, count: int, seed: int, save: Path | None, verbose: bool) -> int:
    rng = random.Random(seed)
    corpus = corpus_sources()
    kinds = [k for k, w in WEIGHTS.items() for _ in range(w)]
    per_class: Counter[str] = Counter()
    per_kind: Counter[str] = Counter()
    examples: dict[str, str] = {}
    t0 = time.monotonic()
    for n in range(count):
        kind = rng.choice(kinds)
        source = GENERATORS[kind](rng, corpus)
        per_kind[kind] += 1
        mine, theirs = ours(source), from_oracle(oracle.run(source))
        if mine != theirs:
            theirs = from_oracle(oracle.run_fresh(source))
        if mine == theirs:
            continue
        cls = classify(mine, theirs)
        per_class[cls] += 1
        if cls not in examples or len(source) < len(examples[cls]):
            examples[cls] = source
        if verbose:
            print(f"#{n} [{kind}] {cls}\n{source}\n  ours: {_brief(mine)}\n"
                  f"  1.30: {_brief(theirs)}")
        if save is not None:
            save.mkdir(parents=True, exist_ok=True)
            name = f"fuzz_{seed}_{n}"
            (save / f"{name}.bs2").write_bytes(source.encode("latin-1"))
            note = f"{PACKAGE} (tokenizer 1.30), tools/difffuzz.py --seed {seed} program {n}"
            (save / f"{name}.json").write_text(json.dumps(case_json(source, theirs, note)) + "\n")
    dt = time.monotonic() - t0
    total = sum(per_class.values())
    print(f"programs tried: {count} ({dict(per_kind)}) in {dt:.0f} s; "
          f"differences: {total}")
    for cls, k in per_class.most_common():
        print(f"  {k:6d}  {cls}\n          e.g. {examples[cls]!r}"[:400])
    return total


def record(oracle: Oracle, paths: list[Path], note: str) -> int:
    """Write the oracle's result for each source as a corpus-style NAME.json; report ours."""
    differ = 0
    for path in paths:
        source = path.read_bytes().decode("latin-1")
        theirs = from_oracle(oracle.run_fresh(source))
        text = f"{PACKAGE} {package_version(oracle.package_dir)} (tokenizer 1.30)"
        out = case_json(source, theirs, f"{text}; {note}" if note else text)
        path.with_suffix(".json").write_text(json.dumps(out, indent=1) + "\n")
        same = ours(source) == theirs
        differ += not same
        print(f"{path.name}: 1.30 {_brief(theirs)}; ours {'same' if same else 'DIFFERENT'}")
    return int(differ > 0)


def package_version(package_dir: Path) -> str:
    meta = package_dir / "node_modules" / PACKAGE / "package.json"
    return str(json.loads(meta.read_text())["version"])


def _brief(r: dict) -> str:
    if r["ok"]:
        return f"ok, {r['packets']} packets"
    return f"{r['code']} {r['message']!r} at {r['start']}+{r['length']}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--oracle-dir", type=Path, default=Path(
        os.environ.get("PBASIC_ORACLE_DIR", HERE / ".oracle")))
    ap.add_argument("--check-corpus", action="store_true", help="compare the oracle to the corpus")
    ap.add_argument("--count", type=int, default=1000, help="programs to generate")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--save", type=Path, help="write each difference as NAME.bs2 + NAME.json")
    ap.add_argument("--source", type=Path, help="compare one file and print both results")
    ap.add_argument("--record", type=Path, nargs="+", metavar="NAME.bs2",
                    help="write NAME.json beside each source: the oracle's result, corpus style")
    ap.add_argument("--note", default="", help="with --record: where the source came from")
    ap.add_argument("-v", "--verbose", action="store_true", help="print every difference")
    args = ap.parse_args(argv)
    try:
        ensure_package(args.oracle_dir)
    except (OSError, subprocess.CalledProcessError) as exc:
        print(f"difffuzz: error: cannot install {PACKAGE}: {exc}", file=sys.stderr)
        return 2
    oracle = Oracle(args.oracle_dir)
    try:
        if args.source is not None:
            source = args.source.read_bytes().decode("latin-1")
            mine, theirs = ours(source), from_oracle(oracle.run_fresh(source))
            print(f"ours: {_brief(mine)}\n1.30: {_brief(theirs)}")
            print(f"differ: {differing(mine, theirs)}")
            return int(mine != theirs)
        if args.record:
            return record(oracle, args.record, args.note)
        if args.check_corpus:
            return int(check_corpus(oracle) > 0)
        return int(fuzz(oracle, args.count, args.seed, args.save, args.verbose) > 0)
    finally:
        oracle.close()


if __name__ == "__main__":
    sys.exit(main())
