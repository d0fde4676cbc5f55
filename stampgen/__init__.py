"""stampgen: Boe-Bot firmware generator, PBASIC tokenizer, BS2 flasher and virtual BASIC Stamp 2.

The heavy pieces are imported lazily so that `stampgen --help` stays fast.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from stampgen.errors import StampgenError, UsageError

__version__ = "0.1.0"

__all__ = [
    "Machine", "PBasicError", "Program", "StampgenError", "UsageError", "__version__", "emulate",
    "tokenize",
]

if TYPE_CHECKING:  # pragma: no cover
    from stampgen.pbasic import PBasicError, tokenize
    from stampgen.vm import emulate

_LAZY = {
    "tokenize": ("stampgen.pbasic", "tokenize"),
    "PBasicError": ("stampgen.pbasic", "PBasicError"),
    "Program": ("stampgen.pbasic", "Program"),
    "emulate": ("stampgen.vm", "emulate"),
    "Machine": ("stampgen.vm", "Machine"),
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'stampgen' has no attribute {name!r}")
