"""The README and docs/ stay true: every ```python block runs, every ``warpmorph ...`` command line in a
```sh / ```console block parses with the real parser, and every relative link points at a file.

The blocks of one page run in order in one namespace (a later block may use an earlier one's names), in a
temporary directory. A block that cannot run here starts with ``# not run by the tests: REASON``, visible
on the page. Command lines are parsed only, never run.
"""

import pathlib
import re
import shlex

import pytest

from warpmorph.cli.parser import build_parser
from warpmorph.cli.values import join_negative_values

ROOT = pathlib.Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SKIP = re.compile(r"^# not run by the tests: \S.*$")
#: A fenced block, possibly indented inside a list item: its indent, info string, body.
FENCE = re.compile(r"^(?P<indent>[ ]*)```(?P<info>[^`\n]*)\n(?P<body>.*?)^(?P=indent)```[ ]*$", re.M | re.S)
LINK = re.compile(r"\]\((?!https?://|#)(?P<target>[^)#\s]+)(?:#[^)]*)?\)")


def _blocks(page, languages):
    """(line number, body) of each fenced block of ``page`` whose language is one of ``languages``."""
    text = page.read_text(encoding="utf-8")
    found = []
    for match in FENCE.finditer(text):
        if match["info"].strip().split(" ")[0] not in languages:
            continue
        indent = len(match["indent"])
        body = "".join(line[indent:] if line[:indent].strip() == "" else line
                       for line in match["body"].splitlines(keepends=True))
        found.append((text.count("\n", 0, match.start()) + 1, body))
    return found


def _name(page):
    return str(page.relative_to(ROOT))


def test_the_pages_are_found():
    names = {_name(p) for p in PAGES}
    assert {"README.md", "docs/cli.md", "docs/python.md"} <= names
    assert len(_blocks(ROOT / "README.md", ("python",))) >= 1
    assert len(_blocks(ROOT / "docs" / "cli.md", ("sh", "console"))) >= 2


@pytest.mark.parametrize("page", [p for p in PAGES if _blocks(p, ("python",))], ids=_name)
def test_python_blocks_run(page, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": f"docs:{_name(page)}"}
    for line, body in _blocks(page, ("python",)):
        first = body.lstrip().split("\n", 1)[0]
        if first.startswith("# not run"):
            assert SKIP.match(first), f"{_name(page)}:{line}: a skipped block says why: '# not run by the tests: ...'"
            continue
        exec(compile(body, f"{_name(page)}:{line}", "exec"), namespace)  # noqa: S102 - the page's own example


def _command_lines(page):
    for line, body in _blocks(page, ("sh", "console", "bash", "shell")):
        for offset, text in enumerate(body.splitlines()):
            text = text.strip()
            if text.startswith("$ "):
                text = text[2:]
            if text.startswith("warpmorph "):
                yield f"{_name(page)}:{line + 1 + offset}", text


COMMANDS = [c for p in PAGES for c in _command_lines(p)]


def test_the_commands_are_found():
    where = {c[0].split(":")[0] for c in COMMANDS}
    assert {"README.md", "docs/cli.md"} <= where and len(COMMANDS) >= 20


@pytest.mark.parametrize("where, line", COMMANDS, ids=[c[0] for c in COMMANDS])
def test_command_lines_parse(where, line, capsys):
    argv = shlex.split(line, comments=True)[1:]
    try:
        args = build_parser().parse_args(join_negative_values(argv))
    except SystemExit as exc:
        pytest.fail(f"{where}: {line!r} does not parse: {capsys.readouterr().err.strip()} (exit {exc.code})")
    assert callable(args.func)


@pytest.mark.parametrize("page", PAGES, ids=_name)
def test_relative_links_point_at_files(page):
    text = page.read_text(encoding="utf-8")
    missing = [m["target"] for m in LINK.finditer(text) if not (page.parent / m["target"]).exists()]
    assert not missing, f"{_name(page)} links to missing files: {missing}"


DOTTED = re.compile(r"`(?P<name>warpmorph(?:\.\w+)+)")
PATH = re.compile(r"`(?P<path>(?:warpmorph|kernels|bench|tests|docs)/[\w./-]*\w)(?::[^`]*)?`")


def _resolves(dotted):
    import importlib

    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        for attr in parts[cut:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


@pytest.mark.parametrize("page", PAGES, ids=_name)
def test_named_code_exists(page):
    # warpmorph.x.y names and repository paths in the text, so that a move or a rename shows here
    text = page.read_text(encoding="utf-8")
    names = sorted({m["name"] for m in DOTTED.finditer(text)})
    assert [n for n in names if not _resolves(n)] == [], _name(page)
    paths = sorted({m["path"] for m in PATH.finditer(text)})
    assert [p for p in paths if not (ROOT / p).exists()] == [], _name(page)
