"""The suite's own rule for ../shared (tests/conftest.py), run on a lone copy of the rule."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

MODULE = '''
from pathlib import Path
CORPUS = Path(__file__).resolve().parents[1].parent / "shared" / "corpus"

def test_reads_the_corpus():
    assert list(CORPUS.glob("*.json"))

def test_other():
    assert True
'''


def _pytest(root: Path, env_extra: dict[str, str]) -> subprocess.CompletedProcess[str]:
    env = {"PATH": "/usr/bin:/bin", **env_extra}
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider",
                           str(root / "tests")], cwd=root, capture_output=True, text=True,
                          env=env, timeout=300)


def test_a_lone_checkout_skips_what_needs_shared_and_ci_refuses(tmp_path: Path) -> None:
    root = tmp_path / "checkout"  # tmp_path has no "shared" folder beside the checkout
    (root / "tests").mkdir(parents=True)
    shutil.copy(HERE / "conftest.py", root / "tests" / "conftest.py")
    (root / "tests" / "test_reader.py").write_text(MODULE)
    (root / "tests" / "test_plain.py").write_text("def test_plain():\n    assert 1 + 1 == 2\n")
    proc = _pytest(root, {})
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "1 passed, 2 skipped" in proc.stdout
    assert f"needs the reference material ../shared, which is not beside this checkout " \
           f"({tmp_path / 'shared'})" in proc.stdout
    proc = _pytest(root, {"STAMPGEN_REQUIRE_SHARED": "1"})
    assert proc.returncode == 4  # pytest's usage error: nothing ran
    assert "$STAMPGEN_REQUIRE_SHARED is set, but the suite needs" in proc.stdout + proc.stderr
    (tmp_path / "shared" / "corpus").mkdir(parents=True)
    (tmp_path / "shared" / "corpus" / "x.json").write_text("{}")
    proc = _pytest(root, {"STAMPGEN_REQUIRE_SHARED": "1"})
    assert proc.returncode == 0 and "3 passed" in proc.stdout, proc.stdout


def test_under_load_runs_its_command_with_ctrl_c_working() -> None:
    """tools/under_load.sh starts the command in the background; without job control bash
    would start it with SIGINT ignored, and every Ctrl-C test failed under the script (not
    under load): the command must see Python's own SIGINT handler."""
    script = HERE.parent / "tools" / "under_load.sh"
    check = ("import signal, sys; "
             "sys.exit(signal.getsignal(signal.SIGINT) is not signal.default_int_handler)")
    proc = subprocess.run(["bash", str(script), "-n", "1", "-k", "1", "--", sys.executable, "-c",
                           check], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "passed 1 of 1 runs with 1 busy loops" in proc.stdout
