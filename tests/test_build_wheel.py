"""The wheel ships the top-level templates/ as stampgen/templates, and they are found there."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from conftest import wall

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("dist")
    proc = subprocess.run([sys.executable, "-m", "build", "--wheel", "--outdir", str(out),
                           str(ROOT)], capture_output=True, text=True, timeout=wall(600))
    if proc.returncode != 0 and "hatchling" in proc.stdout + proc.stderr and (
            "Could not" in proc.stderr or "No matching distribution" in proc.stderr):
        pytest.skip("cannot fetch the build backend (hatchling) here: " + proc.stderr[-300:])
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    (found,) = out.glob("stampgen-*.whl")
    return found


def test_wheel_contains_every_template(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    sources = sorted(p.name for p in (ROOT / "templates").glob("*.bs2.j2"))
    assert len(sources) >= 7
    for name in sources:
        assert f"stampgen/templates/{name}" in names, name


def test_installed_templates_are_found_without_the_source_tree(wheel: Path,
                                                              tmp_path: Path) -> None:
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    code = ("import stampgen.design.render as r; "
            "print(r.template_dirs()[0]); print(len(r.list_templates())); "
            "from stampgen.design.plan import build, BuildOptions; "
            "print(build(BuildOptions(timing='model')).source.splitlines()[0])")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=tmp_path, env={"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"},
                          timeout=wall(120))
    assert proc.returncode == 0, proc.stderr
    first, count, line = proc.stdout.splitlines()
    assert Path(first) == site / "stampgen" / "templates"
    assert int(count) == 6
    assert line == "' {$STAMP BS2}"
