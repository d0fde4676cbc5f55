"""The project file, `stampgen.toml`: defaults a class or a robot shares, so nobody retypes them.

stampgen looks for `stampgen.toml` in the current folder, then in each parent folder, and uses the
first one found (like platformio.ini). The command line wins over the environment (for example
`STAMPGEN_PORT`), which wins over the project file, which wins over the built-in defaults; a
PBASIC program's own `{$PORT COMn}` directive is used only when none of them names a port.

Project file format (TOML; every key is optional):

    # settings shared by every command that has the option
    port = "/dev/ttyUSB0"            # flash, identify, monitor
    stamp = "BS2"                    # flash, monitor, virtual-stamp (--stamp)
    calibration = "mybot.toml"       # build, simulate, sweep
    world = "square_obstacle"        # simulate, sweep
    k1 = 1                           # build
    k2 = 10                          # build
    template = "path_following"      # build
    output = "firmware"              # build

    # any option of one command, by its long name (dashes or underscores)
    [build]
    telemetry = 10
    target = [100, 50]

    [simulate]
    max-time = 30

Relative paths (calibration, world, output, ...) are taken relative to the project file's folder,
so the file works from any sub-folder. `stampgen config` shows the settings in force and where
each one came from.
"""

from __future__ import annotations

import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stampgen.errors import UsageError

FILE_NAME = "stampgen.toml"
#: top-level key -> the commands (and their parameter names) it sets
SHARED_KEYS: dict[str, dict[str, str]] = {
    "port": {"flash": "port", "identify": "port", "monitor": "port"},
    "stamp": {"flash": "stamp", "monitor": "stamp", "virtual-stamp": "model"},
    "calibration": {"build": "calibration", "simulate": "calibration", "sweep": "calibration"},
    "world": {"simulate": "world", "sweep": "world"},
    "k1": {"build": "k1"},
    "k2": {"build": "k2"},
    "template": {"build": "template"},
    "output": {"build": "output"},
}


@dataclass(frozen=True)
class Setting:
    """One value from the project file: which command option it sets and where it was written."""

    command: str
    param: str
    value: Any
    line: int
    key: str


@dataclass
class Project:
    """A parsed project file: its path and the settings it makes, per command and parameter."""

    path: Path
    settings: list[Setting] = field(default_factory=list)

    def default_map(self) -> dict[str, dict[str, Any]]:
        """The settings in click's `default_map` form: {command: {parameter: value}}."""
        out: dict[str, dict[str, Any]] = {}
        for s in self.settings:
            out.setdefault(s.command, {})[s.param] = s.value
        return out

    def where(self, command: str, param: str) -> str | None:
        """`stampgen.toml:LINE` of the setting for this command's parameter, if the file sets it."""
        for s in self.settings:
            if (s.command, s.param) == (command, param):
                return f"{self.path}:{s.line}"
        return None


def find_project(start: str | os.PathLike[str] | None = None) -> Path | None:
    """The nearest stampgen.toml in `start` (default: the current folder) or a parent."""
    folder = Path(start if start is not None else os.getcwd()).resolve()
    for candidate in (folder, *folder.parents):
        path = candidate / FILE_NAME
        if path.is_file():
            return path
    return None


def load_project(path: Path, commands: dict[str, Any]) -> Project:
    """Read and validate `path` against the click commands (name -> click.Command)."""
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise UsageError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise UsageError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if sys.version_info >= (3, 11):  # imported here: most runs have no project file
        import tomllib
    else:  # pragma: no cover - Python 3.10
        import tomli as tomllib
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"{path}: invalid TOML: {exc}") from None
    lines = _KeyLines(text)
    project = Project(path)
    for key, value in doc.items():
        if isinstance(value, dict):
            if key not in commands:
                raise UsageError(f"{path}:{lines.table(key)}: [{key}]: no such command "
                                 f"(commands: {', '.join(sorted(commands))})")
            for opt, v in value.items():
                param = _param(commands[key], opt)
                if param is None:
                    names = sorted(_option_names(commands[key]))
                    raise UsageError(f"{path}:{lines.key(opt, key)}: [{key}] {opt}: not an "
                                     f"option of `stampgen {key}` (options: {', '.join(names)})")
                project.settings.append(_setting(path, key, param, v, lines.key(opt, key),
                                                 f"[{key}] {opt}"))
            continue
        targets = SHARED_KEYS.get(key)
        if targets is None:
            raise UsageError(f"{path}:{lines.key(key, None)}: {key}: unknown key (shared keys: "
                             f"{', '.join(SHARED_KEYS)}; or a [command] table)")
        for command, pname in targets.items():
            if command not in commands:
                continue
            param = next((p for p in commands[command].params if p.name == pname), None) \
                or _param(commands[command], pname)  # by its option name (sweep's --world)
            if param is None:  # pragma: no cover - SHARED_KEYS names an option that is gone
                continue
            project.settings.append(_setting(path, command, param, value, lines.key(key, None),
                                             key))
    # a [command] table is more specific than a shared key: it wins, whatever the order
    project.settings.sort(key=lambda s: not s.key.startswith("["))
    seen: set[tuple[str, str]] = set()
    kept = []
    for s in project.settings:
        if (s.command, s.param) not in seen:
            seen.add((s.command, s.param))
            kept.append(s)
    project.settings = kept
    return project


