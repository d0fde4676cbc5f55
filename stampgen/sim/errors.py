"""The simulator's refused values (a world file's own errors are stampgen.sim.world.WorldError)."""

from __future__ import annotations

from stampgen.errors import InvalidValue


class SimValueError(InvalidValue):
    """A simulation parameter out of its range: a gain range, a run length, a robot count or
    spec; `name` is the parameter (`k1`, `duration_s`, `robots`, `robot`)."""
