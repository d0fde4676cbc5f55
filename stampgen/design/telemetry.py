"""The telemetry line the navigation firmware sends with `stampgen build --telemetry N`.

Every N control cycles (one cycle = pass A + pass B, about 46 ms) the firmware sends one line
over DEBUG (9600 baud, 8N1), in two halves on two servo passes (T1, T2) so that no pass is
longer than the others; one more line when it arrives, with both widths at the stop value::

    T xxxx yyyy hh lll rrr s CR

without the spaces: the letter T, 17 upper-case hexadecimal digits, then CR (byte 13) - 19
bytes, about 20 ms at 9600 baud, counted in the eq. (3) timing of the T passes.

=====  ======  =================================================================
field  digits  meaning
=====  ======  =================================================================
xxxx   4       x of the dead-reckoned position, signed 16-bit (two's complement),
               in 1/32 cm (the build record's units.position_per_cm)
yyyy   4       y, the same
hh     2       heading in binary radians, 0..255 = 0..358.6 degrees anticlockwise
lll    3       left PULSOUT width sent this cycle (2 us units, 650..850)
rrr    3       right PULSOUT width
s      1       IR state: bit 1 = the left headlight sees an object, bit 0 = the
               right one does (always 0 in firmware without IR)
=====  ======  =================================================================

The pose is the estimate for the end of the cycle being driven (dead reckoning runs one
control period ahead of the wheels). `decode` is the reference reading of one line.
"""

from __future__ import annotations

TAG = b"T"
FIELDS: tuple[tuple[str, int, bool], ...] = (  # name, hex digits, signed
    ("x", 4, True), ("y", 4, True), ("heading_brad", 2, False),
    ("pulse_left", 3, False), ("pulse_right", 3, False), ("ir", 1, False),
)
LINE_BYTES = len(TAG) + sum(d for _, d, _ in FIELDS) + 1  # + CR = 19
POS_PER_CM = 32


def decode(line: bytes) -> dict[str, float]:
    """One telemetry line (with or without its CR) -> its fields, plus x_cm, y_cm, heading_deg.

    Raises ValueError for anything that is not a telemetry line.
    """
    body = line.rstrip(b"\r")
    if len(body) != LINE_BYTES - 1 or not body.startswith(TAG):
        raise ValueError(f"not a telemetry line: {line!r}")
    out: dict[str, float] = {}
    pos = len(TAG)
    for name, digits, signed in FIELDS:
        text = body[pos:pos + digits].decode("ascii")
        if not all(c in "0123456789ABCDEF" for c in text):
            raise ValueError(f"not a telemetry line: {line!r}")
        value = int(text, 16)
        if signed and value >= 1 << (4 * digits - 1):
            value -= 1 << (4 * digits)
        out[name] = value
        pos += digits
    out["x_cm"] = out["x"] / POS_PER_CM
    out["y_cm"] = out["y"] / POS_PER_CM
    out["heading_deg"] = out["heading_brad"] * 360 / 256
    return out
