"""The design card's four layers, checked on every import statement by AST, with no exemption:

0. core: modules directly in greybox/ import only other core modules;
1. methods: fitting/ and control_design/ (installed and imported as greybox.fitting and greybox.control_design)
   import the core and themselves (not each other) and name no DVD;
2. application: greybox/dvd/ imports the core, the methods and itself, never the CLI;
3. CLI: greybox/cli/ may import everything.

Model files are parsed, never evaluated: no eval, exec or compile anywhere in the library.
"""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("greybox", "fitting", "control_design")  # the folders
METHODS = ("fitting", "control_design")  # folders beside greybox/, imported as greybox.<name>


def layer(module: str) -> str:
    """core, fitting, control_design, application or cli for a dotted module name of ours."""
    parts = module.split(".")
    if parts[0] in METHODS:  # a stale top-level import name: its own layer, so that nothing may import it
        return "top-level " + parts[0]
    if len(parts) > 1 and parts[1] in METHODS:
        return parts[1]
    if len(parts) > 1 and parts[1] == "dvd":
        return "application"
    if len(parts) > 1 and parts[1] == "cli":
        return "cli"
    return "core"


ALLOWED = {
    "core": {"core"},
    "fitting": {"core", "fitting"},
    "control_design": {"core", "control_design"},
    "application": {"core", "fitting", "control_design", "application"},
    "cli": {"core", "fitting", "control_design", "application", "cli"},
}


