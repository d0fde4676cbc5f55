"""Serial bridge: flash a BASIC Stamp 2 over a serial port, watch DEBUG, serve a virtual Stamp.

Layers (each usable on its own):

* `protocol` — the download protocol with no I/O (identify, download, sign-off) on a `Link`;
* `transport.SerialLink` — that Link on pyserial (exclusive open, DTR/BREAK reset, deadlines);
* `image` — what can be flashed (PBASIC source, packets file, 2 KB image, corpus JSON);
* `session` — whole sessions: `identify(port)`, `flash(path, port)`;
* `virtual.VirtualStamp` — the firmware side, driven by timestamped events, with fault injection;
* `urlhandler.protocol_bs2sim` — the `bs2sim://` pyserial URL; `servers` — pty and RFC 2217;
* `monitor` — the DEBUG terminal; `ports` — finding the adapter.

Scripts that want `serial.serial_for_url("bs2sim://")` call `register_url_handlers()` first.
"""

from __future__ import annotations

from typing import Any


def register_url_handlers() -> None:
    """Make pyserial find `bs2sim://` (appends our package to protocol_handler_packages)."""
    from stampgen.bridge.transport import register_url_handlers as register

    register()


def __getattr__(name: str) -> Any:
    if name in ("flash", "identify"):
        from stampgen.bridge import session

        return getattr(session, name)
    raise AttributeError(f"module 'stampgen.bridge' has no attribute {name!r}")
