"""Every example command in README.md and in each command's --help runs as written.

A student types them exactly as printed, in a checkout (README) or anywhere (--help), so each one
runs here in a fresh copy of the checkout's examples/ and firmware/, in order (a later example may
use what an earlier one wrote), through a real shell. What counts as running:

- exit 0;
- an example that names real hardware (a /dev/tty* or COM port, or no port at all where one is
  needed) may end with "no such port" / "no adapter found": that is the one thing not here;
- a server or a terminal (virtual-stamp, monitor without --duration) is still running after a few
  seconds, and is then stopped.
Anything else, a usage error above all, fails with the example, the exit code and what it said.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from stampgen.cli import main

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
#: how the example's own text ends: three spaces or " # " before an explanation
_TAIL = re.compile(r"\s{3,}|\s+#\s")
_COMMAND = re.compile(r"^(?:[A-Z_]+=\S+\s+)*(?:echo\s.*?\|\s*)?stampgen(?:\s|$)")
_NO_HARDWARE = ("no such port", "no Parallax/FTDI adapter found", "could not open port",
                "several likely Stamp ports")
_LONG_RUNNING = ("virtual-stamp", "monitor")


def _clean(line: str) -> str | None:
    text = _TAIL.split(line.strip(), maxsplit=1)[0].strip()
    return text if _COMMAND.match(text) else None


def readme_examples() -> list[str]:
    """The stampgen command lines inside the README's ```sh blocks, in order."""
    out, inside = [], False
    for line in (ROOT / "README.md").read_text().splitlines():
        if line.startswith("```"):
            inside = line.strip() in ("```sh", "```bash", "```console") and not inside
            continue
        if inside:
            text = _clean(line)
            if text:
                out.append(text)
    return out


def help_examples() -> dict[str, list[str]]:
    """Per command, the stampgen command lines of its --help 'Examples' paragraph."""
    found: dict[str, list[str]] = {}
    for name in sorted(main.commands):
        text = CliRunner().invoke(main, [name, "--help"], prog_name="stampgen").stdout
        block: list[str] = []
        inside = False
        for line in text.splitlines():
            head = re.match(r"^\s*Examples?:(.*)$", line)
            if head:
                inside = True
                line = head.group(1)
            elif not line.strip():
                inside = False
            if inside and _clean(line):
                block.append(_clean(line))  # type: ignore[arg-type]
        found[name] = block
    return found


def _names_device(example: str) -> str | None:
    m = re.search(r"/dev/tty\w*|/dev/pts/\d+|\bCOM\d+", example)
    return m.group(0) if m else None


def _names_hardware(example: str) -> bool:
    needs_port = re.search(r"stampgen (flash|identify|monitor)\b", example) is not None
    return _names_device(example) is not None or (
        needs_port and "--port" not in example and "STAMPGEN_PORT" not in example)


def _env() -> dict[str, str]:
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}",
           "STAMPGEN_PROJECT": "none", "MPLBACKEND": "Agg"}
    env.pop("STAMPGEN_PORT", None)
    return env


def _is_long_running(example: str) -> bool:
    return (any(f"stampgen {c}" in example for c in _LONG_RUNNING)
            and "--duration" not in example and "--help" not in example)


def run_example(example: str, cwd: Path, servers: list[subprocess.Popen[str]]) -> tuple[bool, str]:
    """Run one example as a person would; (ran as it should, what to report).

    A server or terminal keeps running in the background (as in a second window) until the
    block of examples is done; the caller stops everything in `servers`.
    """
    proc = subprocess.Popen(["bash", "-c", example], cwd=cwd, env=_env(), text=True,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True)
    if _is_long_running(example):
        try:
            out, err = proc.communicate(timeout=4)
        except subprocess.TimeoutExpired:
            servers.append(proc)  # still serving: that is what it is for
            return True, ""
    else:
        try:
            out, err = proc.communicate(timeout=300)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            out, err = proc.communicate()
            return False, "did not finish within 300 s"
    said = (err or out).strip().splitlines()
    last = said[-1] if said else ""
    if proc.returncode == 0:
        return True, ""
    if _names_hardware(example) and any(s in err for s in _NO_HARDWARE):
        return True, ""
    if proc.returncode == 1 and re.search(r"stampgen (simulate|test)\b", example) and re.search(
            r"^FAIL", out + err, flags=re.M):
        return True, ""  # an example that shows a failing mission or scenario: it ran, said why
    return False, f"exit {proc.returncode}: {last}"


def _workspace(tmp_path: Path) -> Path:
    work = tmp_path / "checkout"
    work.mkdir()
    for folder in ("examples", "firmware"):
        if (ROOT / folder).is_dir():
            shutil.copytree(ROOT / folder, work / folder)
    return work


def _check(examples: list[str], tmp_path: Path) -> None:
    assert examples, "no examples found"
    work = _workspace(tmp_path)
    failures = []
    servers: list[subprocess.Popen[str]] = []
    made_by_hardware: set[str] = set()
    try:
        for example in examples:
            device = _names_device(example)
            if device and Path(device).exists():
                continue  # a real device on this machine: never write to someone's port
            ok, report = run_example(example, work, servers)
            if ok and _names_hardware(example):  # what it writes needs the hardware it lacks
                made_by_hardware.update(re.findall(r"(?:-o|--output)\s+(\S+)", example))
            elif not ok and any(f"{name}:" in report for name in made_by_hardware):
                ok = True  # it uses a file only the hardware step above could have made
            if not ok:
                failures.append(f"{example!r}: {report}")
    finally:
        for proc in servers:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.communicate()
    assert not failures, "examples that do not run as written:\n" + "\n".join(failures)


def test_every_readme_example_runs_as_written(tmp_path: Path) -> None:
    _check(readme_examples(), tmp_path)


@pytest.mark.parametrize("command", sorted(main.commands))
def test_every_help_example_runs_as_written(command: str, tmp_path: Path) -> None:
    examples = help_examples()[command]
    if not examples:
        pytest.skip(f"stampgen {command} --help has no examples")
    _check(examples, tmp_path)
