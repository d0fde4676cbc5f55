"""bench/run_all.py says why it fails: the failing script's missed-goal lines."""

from __future__ import annotations

import importlib.util
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / "bench"


def load_run_all():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("run_all", BENCH / "run_all.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_reasons_pick_the_missed_goal() -> None:
    run_all = load_run_all()
    out = ("path following  60 s virtual in 80 ms wall: 750x real time (goal 1000x)\n"
           "vm: 2.1 M statements/s  (goal 3.0 M: NOT met)\nother line\n")
    assert run_all.reasons(out, 1) == ["vm: 2.1 M statements/s  (goal 3.0 M: NOT met)"]
    assert run_all.reasons("a\nx (goal 1000x)\n", 1) == ["x (goal 1000x)"]
    assert run_all.reasons("Traceback ...\nValueError: boom\n", 1) == ["ValueError: boom"]
    assert run_all.reasons("", 3) == ["exit code 3 and no output"]


def test_main_reports_the_failing_script(tmp_path: Path, monkeypatch, capsys) -> None:  # type: ignore[no-untyped-def]
    run_all = load_run_all()
    (tmp_path / "bench_ok.py").write_text("print('fast (goal 1 s)')\n")
    (tmp_path / "bench_bad.py").write_text(
        "import sys\nprint('slow: 3 s (goal 1 s): NOT met')\nsys.exit(1)\n")
    (tmp_path / "run_all.py").write_text((BENCH / "run_all.py").read_text())
    monkeypatch.setattr(run_all, "__file__", str(tmp_path / "run_all.py"))
    assert run_all.main() == 1
    out = capsys.readouterr().out
    assert "1 benchmark(s) failed:" in out
    assert "bench_bad.py (exit 1):\n  slow: 3 s (goal 1 s): NOT met" in out
