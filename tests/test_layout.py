"""The shape of the tree (issue 15): few modules at the top, a docstring saying each subpackage's role, no
import circles, and no subpackage of the library reaching up into the morph modules.

Read from the source files with ``ast``: nothing is imported, so this is fast and sees function-level
imports as well as those at the top of a module.
"""

import ast
import pathlib

import pytest

import warpmorph

PACKAGE = pathlib.Path(warpmorph.__file__).resolve().parent
#: warpmorph.kernels is installed from the top-level kernels/ folder (pyproject's package-dir).
KERNELS = PACKAGE.parent / "kernels"
MAX_TOP_MODULES = 10
MORPH_MODULES = ("warpmorph.arap", "warpmorph.linear", "warpmorph.keyframes")
#: The command line is the application on top of the library: it builds morphs, so it may import them.
MAY_IMPORT_MORPHS = ("warpmorph.cli",)


def _module_files():
    """{dotted module name: path} of every warpmorph module, kernels included."""
    files = {}
    for root, prefix in ((PACKAGE, "warpmorph"), (KERNELS, "warpmorph.kernels")):
        for path in sorted(root.rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            files[".".join([prefix, *parts])] = path
    return files


FILES = _module_files()
PACKAGES = {name for name, path in FILES.items() if path.name == "__init__.py"}


def _resolve(module, node):
    """The warpmorph modules one import statement names (``from . import x`` names ``pkg.x`` when that is a
    module, else ``pkg``)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name.startswith("warpmorph")]
    if node.level:
        package = module if module in PACKAGES else module.rsplit(".", 1)[0]
        base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
        base = f"{base}.{node.module}" if node.module else base
    elif node.module and node.module.startswith("warpmorph"):
        base = node.module
    else:
        return []
    names = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in FILES]
    return names or [base]


def _imports():
    """{module: set of the warpmorph modules it imports anywhere in its body}."""
    graph = {}
    for module, path in FILES.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        found = set()
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                found.update(name for name in _resolve(module, node) if name in FILES and name != module)
        graph[module] = found
    return graph


GRAPH = _imports()


def test_few_modules_at_the_top():
    top = sorted(p.stem for p in PACKAGE.glob("*.py") if p.stem not in ("__init__", "__main__"))
    assert len(top) <= MAX_TOP_MODULES, top


@pytest.mark.parametrize("package", sorted(p for p in PACKAGES if p != "warpmorph"))
def test_every_subpackage_says_its_role(package):
    doc = ast.get_docstring(ast.parse(FILES[package].read_text(encoding="utf-8")))
    assert doc, f"{package} has no docstring"
    first, _, rest = doc.partition("\n")
    assert len(first.split()) >= 4, f"{package}: the docstring's first line should say the role: {first!r}"
    assert rest == "" or rest.startswith("\n"), f"{package}: the role is one line, then a blank line"


def test_the_import_graph_is_read():
    # the checks below mean something only if the graph sees real imports, relative and function-level ones
    assert "warpmorph.setup.robust" in GRAPH["warpmorph.arap"]
    assert "warpmorph.arap" in GRAPH["warpmorph.cli.demo"]  # imported inside cmd_demo
    assert "warpmorph.kernels.frame" in GRAPH["warpmorph.frame.stages"]


def test_no_import_circles():
    state = {}
    path = []

    def visit(module):
        state[module] = "open"
        path.append(module)
        for other in sorted(GRAPH[module]):
            if state.get(other) == "open":
                circle = path[path.index(other):] + [other]
                pytest.fail("import circle: " + " -> ".join(circle))
            if other not in state:
                visit(other)
        path.pop()
        state[module] = "done"

    for module in sorted(GRAPH):
        if module not in state:
            visit(module)


def test_subpackages_do_not_import_the_morph_modules():
    bad = sorted(
        f"{module} imports {other}"
        for module, others in GRAPH.items()
        for other in others
        if module.count(".") >= 2 or module in PACKAGES - {"warpmorph"}
        if not module.startswith(MAY_IMPORT_MORPHS) and other in MORPH_MODULES
    )
    assert not bad, bad


def test_the_architecture_page_lists_every_module_of_each_subpackage():
    # docs/architecture.md's table names each subpackage's modules in brackets: a module added or removed there
    # without the page following it would leave a reader looking for it
    root = pathlib.Path(__file__).resolve().parent.parent
    page = (root / "docs" / "architecture.md").read_text(encoding="utf-8")
    checked = 0
    for sub in sorted(p for p in (root / "warpmorph").iterdir() if (p / "__init__.py").is_file()):
        marker = f"`warpmorph/{sub.name}/` ("
        if sub.name in ("cli", "data") or marker not in page:
            continue  # cli: "per command" by design; data: no modules
        listed = {name.strip() for name in page.split(marker, 1)[1].split(")", 1)[0].split(",")}
        present = {p.stem for p in sub.glob("*.py") if p.stem != "__init__"}
        assert listed == present, (sub.name, sorted(present - listed), sorted(listed - present))
        checked += 1
    assert checked >= 5  # setup, frame, solve, refine, io
