"""The firmware designer's errors: one base class for the package, one for a refused value."""

from __future__ import annotations

from stampgen.errors import InvalidValue, StampgenError


class DesignError(StampgenError):
    """Base of the designer's failures (stampgen.design): a program that cannot be built for
    the BS2, a template, calibration or waypoint file that cannot be used."""


class DesignValueError(InvalidValue, DesignError):
    """A design parameter out of its range (`k1 = 0: must be ...`); `name` is the field of
    BuildOptions (or the function's parameter) that holds it, `value` what it held."""
