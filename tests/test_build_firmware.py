"""firmware/ holds the paper's three cases; regenerating them must give the same bytes.

The cases (Ghorbel-Amouri-Hie): path following with (k1, k2) = (1, 10) and (10, 0), and path
following with IR obstacle avoidance (f_r = 100 cm, d = 5 cm). Each is `stampgen build` with
the options below. After a deliberate change to a template, the design, or the virtual BS2's
timing (build measures T_exe on it), rewrite them with

    python tests/test_build_firmware.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from stampgen.cli import main

FIRMWARE = Path(__file__).resolve().parents[1] / "firmware"
#: file name (what `build` names the output by itself) -> the options
CASES: dict[str, list[str]] = {
    "path_k1_1_k2_10": ["--k1", "1", "--k2", "10"],
    "path_k1_10_k2_0": ["--k1", "10", "--k2", "0"],
    "avoid_k1_1_k2_10_fr_100_d_5": ["--template", "obstacle_avoidance", "--k1", "1", "--k2",
                                    "10", "--fr", "100", "--d", "5"],
}


def regenerate(name: str, out: Path) -> None:
    result = CliRunner().invoke(main, ["build", *CASES[name], "-o", str(out)])
    assert result.exit_code == 0, result.output


@pytest.mark.parametrize("name", sorted(CASES))
def test_firmware_matches_the_templates(name: str, tmp_path: Path) -> None:
    regenerate(name, tmp_path)
    assert sorted(p.stem for p in tmp_path.iterdir()) == [name, name]  # named by its options
    for suffix in (".bs2", ".json"):
        committed = FIRMWARE / f"{name}{suffix}"
        assert committed.exists(), f"{committed} is missing: run python {__file__}"
        fresh = (tmp_path / f"{name}{suffix}").read_text()
        assert fresh == committed.read_text(), (
            f"{committed.name} drifted from what stampgen build makes now; "
            f"if the change is intended run: python tests/test_build_firmware.py")


def test_firmware_records_the_paper_parameters() -> None:
    pf = json.loads((FIRMWARE / "path_k1_1_k2_10.json").read_text())
    assert (pf["parameters"]["k1"], pf["parameters"]["k2"]) == (1, 10)
    k2_0 = json.loads((FIRMWARE / "path_k1_10_k2_0.json").read_text())
    assert (k2_0["parameters"]["k1"], k2_0["parameters"]["k2"]) == (10, 0)
    av = json.loads((FIRMWARE / "avoid_k1_1_k2_10_fr_100_d_5.json").read_text())
    assert (av["parameters"]["f_r_cm"], av["parameters"]["d_cm"]) == (100, 5)
    made = {p.stem for p in FIRMWARE.glob("*.bs2")} | {p.stem for p in FIRMWARE.glob("*.json")}
    assert made == set(CASES)  # no stale files under old names left behind
    for rec in (pf, k2_0, av):
        assert rec["usage"]["ram_bytes"] <= 26 and rec["usage"]["eeprom_bytes"] <= 2048


if __name__ == "__main__":  # rewrite firmware/ from the current templates
    for case in CASES:
        regenerate(case, FIRMWARE)
        print(f"wrote {FIRMWARE / case}.bs2 and .json", file=sys.stderr)
