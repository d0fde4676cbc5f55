"""Pure run-time helpers of the virtual BS2: operators, number formatting, RANDOM.

All arithmetic is unsigned 16-bit (semantics.md §3). The choices made where no source fixes the
result are listed in the package docstring (`stampgen.vm`) and tested in tests/test_vm_unknowns.py.
"""

from __future__ import annotations

import math

MASK = 0xFFFF

#: SIN of a binary-radian angle 0..255 as a 16-bit two's-complement word: round(127·sin(2πa/256)).
#: Matches the documented points SIN 0 = 0, 32 = 90, 64 = 127, 128 = 0, 192 = -127 (M18 p.238).
SIN_TABLE: tuple[int, ...] = tuple(
    round(127 * math.sin(2 * math.pi * a / 256)) & MASK for a in range(256)
)
#: COS a = SIN (a + 64)
COS_TABLE: tuple[int, ...] = tuple(SIN_TABLE[(a + 64) & 255] for a in range(256))


def signed(v: int) -> int:
    """A 16-bit word read as two's complement."""
    return v - 0x10000 if v & 0x8000 else v


def op_abs(v: int) -> int:
    """ABS of a two's-complement word; ABS $8000 stays $8000 (no positive counterpart)."""
    return (-v) & MASK if v & 0x8000 else v


def op_div(a: int, b: int) -> int:
    """a / b; by zero gives $FFFF (what a shift-and-subtract divider produces)."""
    return a // b if b else MASK


def op_mod(a: int, b: int) -> int:
    """a // b (remainder); by zero gives a (the shift-and-subtract divider's remainder)."""
    return a % b if b else a


def op_dig(a: int, b: int) -> int:
    """b-th decimal digit of a (0 = ones); digits past the 5th are 0."""
    return (a // 10**b) % 10 if b < 6 else 0


def op_shl(a: int, b: int) -> int:
    """a << b with zeros shifted in; by 16 or more the result is 0."""
    return (a << b) & MASK if b < 16 else 0


def op_shr(a: int, b: int) -> int:
    """a >> b (logical); by 16 or more the result is 0."""
    return a >> b if b < 16 else 0


def op_rev(a: int, b: int) -> int:
    """The low b bits of a in reverse order; REV 0 = 0, counts above 16 shift further (masked)."""
    if b >= 32:
        return 0
    out = 0
    for _ in range(b):
        out = (out << 1) | (a & 1)
        a >>= 1
    return out & MASK


def op_hyp(a: int, b: int) -> int:
    """a HYP b: √(a² + b²) of the vector (a, b), both read as two's complement, truncated."""
    x, y = signed(a), signed(b)
    return min(math.isqrt(x * x + y * y), MASK)


def op_atn(a: int, b: int) -> int:
    """a ATN b: angle of the vector (x = a, y = b) in brads 0..255 (two's-complement args)."""
    x, y = signed(a), signed(b)
    if x == 0 and y == 0:
        return 0
    return round(math.atan2(y, x) * 128 / math.pi) & 255


def random_next(v: int) -> int:
    """RANDOM: 16 steps of a 16-bit XNOR Fibonacci LFSR (taps 16, 14, 13, 11).

    XNOR feedback makes 0 an ordinary state (M18 p.296 seeds with 0) and $FFFF the only fixed
    point; the other 65535 values form one cycle ("a sequence of 65535 essentially random numbers",
    M22 p.359). Sixteen steps per call give 16 fresh bits instead of a shifted copy of the seed.
    """
    for _ in range(16):
        bit = ((v >> 15) ^ (v >> 13) ^ (v >> 12) ^ (v >> 10) ^ 1) & 1
        v = ((v << 1) | bit) & MASK
    return v


# ---- DEBUG / SEROUT number formatting (tokens.md §4.2 formatter word) -------------------------

_DIGITS = "0123456789ABCDEF"


def format_number(fmt: int, value: int) -> bytes:
    """Bytes a DEC/SDEC/HEX/IHEX/BIN... formatter sends for a 16-bit value.

    fmt = 0x100 | fixed<<9 | signed<<10 | indicated<<11 | (16-digits)<<4 | (16-base).
    Without a digit count no leading zeros are sent; with one, exactly that many digits (padded with
    0s, excess leading digits dropped: DEC4 56422 -> 6422). Signed forms put '-' before the '$'/'%'
    prefix; a non-negative value gets no sign and no space. Base 1 (low nibble 15) is a
    ValueError: its digit loop would never end.
    """
    base = 16 - (fmt & 15) or 16
    if base == 1:  # the decoder refuses such formatters (stampgen.vm, choice 17)
        raise ValueError(f"formatter ${fmt:04X} selects base 1")
    digits = 16 - ((fmt >> 4) & 15)
    value &= MASK
    out = ""
    if fmt & 0x400 and value & 0x8000:
        out = "-"
        value = 0x10000 - value
    if fmt & 0x800:
        out += "$" if base == 16 else "%" if base == 2 else ""
    text = ""
    v = value
    while v:
        text = _DIGITS[v % base] + text
        v //= base
    if fmt & 0x200:
        text = text.rjust(digits, "0")[-digits:]
    elif not text:
        text = "0"
    return (out + text).encode("ascii")
