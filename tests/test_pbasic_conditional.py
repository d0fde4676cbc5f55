"""Conditional compilation (tokens.md §7.3): the kept code compiles exactly like the same code
written without directives, and each misuse gives Parallax's error at the right element.

The golden corpus has no directive at all, so these cases stand in for held-out programs: the
reference for a kept section is the image of the plain program (directives emit nothing, the
sections not chosen are removed before any other pass).
"""

from __future__ import annotations

import pytest

from stampgen.pbasic import PBasicError, tokenize

HEAD = "' {$STAMP BS2}\n' {$PBASIC 2.5}\n"


def image(body: str) -> bytes:
    return tokenize(HEAD + body).eeprom


@pytest.mark.parametrize(
    ("directives", "plain"),
    [
        # nesting: the inner #IF is decided only inside the kept outer section
        ("#DEFINE A\n#IF A #THEN\n #IF B #THEN\n  HIGH 1\n #ELSE\n  HIGH 2\n #ENDIF\n"
         "#ELSE\n LOW 3\n#ENDIF\nEND\n", "HIGH 2\nEND\n"),
        # #SELECT: a list is OR-ed, a range is >= AND <=, a leading comparison replaces '='
        ("#DEFINE N = 5\n#SELECT N\n#CASE 1, 2\n HIGH 1\n#CASE 3 TO 6\n HIGH 2\n"
         "#CASE #ELSE\n HIGH 3\n#ENDSELECT\nEND\n", "HIGH 2\nEND\n"),
        ("#DEFINE N = 5\n#SELECT N\n#CASE < 3\n HIGH 1\n#CASE > 4\n HIGH 2\n#ENDSELECT\nEND\n",
         "HIGH 2\nEND\n"),
        ("#DEFINE N = 9\n#SELECT N\n#CASE 1 TO 2, 9\n HIGH 1\n#CASE 9\n HIGH 2\n#ENDSELECT\n",
         "HIGH 1\n"),  # only the first matching #CASE is kept
        ("#SELECT 9\n#CASE 1\n HIGH 1\n#ENDSELECT\nEND\n", "END\n"),  # no #CASE matches
        ("#SELECT $STAMP\n#CASE BS2SX, BS2P\n HIGH 2\n#CASE BS2, BS2E\n HIGH 1\n#ENDSELECT\n",
         "HIGH 1\n"),
        # #DEFINE and #ERROR inside a section that is dropped do nothing
        ("#IF 0 #THEN\n#DEFINE X = 3\n#ERROR \"never\"\n#ENDIF\n#IF X = 3 #THEN\nHIGH 1\n"
         "#ELSE\nLOW 1\n#ENDIF\n", "LOW 1\n"),
        # a #DEFINE'd value is a constant expression, strictly left to right: (2 + 3) * 4
        ("#DEFINE A = 2 + 3 * 4\n#IF A = 20 #THEN\nHIGH 1\n#ENDIF\n", "HIGH 1\n"),
        # NOT 1 = $FFFE is non-zero, so true (§2.4)
        ("#IF NOT 1 #THEN\nHIGH 1\n#ELSE\nLOW 1\n#ENDIF\n", "HIGH 1\n"),
        # directives on one line with code; a label kept by a section
        ("x VAR Byte\n#IF $STAMP = BS2 #THEN x = 1 #ELSE x = 2 #ENDIF\nEND\n",
         "x VAR Byte\nx = 1\nEND\n"),
        ("#IF 1 #THEN\nMain:\n#ENDIF\nGOTO Main\n", "Main:\nGOTO Main\n"),
        # declarations inside sections are declared only when kept
        ("#IF 0 #THEN\nx VAR Word\n#ELSE\nx VAR Byte\n#ENDIF\nx = 1\n", "x VAR Byte\nx = 1\n"),
        # comparisons give 65535 / 0 and combine bitwise
        ("#DEFINE N = 4\n#IF N > 3 AND N < 5 #THEN\nHIGH 1\n#ENDIF\n", "HIGH 1\n"),
        ("#IF $PBASIC = 250 OR 0 #THEN\nHIGH 1\n#ENDIF\n", "HIGH 1\n"),
    ],
)
def test_kept_code_compiles_like_plain_code(directives: str, plain: str) -> None:
    assert image(directives) == image(plain)