def module_name(path: Path, root: Path = ROOT) -> str:
    """The dotted name a file imports as once installed (fitting/x.py is greybox.fitting.x)."""
    rel = path.relative_to(root).with_suffix("")
    parts = list(rel.parts)
    if parts[0] in METHODS:
        parts = ["greybox", *parts]
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imported_modules(path: Path, root: Path = ROOT) -> set[str]:
    """Every module of ours that ``path`` imports, relative imports resolved; ``from pkg import name`` counts as
    pkg.name (a submodule or a name defined in pkg, which is in pkg's layer either way)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    here = module_name(path, root)
    package = here if path.name == "__init__.py" else here.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            found |= {f"{prefix}.{alias.name}" for alias in node.names}
            found.add(prefix)
    return {m for m in found if m.split(".")[0] in PACKAGES}


def library_files():
    return sorted(p for package in PACKAGES for p in (ROOT / package).rglob("*.py"))


def test_every_layer_has_its_folder():
    assert (ROOT / "greybox" / "dvd" / "__init__.py").is_file()
    assert (ROOT / "greybox" / "cli" / "__init__.py").is_file()
    assert not (ROOT / "greybox" / "cli.py").exists()


@pytest.mark.parametrize("path", library_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_follow_the_layers(path):
    own = layer(module_name(path))
    wrong = sorted(m for m in imported_modules(path) if layer(m) not in ALLOWED[own])
    assert not wrong, f"{path.relative_to(ROOT)} ({own}) imports {wrong}"


def test_the_checker_sees_violations(tmp_path):
    # the checker itself: a core module importing the application, relatively, is caught
    assert layer("greybox.dvd.optics") == "application" and layer("greybox.rs") == "core"
    assert layer("greybox") == "core" and layer("greybox.cli.common") == "cli"
    (tmp_path / "greybox").mkdir()
    bad = tmp_path / "greybox" / "probe.py"
    bad.write_text("from .dvd import optics\nfrom greybox.fitting.paa import RLS2\nfrom . import rs\nimport fitting\n")
    assert {m for m in imported_modules(bad, tmp_path) if layer(m) != "core"} == {
        "greybox.dvd", "greybox.dvd.optics", "greybox.fitting.paa", "greybox.fitting.paa.RLS2", "fitting"}
    assert layer("greybox.fitting.paa") == "fitting" and layer("greybox.control_design") == "control_design"
    # a method module importing the other method, relatively from its installed name, is caught
    (tmp_path / "fitting").mkdir()
    probe = tmp_path / "fitting" / "probe.py"
    probe.write_text("from ..control_design import design\n")
    assert module_name(probe, tmp_path) == "greybox.fitting.probe"
    assert imported_modules(probe, tmp_path) == {"greybox.control_design", "greybox.control_design.design"}


def test_no_generic_top_level_import_names():
    # the methods are imported as greybox.fitting / greybox.control_design only: a bare `import fitting` would pick
    # up whatever else is on sys.path under that generic name
    stale = sorted(f"{p.relative_to(ROOT)}: {m}" for p in library_files() + sorted((ROOT / "tests").rglob("*.py"))
                   + sorted((ROOT / "examples").rglob("*.py")) + sorted((ROOT / "benchmarks").rglob("*.py"))
                   for m in imported_modules(p) if m.split(".")[0] in METHODS)
    assert not stale, stale


@pytest.mark.parametrize("package", ["fitting", "control_design"])
def test_methods_name_no_application(package):
    words = re.compile(r"dvd|focus|s-?curve|pick-?up|optical", re.IGNORECASE)
    for path in sorted((ROOT / package).rglob("*.py")):
        hits = [line for line in path.read_text().splitlines() if words.search(line)]
        assert not hits, f"{path.relative_to(ROOT)} names the application: {hits[0].strip()}"


def test_model_files_are_never_evaluated():
    for path in library_files():
        tree = ast.parse(path.read_text())
        calls = {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
        assert not calls & {"eval", "exec", "compile"}, path


def test_cli_modules_are_short():
    for path in sorted((ROOT / "greybox" / "cli").glob("*.py")):
        lines = len(path.read_text().splitlines())
        assert lines <= 300, f"{path.relative_to(ROOT)} has {lines} lines"


MAX_MODULE_LINES = 800  # a module one can read: past this, split it along its seams


def test_no_module_is_over_800_lines():
    long = {str(p.relative_to(ROOT)): n for p in library_files()
            if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES}
    assert not long, long


# Import cycles left for another pass, each named: a new cycle fails, and so does one of these once it is gone.
KNOWN_CYCLES: set = set()  # none: design ↔ order_design was broken by control_design.verification


def import_cycles(files, root: Path = ROOT) -> set[tuple[str, ...]]:
    """The strongly connected sets (of two or more) of the graph of every import statement, lazy ones included; a
    package's imports of its own submodules (the re-exports of an __init__) are left out."""
    graph = {module_name(p, root): imported_modules(p, root) for p in files}

    def resolve(name: str) -> str:  # `from pkg import name` counts as pkg.name: the longest prefix that is a module
        while name and name not in graph:
            name = name.rpartition(".")[0]
        return name

    edges = {a: {b for b in map(resolve, found) if b and b != a and not b.startswith(a + ".")}
             for a, found in graph.items()}
    reach = {}
    for start in edges:  # the modules reachable from each (small graph: a walk per module)
        seen, todo = set(), [start]
        while todo:
            for nxt in edges[todo.pop()] - seen:
                seen.add(nxt)
                todo.append(nxt)
        reach[start] = seen
    return {tuple(sorted({start} | {b for b in reach[start] if start in reach[b]})) for start in edges
            if start in reach[start]}


def test_no_import_cycles(tmp_path):
    assert import_cycles(library_files()) == KNOWN_CYCLES
    # the checker itself: a lazy import back is a cycle, a package importing its submodule is not
    (tmp_path / "greybox").mkdir()
    (tmp_path / "greybox" / "__init__.py").write_text("from . import a\n")
    (tmp_path / "greybox" / "a.py").write_text("from .b import x\n")
    (tmp_path / "greybox" / "b.py").write_text("def x():\n    from .a import y\n")
    files = sorted((tmp_path / "greybox").glob("*.py"))
    assert import_cycles(files, tmp_path) == {("greybox.a", "greybox.b")}
    (tmp_path / "greybox" / "b.py").write_text("import numpy\n")
    assert import_cycles(files, tmp_path) == set()
