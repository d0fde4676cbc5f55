"""Editor directives in comments: ``' {$STAMP BS2}``, ``' {$PBASIC 2.5}``, ``' {$PORT COM1}``.

They are read in a first pass over the raw text (tokens.md §5.1), before the source is split into
elements, because the language version changes how the rest is lexed.
"""

from __future__ import annotations

from dataclasses import dataclass

from stampgen.pbasic.errors import PBasicError
from stampgen.pbasic.symbols import MODULES

SUPPORTED_MODULES = {"BS2"}


@dataclass(frozen=True)
class Directives:
    module: int  # 2 = BS2
    lang250: bool
    port: int | None  # the number of COMn, if given


def _is_line_end(ch: str) -> bool:
    o = ord(ch)
    return o < 32 and o != 9


def _word(source: str, i: int) -> tuple[str, int]:
    j = i
    while j < len(source) and (source[j].isalnum() or source[j] in "._"):
        j += 1
    return source[i:j], j


def _skip_blanks(source: str, i: int) -> int:
    while i < len(source) and source[i] in " \t":
        i += 1
    return i


def read_directives(source: str) -> Directives:
    """Find the $STAMP, $PBASIC and $PORT directives; error 156 if there is no $STAMP."""
    module: int | None = None
    lang250: bool | None = None
    port: int | None = None
    n = len(source)
    i = 0
    while i < n:
        ch = source[i]
        if ch == '"':  # a string: a quote inside it starts no comment
            i += 1
            while i < n and source[i] != '"' and not _is_line_end(source[i]):
                i += 1
            i += 1
            continue
        if ch != "'":
            i += 1
            continue
        end = i
        while end < n and not _is_line_end(source[end]):
            end += 1
        j = _skip_blanks(source, i + 1)
        if j < end and source[j] == "{":
            j = _skip_blanks(source, j + 1)
            if j < end and source[j] == "$":
                name, k = _word(source, j + 1)
                name = name.upper()
                k = _skip_blanks(source, k)
                arg, m = _word(source, k)
                close = _skip_blanks(source, m)
                if name == "STAMP":
                    if module is not None:
                        raise PBasicError(155, j, k - j)
                    upper = arg.upper()
                    if upper not in MODULES:
                        raise PBasicError(204, k, max(1, m - k))
                    if upper not in SUPPORTED_MODULES:
                        raise PBasicError(
                            0, k, m - k,
                            text=f"target module {upper} is not supported yet (only BS2)")
                    module = MODULES[upper]
                    if close >= end or source[close] != "}":
                        raise PBasicError(201, close, 1)
                elif name == "PBASIC":
                    if lang250 is not None:
                        raise PBasicError(155, j, k - j)
                    if arg in ("2.0", "2.00"):
                        lang250 = False
                    elif arg in ("2.5", "2.50"):
                        lang250 = True
                    else:
                        raise PBasicError(187, k, max(1, m - k))
                    if close >= end or source[close] != "}":
                        raise PBasicError(201, close, 1)
                elif name == "PORT":
                    if port is not None:
                        raise PBasicError(155, j, k - j)
                    upper = arg.upper()
                    if not (upper.startswith("COM") and upper[3:].isdigit()):
                        raise PBasicError(208, k, max(1, m - k))
                    port = int(upper[3:])
        i = end
    if module is None:
        raise PBasicError(156, 0, 0)
    return Directives(module=module, lang250=bool(lang250), port=port)