def _error(body: str) -> tuple[int, str]:
    """(code, highlighted text) of the error a 2.5 program gives."""
    source = HEAD + body
    with pytest.raises(PBasicError) as info:
        tokenize(source)
    err = info.value
    return err.code, source[err.start : err.start + err.length]


@pytest.mark.parametrize(
    ("body", "code", "marked"),
    [  # §7.1: missing closers mark the opening directive; others the element they are about
        ("#IF 1 #THEN\nHIGH 1\n", 191, "#IF"),
        ("#SELECT 1\n#CASE 1\nHIGH 1\n", 192, "#SELECT"),
        ("#ELSE\nHIGH 1\n", 193, "#ELSE"),
        ("#ENDIF\n", 194, "#ENDIF"),
        ("#CASE 1\n", 220, "#CASE"),
        ("#ENDSELECT\n", 221, "#ENDSELECT"),
        ("#IF 1 #THEN\n#CASE 1\n#ENDIF\n", 220, "#CASE"),  # no #SELECT open at all
        ("#SELECT 1\n#CASE 1\n#IF 1 #THEN\n#CASE 2\n", 222, "#CASE"),  # an #IF is innermost
        ("#IF 1 #THEN\n#SELECT 1\n#CASE 1\n#ELSE\n", 223, "#ELSE"),  # a #SELECT is innermost
        ("#IF 1 #THEN\n#ELSE\n#ELSE\n#ENDIF\n", 200, "#ELSE"),
        ("#IF 1\nHIGH 1\n#ENDIF\n", 190, "\n"),
        ("#SELECT 1\nHIGH 1\n", 219, "HIGH"),
        ("#SELECT 1\n#CASE ELSE\n#ENDSELECT\n", 224, "ELSE"),
        ("#IF SQR 4 #THEN\n#ENDIF\n", 189, "SQR"),
        ("#IF 4 // 2 #THEN\n#ENDIF\n", 189, "//"),
        ("#DEFINE 5\n", 196, "5"),
        ("x VAR Byte\n#DEFINE x\n", 123, "x"),  # declared further on: not a #DEFINE name
        ("x VAR Byte\n#IF x #THEN\n#ENDIF\n", 195, "x"),
        ('#ERROR 5 x\n', 130, "x"),
    ],
)
def test_directive_errors(body: str, code: int, marked: str) -> None:
    assert _error(body) == (code, marked)


def test_user_error_carries_its_text_and_spans_the_line() -> None:
    source = HEAD + 'HIGH 1\n#ERROR "Wrong ", "board"\n'
    with pytest.raises(PBasicError) as info:
        tokenize(source)
    err = info.value
    assert (err.code, err.message, err.line, err.column) == (199, "Wrong board", 4, 1)
    # from the '#' of #ERROR up to the line end that closes it: the closing quote included
    assert source[err.start : err.start + err.length] == '#ERROR "Wrong ", "board"'


def test_nesting_limits() -> None:
    # 16 nested #IFs are allowed, a 17th is error 197; #SELECT likewise, error 218
    deep = "#IF 1 #THEN\n" * 16 + "HIGH 1\n" + "#ENDIF\n" * 16
    assert image(deep) == image("HIGH 1\n")
    assert _error("#IF 1 #THEN\n" * 17)[0] == 197
    assert _error("#SELECT 1\n#CASE 1\n" * 17)[0] == 218


def test_directives_are_not_pbasic_20() -> None:
    with pytest.raises(PBasicError) as info:
        tokenize("' {$STAMP BS2}\n#DEFINE A\nEND\n")
    assert info.value.code == 103  # '#' is not a character of PBASIC 2.0 (§5)