def _option_names(command: Any) -> list[str]:
    return [p.opts[0].lstrip("-") for p in command.params
            if getattr(p, "param_type_name", "") == "option" and p.opts[0].startswith("--")
            and not p.is_eager and not p.name.startswith("help")]


def _param(command: Any, opt: str) -> Any:
    wanted = opt.replace("_", "-")
    for p in command.params:
        if getattr(p, "param_type_name", "") != "option" or p.is_eager:
            continue
        if p.name.startswith("help"):
            continue
        if any(o.lstrip("-") == wanted for o in p.opts):
            return p
    return None


def _setting(path: Path, command: str, param: Any, value: Any, line: int, key: str) -> Setting:
    """Check `value` with the option's own type, and anchor relative paths at the project."""
    import click

    where = f"{path}:{line}: {key}"
    if isinstance(value, dict) or (isinstance(value, list) and param.nargs == 1
                                   and not param.multiple):
        raise UsageError(f"{where}: must be a single value, got {type(value).__name__}")
    try:
        if param.multiple:  # a repeatable option (sweep --world): one value or a list of them
            items = value if isinstance(value, list) else [value]
            converted = tuple(_anchor(path, param, param.type.convert(v, param, None))
                              for v in items)
            return Setting(command, param.name, converted, line, key)
        if param.nargs != 1 and not param.multiple:
            if not isinstance(value, list) or len(value) != param.nargs:
                raise click.BadParameter(f"must be a list of {param.nargs} values")
            converted: Any = tuple(param.type.convert(v, param, None) for v in value)
        elif getattr(param, "is_flag", False) and not isinstance(value, bool):
            raise click.BadParameter("must be true or false")
        else:
            converted = param.type.convert(value, param, None)
    except click.BadParameter as exc:
        raise UsageError(f"{where} = {value!r}: {exc.message}") from None
    return Setting(command, param.name, _anchor(path, param, converted), line, key)


def _anchor(path: Path, param: Any, converted: Any) -> Any:
    """A relative path in the project file is relative to the file's folder."""
    import click

    if isinstance(param.type, click.Path) and isinstance(converted, str):
        if not Path(converted).is_absolute():
            converted = str(path.parent / converted)
    elif param.name in ("world", "worlds", "calibration") and isinstance(converted, str):
        local = path.parent / converted  # a world may be a bundled name or a file
        if not Path(converted).is_absolute() and local.exists():
            converted = str(local)
    return converted


class _KeyLines:
    """Line numbers of keys and tables in TOML text (tomllib gives values, not positions)."""

    def __init__(self, text: str) -> None:
        self.rows = text.splitlines()

    def table(self, name: str) -> int:
        pattern = re.compile(rf"^\s*\[\s*[\"']?{re.escape(name)}[\"']?\s*\]")
        return next((n for n, row in enumerate(self.rows, 1) if pattern.match(row)), 1)

    def key(self, key: str, table: str | None) -> int:
        start = self.table(table) if table else 1
        pattern = re.compile(rf"^\s*[\"']?{re.escape(key)}[\"']?\s*=")
        for n, row in enumerate(self.rows[start - 1:], start):
            if table is None and re.match(r"^\s*\[", row):
                break
            if pattern.match(row):
                return n
        return start


ENV_PROJECT = "STAMPGEN_PROJECT"


def project_path() -> Path | None:
    """$STAMPGEN_PROJECT (a file, or "none" to use no project file), else the nearest one."""
    chosen = os.environ.get(ENV_PROJECT)
    if chosen is not None:
        if chosen.strip().lower() in ("", "none"):
            return None
        path = Path(chosen)
        if not path.is_file():
            raise UsageError(f"{chosen}: no such file (${ENV_PROJECT} names it)")
        return path.resolve()
    return find_project()


def project_defaults(commands: dict[str, Any]) -> dict[str, dict[str, Any]] | None:
    """click's default_map from the project file in force, or None without one."""
    path = project_path()
    return load_project(path, commands).default_map() if path else None


@dataclass(frozen=True)
class Effective:
    """One option's value in force before the command line, and where it comes from."""

    command: str
    option: str
    value: Any
    source: str


def effective_settings(
    commands: dict[str, Any], *, show_all: bool = False, environ: dict[str, str] | None = None
) -> tuple[Path | None, list[Effective]]:
    """What each command would use with no option given: project file, environment or default.

    Without `show_all`, only the shared settings and whatever the project file sets are listed.
    """
    env = os.environ if environ is None else environ
    path = project_path()
    project = load_project(path, commands) if path else None
    shared = {(c, p) for targets in SHARED_KEYS.values() for c, p in targets.items()}
    rows: list[Effective] = []
    for name in sorted(commands):
        for param in commands[name].params:
            if getattr(param, "param_type_name", "") != "option" or param.is_eager:
                continue
            if param.name.startswith("help") or not param.opts[0].startswith("--"):
                continue
            where = project.where(name, param.name) if project else None
            envvar = param.envvar if isinstance(param.envvar, str) else None
            if envvar and env.get(envvar):
                value, source = env[envvar], f"${envvar}"
            elif where:
                value, source = project.default_map()[name][param.name], where  # type: ignore
            elif show_all or (name, param.name) in shared:
                default = param.default() if callable(param.default) else param.default
                if type(default).__name__ == "Sentinel":  # click 8.3's "no default"
                    default = None
                value, source = default, "built-in default"
            else:
                continue
            rows.append(Effective(name, param.opts[0], value, source))
    return path, rows
