"""Reading the user's input files (calibration, waypoints) with one-line errors.

Both kinds of file fail the same ways -- missing, unreadable, not UTF-8, bad JSON -- and should
say so the same way: the file, the line and column where known, what was expected.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from stampgen.errors import StampgenError
from stampgen.files import read_input


def read_text(path: Path, what: str, error: type[StampgenError] = StampgenError) -> str:
    """The file's text, or `error` naming the file and `what` it was meant to be."""
    data = read_input(path)  # missing: exit 2, unreadable: exit 1, as for every input file
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: cannot read {what} (not UTF-8 text, byte {exc.start})") from None


def load_json(path: Path, text: str, error: type[StampgenError] = StampgenError) -> Any:
    """Parsed JSON, or `error` at FILE:LINE:COLUMN."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(f"{path}:{exc.lineno}:{exc.colno}: not valid JSON: {exc.msg}") from None
