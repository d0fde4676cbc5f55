"""Jinja2 rendering of the PBASIC templates: where they live, the environment, the filters.

Templates are found in the installed package first (`stampgen/templates`, which the wheel
force-includes from the top-level `templates/`), then in the source tree's `templates/` for a
plain checkout or an editable install. The environment follows spec/ecosystem.md 3.1-3.2:
StrictUndefined, trim_blocks/lstrip_blocks, keep_trailing_newline, no autoescape, default
delimiters (PBASIC's `#IF` must stay free), and integer filters that check the 16-bit range so
no float or out-of-range number ever reaches the PBASIC text.
"""

from __future__ import annotations

import functools
import importlib.resources
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jinja2

from stampgen.design.errors import DesignError, DesignValueError
from stampgen.errors import StampgenError
from stampgen.files import missing_file

SUFFIX = ".bs2.j2"
_SUMMARY = re.compile(r"^\{#-?\s*stampgen:\s*(\w+)\s*\|\s*(.*?)\s*-?#\}\s*$")


class TemplateError(DesignError):
    """A template is broken (a bug in stampgen, not bad input): exit code 1."""


def template_dirs() -> list[Path]:
    """Folders that may hold the templates, installed package first."""
    dirs: list[Path] = []
    try:
        packaged = importlib.resources.files("stampgen") / "templates"
        if packaged.is_dir():
            dirs.append(Path(str(packaged)))
    except (ModuleNotFoundError, TypeError):  # pragma: no cover - odd loaders
        pass
    source_tree = Path(__file__).resolve().parents[2] / "templates"
    if source_tree.is_dir() and source_tree not in dirs:
        dirs.append(source_tree)
    return dirs


@dataclass(frozen=True)
class TemplateInfo:
    name: str
    kind: str  #: "navigation" (uses the control law) or "utility"
    summary: str
    path: Path


def _read_info(name: str, path: Path, error: type[StampgenError] = TemplateError) -> TemplateInfo:
    """A template's kind and summary, from its first line `{#- stampgen: KIND | summary -#}`."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{path}: cannot read the template ({exc})") from None
    m = _SUMMARY.match(lines[0]) if lines else None
    if not m or m.group(1) not in ("navigation", "utility"):
        raise error(f"{path}:1: first line must be '{{#- stampgen: KIND | summary -#}}' "
                    "with KIND navigation or utility")
    return TemplateInfo(name, m.group(1), m.group(2), path)


def is_template_file(name: str) -> bool:
    """`--template` names a file of the user's (`mine.bs2.j2`) rather than a bundled template."""
    return name.endswith(SUFFIX)


def template_stem(name: str) -> str:
    """The template's name without folder and suffix: `examples/blink.bs2.j2` -> `blink`."""
    return Path(name).name[: -len(SUFFIX)] if is_template_file(name) else name


def list_templates() -> list[TemplateInfo]:
    """Every public template (files not starting with '_'), sorted by name."""
    found: dict[str, TemplateInfo] = {}
    for folder in template_dirs():
        for path in sorted(folder.glob(f"*{SUFFIX}")):
            name = path.name[: -len(SUFFIX)]
            if name.startswith("_") or name in found:
                continue
            found[name] = _read_info(name, path)
    return [found[k] for k in sorted(found)]


def template_info(name: str) -> TemplateInfo:
    """The named template (or the user's template file), or a DesignValueError listing the
    ones that exist."""
    if is_template_file(name):
        path = Path(name)
        if not path.is_file():
            raise missing_file(name)
        return _read_info(name, path, DesignValueError)
    templates = list_templates()
    for info in templates:
        if info.name == name:
            return info
    names = ", ".join(t.name for t in templates) or "(none found)"
    raise DesignValueError(f"template: unknown template {name!r} (choose from: {names})",
                           name="template", value=name)


def _int_filter(lo: int, hi: int, what: str) -> Any:
    def check(value: Any) -> str:
        if isinstance(value, bool) or not isinstance(value, int) and not (
                hasattr(value, "__index__")):
            raise TemplateError(f"template passed {value!r} where an integer {what} is needed")
        v = int(value)
        if not lo <= v <= hi:
            raise TemplateError(f"template value {v} is outside the {what} range {lo}..{hi}")
        return str(v)

    return check


def _word(value: Any) -> str:
    """A signed or unsigned 16-bit value as the unsigned word PBASIC stores (two's complement)."""
    v = int(_int_filter(-32768, 65535, "16-bit")(value))
    return str(v & 0xFFFF)


def _fixed(value: float, digits: int = 3) -> str:
    """A float for a *comment* (never for code): fixed digits, no exponent, no -0."""
    text = f"{float(value):.{digits}f}"
    return "0." + "0" * digits if text.lstrip("-") == "0." + "0" * digits else text


@functools.lru_cache(maxsize=1)
def environment() -> jinja2.Environment:
    """One environment per process: it keeps the compiled templates, and a build renders its
    template several times while the timing settles (compiling was 70 % of a build)."""
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader([str(d) for d in template_dirs()]),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
        autoescape=False,
        auto_reload=False,
    )
    env.filters["byte"] = _int_filter(0, 255, "byte")
    env.filters["word"] = _word
    env.filters["uint"] = _int_filter(0, 65535, "16-bit unsigned")
    env.filters["fixed"] = _fixed
    return env


@functools.lru_cache(maxsize=8)
def _user_environment(folder: str) -> jinja2.Environment:
    """The environment for a user's template file: its own folder first, then stampgen's
    templates, so it can include `_header.bs2.j2` and extend `_navigate.bs2.j2`."""
    base = environment()
    return base.overlay(loader=jinja2.ChoiceLoader([jinja2.FileSystemLoader(folder),
                                                     base.loader]))  # type: ignore[list-item]


def render(name: str, context: dict[str, Any]) -> str:
    """Render template `name` (a bundled template's name, or the path of a user's template file)
    with `context`; LF line endings, no tabs."""
    if is_template_file(name):
        path = Path(name).resolve()
        env, file_name = _user_environment(str(path.parent)), path.name
    else:
        env, file_name = environment(), name + SUFFIX
    try:
        text = env.get_template(file_name).render(**context)
    except jinja2.TemplateNotFound:
        raise DesignValueError(f"template: unknown template {name!r}", name="template",
                               value=name) from None
    except jinja2.UndefinedError as exc:
        raise TemplateError(f"template {name}: {exc.message}") from None
    except jinja2.TemplateSyntaxError as exc:
        raise TemplateError(f"{exc.filename}:{exc.lineno}: template syntax error: {exc.message}") \
            from None
    return text.replace("\r\n", "\n")
