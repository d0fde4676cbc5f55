"""Every example in docs/api.md runs as it is and checks its own results (issue 10 s4)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parent.parent / "docs" / "api.md"
_BLOCK = re.compile(r"^```python\n(.*?)^```", re.M | re.S)


def _examples() -> list[tuple[str, str]]:
    """(the section's heading, the code) of each ```python block."""
    text = DOC.read_text(encoding="utf-8")
    out = []
    for m in _BLOCK.finditer(text):
        heading = re.findall(r"^## (.+)$", text[: m.start()], re.M)[-1]
        out.append((heading, m.group(1)))
    return out


EXAMPLES = _examples()


def test_there_is_an_example_per_package() -> None:
    headings = " ".join(h for h, _ in EXAMPLES)
    for package in ("stampgen.design", "stampgen.pbasic", "stampgen.vm", "stampgen.sim",
                    "stampgen.bridge", "stampgen.bridge.testing"):
        assert f"`{package}`" in headings, package


@pytest.mark.parametrize(("heading", "code"), EXAMPLES, ids=[h for h, _ in EXAMPLES])
def test_example_runs(heading: str, code: str, tmp_path: Path,
                      monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # examples write files: into an empty folder of their own
    exec(compile(code, f"{DOC.name}: {heading}", "exec"), {"__name__": "__api_example__"})


def test_an_example_that_breaks_fails() -> None:
    """The harness would notice a wrong claim in the docs (the examples assert, exec raises)."""
    with pytest.raises(AssertionError):
        exec(compile("from stampgen import tokenize\nassert len(tokenize(\"' {$STAMP BS2}\\n"
                     "END\\n\").eeprom) == 1024\n", "broken", "exec"), {})


def test_the_command_layer_keeps_the_old_name_of_build_firmware() -> None:
    from stampgen.sim import commands, firmware

    assert commands.build_firmware is firmware.build_firmware
    assert commands.Firmware is firmware.Firmware
