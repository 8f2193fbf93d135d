"""The README and the docs/ pages stay true to the code.

Every `dnbv` command line in a bash block parses with the CLI's own parser (and a `dnbv track` line
passes the mode/option check before any work); the `track` option table in docs/training.md is
`planner.cli.track_command.track_options`; every name a Python example imports exists; every `planner.…` name and
`planner/…` file the prose cites exists; the getting-started example prints what the page says; and
the README stays the short front door: at most 150 lines, the Quick start's two commands, links that
resolve. (`make docs` checks the pages' own links, anchors and API paths: mkdocs build --strict.)"""

from __future__ import annotations

import argparse
import ast
import contextlib
import importlib
import io
import re
import shlex
from pathlib import Path

import pytest

from planner.base.errors import InputError
from planner.cli import main as cli  # build_parser, refuse_empty_values
from planner.cli import track_command as track  # TRACK_MODES, track_options, check_track_options

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted((ROOT / "docs").rglob("*.md"))
DOCUMENTS = [ROOT / "README.md", *PAGES]
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.M | re.S)


def blocks(path: Path, language: str) -> list[str]:
    return [body for lang, body in FENCE.findall(path.read_text()) if lang == language]


def command_lines(path: Path) -> list[str]:
    """The `dnbv ...` lines of a file's bash blocks, continuations joined, comments dropped."""
    lines = []
    for body in blocks(path, "bash"):
        for line in body.replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            if words[:1] == ["dnbv"]:
                lines.append(" ".join(words))
    return lines


COMMANDS = [(path.relative_to(ROOT).as_posix(), line) for path in DOCUMENTS for line in command_lines(path)]


def test_the_docs_have_command_lines():
    assert len(COMMANDS) > 40, "command_lines found too few `dnbv` lines: is the fence pattern still right?"
    assert {line.split()[1] for _, line in COMMANDS} >= {"plan", "train", "evaluate", "track", "serve", "report"}


@pytest.mark.parametrize(("document", "line"), COMMANDS)
def test_every_command_line_parses(document, line):
    parser = cli.build_parser()
    with contextlib.redirect_stderr(io.StringIO()) as stderr:
        try:
            args = parser.parse_args(shlex.split(line)[1:])
        except SystemExit:
            pytest.fail(f"{document}: `{line}` does not parse: {stderr.getvalue().strip()}")
    cli.refuse_empty_values(parser, args)
    if args.run is track.command_track:
        track.check_track_options(args)  # an option the mode does not use: InputError, as `dnbv` says


def test_a_bad_command_line_is_caught():
    """The check above can fail: an option `plan` does not have, and one the track mode does not use."""
    parser = cli.build_parser()
    with contextlib.redirect_stderr(io.StringIO()), pytest.raises(SystemExit):
        parser.parse_args(shlex.split("plan demo --start 20 --policy paper"))
    args = parser.parse_args(shlex.split("track --policy paper --seeds 0,1"))
    with pytest.raises(InputError, match="--seeds"):
        track.check_track_options(args)


def markdown_table(text: str, header_start: str) -> list[list[str]]:
    lines = text[text.index(header_start) :].splitlines()
    rows = []
    for line in lines:
        if not line.startswith("|"):
            break
        rows.append([cell.strip() for cell in line.strip().strip("|").split("|")])
    return rows


def test_the_track_option_table_is_the_clis():
    header, _, *rows = markdown_table((ROOT / "docs" / "training.md").read_text(), "| option | tracking |")
    modes = header[1:]
    assert modes == list(track.TRACK_MODES)
    (track_parser,) = [
        action.choices["track"]
        for action in cli.build_parser()._actions
        if isinstance(action, argparse._SubParsersAction)
    ]
    flag = {action.dest: action.option_strings[-1] for action in track_parser._actions if action.option_strings}
    documented = {row[0].strip("`"): {mode for mode, cell in zip(modes, row[1:], strict=True) if cell} for row in rows}
    expected = {flag[dest]: set(used_by) for dest, used_by in track.track_options().items()}
    assert documented == expected


def imported_names(source: str) -> list[tuple[str, str | None]]:
    names = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and node.module:
            names += [(node.module, alias.name) for alias in node.names]
        elif isinstance(node, ast.Import):
            names += [(alias.name, None) for alias in node.names]
    return names


PYTHON = [
    (path.relative_to(ROOT).as_posix(), module, name)
    for path in DOCUMENTS
    for block in blocks(path, "python")
    for module, name in imported_names(block)
]


@pytest.mark.parametrize(("document", "module", "name"), PYTHON)
def test_every_name_an_example_imports_exists(document, module, name):
    loaded = importlib.import_module(module)
    assert name is None or hasattr(loaded, name), f"{document}: {module} has no {name}"


CODE_NAME = re.compile(r"`((?:planner|dnbv_viz)(?:\.[A-Za-z_]\w*)+)")  # `planner.x.y` opening a code span
CODE_PATH = re.compile(r"`((?:planner|dnbv_viz|benchmarks|scripts|tests|datasets)/[\w/.-]*\w)`")
NAMES = sorted(
    {(path.relative_to(ROOT).as_posix(), name) for path in DOCUMENTS for name in CODE_NAME.findall(path.read_text())}
)
PATHS = sorted(
    {(path.relative_to(ROOT).as_posix(), name) for path in DOCUMENTS for name in CODE_PATH.findall(path.read_text())}
)


def resolve(dotted: str) -> object:
    """The module or attribute a dotted name names: the longest importable prefix, then attributes."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            found = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for attribute in parts[cut:]:
            if not hasattr(found, attribute) and attribute in getattr(found, "__annotations__", {}):
                return found  # a dataclass field: declared on the class, valued on instances
            found = getattr(found, attribute)
        return found
    raise ModuleNotFoundError(dotted)


@pytest.mark.parametrize(("document", "name"), NAMES)
def test_every_module_and_name_the_prose_cites_exists(document, name):
    try:
        resolve(name)
    except (ImportError, AttributeError) as error:
        pytest.fail(f"{document} cites `{name}`: {error}")


@pytest.mark.parametrize(("document", "path"), PATHS)
def test_every_file_the_prose_cites_exists(document, path):
    generated = path.startswith(("datasets/generated", "datasets/benchmark", "datasets/presets"))
    assert generated or "<" in path or (ROOT / path).exists(), f"{document} cites {path}, which does not exist"


def test_the_getting_started_example_prints_what_the_page_says():
    (example,) = blocks(ROOT / "docs" / "getting-started.md", "python")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(example, "getting-started.md", "exec"), {})
    view, p_total = out.getvalue().split()
    assert view == "10" and 0 < float(p_total) <= 1  # "view 10 (1-based)", as the page and the picture say


def test_the_readme_is_the_front_door():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 150
    (quick_start,) = [body for body in blocks(ROOT / "README.md", "bash") if "make demo" in body]
    assert [line.split()[:2] for line in quick_start.splitlines()] == [["make", "demo"], ["make", "test"]]
    makefile = (ROOT / "Makefile").read_text()
    for target in ("demo", "test", "docs"):
        assert re.search(rf"^{target}:", makefile, re.M), f"the README names `make {target}`"
    for link in re.findall(r"\]\(([^)#:]+)(?:#[^)]*)?\)", text):
        assert (ROOT / link).exists(), f"README links to {link}, which does not exist"


def test_every_page_is_in_the_nav():
    nav = (ROOT / "mkdocs.yml").read_text()
    for page in PAGES:
        assert page.relative_to(ROOT / "docs").as_posix() in nav, f"{page.name} is not in mkdocs.yml's nav"
