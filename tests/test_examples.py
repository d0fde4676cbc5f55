"""The shipped examples (examples/): the scenario and the pytest test pass on hello.bs2, and
both catch the bug in hello_broken.bs2 (it adds one when doubling: 21 -> 43, not 42); the CI
workflow runs exactly these commands."""

from __future__ import annotations

import re
import shlex
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

import stampgen.scenario.stamp  # noqa: F401 (imported once: see test_scenario_plugin.py)
from stampgen.cli import main

pytest_plugins = ["pytester"]

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def run(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, list(args))
    return result.exit_code, result.stdout, result.stderr


def test_the_scenario_passes_on_hello() -> None:
    code, out, err = run("test", str(EXAMPLES / "hello.toml"))
    assert code == 0, out + err
    assert out.splitlines()[-1] == "1 scenario: 1 passed, 0 failed"


def test_the_scenario_catches_the_broken_variant() -> None:
    broken = EXAMPLES / "hello_broken.toml"
    code, out, _ = run("test", str(broken))
    assert code == 1
    # step 4 waits 2 s for "Twice that is 42\r" after step 3 sent "21\r"; the program said 43.
    # "Number? " is matched when its last byte starts: "Ready\r" + "Number? " are 14 bytes
    # of 1.04 ms from t ≈ 0, the last at 13 × 1.04 = 13.5 ms (plus the two DEBUGs' own
    # instruction time, ~1 ms); with the 2 s timeout the failure is at 2.014..2.016 s
    line = out.splitlines()[1]
    assert re.fullmatch(
        re.escape(
            f"{broken}: step 4 (wait_debug): expected DEBUG output containing "
            "'Twice that is 42\\r' within 2 s; seen 'Twice that is 43\\rNumber? ' (t = "
        ) + r"2\.01[4-6] s\)",
        line,
    ), line


def copy_examples(pytester: pytest.Pytester) -> None:
    for name in ("hello.bs2", "hello_broken.bs2", "test_hello.py"):
        shutil.copy(EXAMPLES / name, pytester.path / name)


def test_the_pytest_example_passes_on_hello(pytester: pytest.Pytester) -> None:
    copy_examples(pytester)
    pytester.runpytest("-p", "no:cacheprovider").assert_outcomes(passed=3)


def test_the_pytest_example_catches_the_broken_variant(
    pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch
) -> None:
    copy_examples(pytester)
    monkeypatch.setenv("STAMPGEN_PROGRAM", "hello_broken.bs2")
    result = pytester.runpytest("-p", "no:cacheprovider")
    result.assert_outcomes(passed=1, failed=2)
    result.stdout.fnmatch_lines(["*AssertionError: assert 'Twice that is 43\\r' == *"])


def test_the_ci_workflow_runs_the_examples() -> None:
    """Every `stampgen test` command of the workflow names shipped files and exits as the
    workflow expects (0, or 1 for the broken variant); its pytest step names the test file."""
    text = (EXAMPLES / "ci" / "github-actions.yml").read_text()
    assert "pip install stampgen pytest" in text
    commands = re.findall(r"^\s*(?:run: )?(stampgen test [^\n]+)$", text, re.M)
    assert len(commands) == 2
    for command in commands:
        args = [a for a in shlex.split(command)[1:] if a != "--junit" and not a.endswith(".xml")]
        paths = [a for a in args if a.endswith(".toml")]
        assert all((EXAMPLES.parent / p).is_file() for p in paths)
        code, _, _ = run(*[str(EXAMPLES.parent / a) if a.endswith(".toml") else a for a in args])
        assert code == (1 if "broken" in command else 0)
    assert "test $? -eq 1" in text
    pytest_step = re.search(r"python -m pytest (\S+)", text)
    assert pytest_step is not None and (EXAMPLES.parent / pytest_step.group(1)).is_file()


def readme_block(lang: str) -> str:
    """The first ```lang block of the README's "Test your firmware in CI" section."""
    readme = (EXAMPLES.parent / "README.md").read_text(encoding="utf-8")
    section = readme[readme.index("## Test your firmware in CI") :]
    match = re.search(rf"```{lang}\n(.*?)```", section, re.S)
    assert match is not None
    return match.group(1)


def test_the_readme_scenario_and_pytest_test_pass(
    tmp_path: Path, pytester: pytest.Pytester
) -> None:
    shutil.copy(EXAMPLES / "hello.bs2", tmp_path / "hello.bs2")
    (tmp_path / "readme.toml").write_text(readme_block("toml"))
    code, out, _ = run("test", str(tmp_path / "readme.toml"))
    assert code == 0, out
    shutil.copy(EXAMPLES / "hello.bs2", pytester.path / "hello.bs2")
    pytester.makepyfile(test_readme=readme_block("python"))
    pytester.runpytest("-p", "no:cacheprovider").assert_outcomes(passed=1)
