"""BS2 integer forms of real numbers: `*/` (8.8), `**` (0.16) and binary radians.

The BS2 has 16-bit unsigned words and no floats. A real multiplier m becomes:

* `x ** K` with K = round(m * 65536), for 0 < m < 1: the high word of the 32-bit product, so
  16 fraction bits (resolution 1.5e-5); a small m is scaled up, `x ** K >> s` with
  K = round(m * 65536 * 2^s) below 4096 * 2, so that K keeps at least 12 significant bits;
* `x */ K` with K = round(m * 256), for 1 <= m < 256: the middle word, 8.8 fixed point
  (resolution 1/256; K up to 65535 = 255.996).

`fixed_multiplier` picks the finer form, reports the quantization error, and refuses what no
form holds (zero, too small to keep 1 % precision, or 256 and more), naming the allowed range in
the units of the user's parameter. `bs2_star_slash`/`bs2_star_star` are the operators themselves
(spec/semantics.md 3.2), for tests and for checking the firmware's arithmetic on the host.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from stampgen.design.errors import DesignValueError

#: The largest relative quantization error a gain may have before `build` refuses it.
MAX_REL_ERROR = 0.01
#: how far a small ** constant may be scaled up (`x ** K >> shift`)
MAX_SHIFT = 8
BRADS_PER_TURN = 256


def bs2_star_slash(a: int, b: int) -> int:
    """PBASIC `a */ b`: middle 16 bits of the 32-bit product of two 16-bit words."""
    return ((a & 0xFFFF) * (b & 0xFFFF) >> 8) & 0xFFFF


def bs2_star_star(a: int, b: int) -> int:
    """PBASIC `a ** b`: high 16 bits of the 32-bit product of two 16-bit words."""
    return ((a & 0xFFFF) * (b & 0xFFFF)) >> 16


def to_q8_8(m: float) -> int:
    """The `*/` constant for multiplier m (rounded); 0 <= m <= 255.996."""
    k = int(round(m * 256))
    if not 0 <= k <= 0xFFFF:
        raise ValueError(f"{m!r} is outside the */ range 0..255.996")
    return k


def to_q0_16(m: float) -> int:
    """The `**` constant for multiplier m (rounded); 0 <= m < 1."""
    k = int(round(m * 65536))
    if not 0 <= k <= 0xFFFF:
        raise ValueError(f"{m!r} is outside the ** range 0..0.99998")
    return k


def to_brads(angle_rad: float) -> int:
    """An angle in binary radians (256 per turn), rounded and wrapped to 0..255."""
    return int(round(angle_rad * BRADS_PER_TURN / (2 * math.pi))) % BRADS_PER_TURN


def from_brads(brads: int) -> float:
    """Binary radians 0..255 read as a signed byte (-128..127) back to radians."""
    b = brads % BRADS_PER_TURN
    return (b - BRADS_PER_TURN if b >= 128 else b) * 2 * math.pi / BRADS_PER_TURN


@dataclass(frozen=True)
class FixedGain:
    """One multiplier the firmware applies, in the BS2 form chosen for it."""

    name: str  #: the PBASIC constant's name
    meaning: str  #: what it multiplies, for the header and the record
    value: float  #: the real multiplier
    op: str  #: "*/" or "**"
    constant: int  #: the integer after the operator
    shift: int = 0  #: `x ** K >> shift`: a small ** constant scaled up for precision

    @property
    def represented(self) -> float:
        return self.constant / (256.0 if self.op == "*/" else 65536.0) / (1 << self.shift)

    @property
    def pbasic(self) -> str:
        """The operator, the constant's name and the shift, as the firmware writes them."""
        return f"{self.op} {self.name}" + (f" >> {self.shift}" if self.shift else "")

    @property
    def error(self) -> float:
        return self.represented - self.value

    @property
    def rel_error(self) -> float:
        return abs(self.error) / self.value if self.value else 0.0

    def apply(self, magnitude: int) -> int:
        """What the BS2 computes for `magnitude op constant` (magnitude 0..65535)."""
        if self.op == "*/":
            return bs2_star_slash(magnitude, self.constant)
        return bs2_star_star(magnitude, self.constant) >> self.shift

    def record(self) -> dict[str, object]:
        return {"name": self.name, "meaning": self.meaning, "value": self.value, "op": self.op,
                "constant": self.constant, "shift": self.shift, "represented": self.represented,
                "error": self.error, "rel_error": self.rel_error}


def fixed_multiplier(name: str, meaning: str, value: float, *, param: str = "",
                     per_param: float = 1.0,
                     max_rel_error: float = MAX_REL_ERROR) -> FixedGain:
    """The BS2 form of multiplier `value` (= param * per_param), or a DesignValueError with
    the range.

    `param`/`per_param` let the error message speak in the user's units: for `k1` the
    multiplier is k1 * per_param, so the allowed k1 range is the multiplier range / per_param.
    """
    # a small ** constant is scaled up by up to MAX_SHIFT bits (and the product shifted back)
    smallest = 0.5 / max_rel_error / 65536.0 / (1 << MAX_SHIFT)
    largest = 65535 / 256.0

    def refuse(why: str) -> DesignValueError:
        lo, hi = smallest / per_param, largest / per_param
        shown = value / per_param
        field = param if param.isidentifier() else ""  # a parameter's name, not a phrase
        label = "{" + field + "}" if field else (param or name)
        text = (f"{label} = {shown:g} {why}; the BS2's 16-bit fixed point holds {label} from "
                f"{lo:.4g} to {hi:.4g}")
        if field:  # a template: the command line spells the name as its option
            return DesignValueError(text, name=field, value=shown, names=(field,))
        return DesignValueError(text, value=shown)

    if not math.isfinite(value):
        raise refuse("is not a finite number")
    if value < smallest:
        raise refuse("is too small to represent within 1 %")
    if value > largest:
        raise refuse("is too large")
    if value * 65536 < 65535.5:  # below 1: ** keeps 16 fraction bits (more with a shift)
        shift = 0
        while shift < MAX_SHIFT and value * 65536 * (2 << shift) < 65535.5 \
                and value * 65536 * (1 << shift) < 4096:
            shift += 1
        return FixedGain(name, meaning, value, "**", int(round(value * 65536 * (1 << shift))),
                         shift)
    return FixedGain(name, meaning, value, "*/", to_q8_8(value))
