"""The API reference, generated at build time from every ``__all__`` of the public modules.

One page per module (docs/api/<module>.rst, written when the build starts, never committed): the module's docstring,
a table of every name in its ``__all__``, and the full entry (autodoc + numpydoc) of each name the module defines.
A name that a module re-exports (``greybox.simulate_closed_loop`` is ``greybox.simulation.simulate_closed_loop``) is
documented once, where it is defined; the re-exporting module's table links there, and the re-exported name is
registered as an alias of that entry, so ``:py:obj:`greybox.simulate_closed_loop``` and the objects.inv inventory
know it too. A name of an ``__all__`` that ends up without an entry is a build warning (an error under ``-W``).

The module walk (:func:`public_modules`) and the name table (:func:`api_names`) are used by tests/test_docs.py too.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import pkgutil
import re
import sys
from dataclasses import dataclass
from pathlib import Path

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective
from sphinx.util.nodes import nested_parse_with_titles

logger = logging.getLogger(__name__)

#: The public packages: each one and its (non-private) submodules are documented.
PACKAGES = ("greybox", "greybox.fitting", "greybox.control_design", "greybox.dvd", "greybox.dvd.procedures")
#: Packages of which only the package's own ``__all__`` is documented (the command line's entry point).
ENTRY_POINTS = ("greybox.cli",)
API_DIR = "api"


def public_modules() -> list[str]:
    """Every documented module: each package of :data:`PACKAGES`, then its modules (not subpackages), sorted; then
    :data:`ENTRY_POINTS`."""
    out = []
    for package in PACKAGES:
        module = importlib.import_module(package)
        out.append(package)
        out += sorted(f"{package}.{info.name}" for info in pkgutil.iter_modules(module.__path__)
                      if not info.ispkg and not info.name.startswith("_"))
    return out + list(ENTRY_POINTS)


def _imports(modname: str) -> dict[str, tuple[str, str]]:
    """``{local name: (module, name there)}`` for every ``from X import name [as local]`` of the module's source."""
    module = sys.modules[modname]
    path = getattr(module, "__file__", None)
    if not path:
        return {}
    tree = ast.parse(Path(path).read_text(encoding="utf-8"))
    base = modname if Path(path).name == "__init__.py" else modname.rpartition(".")[0]
    out = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                parts = base.split(".")
                root = ".".join(parts[: len(parts) - (node.level - 1)])
                source = f"{root}.{node.module}" if node.module else root
            else:
                source = node.module or ""
            for alias in node.names:
                out[alias.asname or alias.name] = (source, alias.name)
    return out


def _kind(obj) -> str:
    if inspect.ismodule(obj):
        return "module"
    if inspect.isclass(obj):
        return "exception" if issubclass(obj, BaseException) else "class"
    if inspect.isroutine(obj):
        return "function"
    return "data"


@dataclass(frozen=True)
class Name:
    """One name of one module's ``__all__`` and where it is documented (``home``.``home_name``)."""

    module: str
    name: str
    kind: str
    home: str
    home_name: str

    @property
    def full(self) -> str:
        return f"{self.module}.{self.name}"

    @property
    def target(self) -> str:
        return self.home if self.kind == "module" else f"{self.home}.{self.home_name}"

    @property
    def defined_here(self) -> bool:
        return self.kind != "module" and (self.home, self.home_name) == (self.module, self.name)


def api_names(modules: list[str] | None = None) -> list[Name]:
    """Every (module, name) of every ``__all__`` of :func:`public_modules`, each with the module where it is
    documented: a function's or class's own ``__module__`` when that module exports it under its own name, else
    the module it is imported from (followed through re-exports), else the module itself."""
    modules = public_modules() if modules is None else modules
    exported = {m: list(importlib.import_module(m).__all__) for m in modules}
    imports: dict[str, dict[str, tuple[str, str]]] = {}

    def home(modname: str, name: str, depth: int = 0) -> tuple[str, str]:
        obj = getattr(sys.modules[modname], name)
        owner, own_name = getattr(obj, "__module__", None), getattr(obj, "__name__", None)
        if (inspect.isclass(obj) or inspect.isroutine(obj)) and owner in exported and own_name in exported[owner] \
                and getattr(sys.modules[owner], own_name) is obj:
            return owner, own_name
        if modname not in imports:
            imports[modname] = _imports(modname)
        source = imports[modname].get(name)
        if source and source[0] in exported and source[1] in exported[source[0]] and depth < 10 \
                and getattr(sys.modules[source[0]], source[1]) is obj:
            return home(*source, depth + 1)
        return modname, name

    out = []
    for modname, names in exported.items():
        module = sys.modules[modname]
        for name in names:
            obj = getattr(module, name)
            kind = _kind(obj)
            if kind == "module":
                out.append(Name(modname, name, kind, obj.__name__, ""))
            else:
                out.append(Name(modname, name, kind, *home(modname, name)))
    return out


def _summary(obj, modname: str, name: str, kind: str) -> str:
    """The first sentence of the docstring (its first paragraph if cutting it would break inline markup)."""
    if kind == "data":
        doc = "\n".join(_attr_doc(modname, name))
        value = repr(obj)
        if not doc.strip() and len(value) <= 60:
            return f"``{value}``"
    else:
        doc = inspect.getdoc(obj) or ""
    paragraph = " ".join(doc.strip().split("\n\n")[0].split())
    match = re.match(r"(.+?\.)(\s|$)", paragraph)
    if match:
        first = match.group(1)
        if first.count("``") % 2 == 0 and first.count("`") % 2 == 0 and first.count("*") % 2 == 0 \
                and first.count("(") == first.count(")"):
            return first
    return paragraph


_ATTR_DOCS: dict[str, dict] = {}


def _attr_doc(modname: str, name: str) -> list[str]:
    """A module constant's ``#:`` comment (or the docstring below it), as Sphinx's analyser finds it."""
    from sphinx.pycode import ModuleAnalyzer

    if modname not in _ATTR_DOCS:
        try:
            _ATTR_DOCS[modname] = ModuleAnalyzer.for_module(modname).find_attr_docs()
        except Exception:  # a module without readable source
            _ATTR_DOCS[modname] = {}
    return list(_ATTR_DOCS[modname].get(("", name), []))


def _cell(text: str) -> str:
    return escape_text(text.replace("\n", " ")) or " "


# The docstrings are numpydoc written for reading as plain text too: |x| is a modulus, not a reST substitution, and
# *.csv a glob, not the start of an emphasis. Outside inline literals, roles and literal blocks, those characters are
# escaped before numpydoc and docutils see them.
_INLINE = re.compile(r"(``.+?``|:[\w:.+-]+:`[^`]*`|`[^`]*`_{0,2})")


def escape_text(line: str) -> str:
    """``|`` and a glob's ``*`` escaped outside inline literals and roles."""
    parts = _INLINE.split(line)
    for i in range(0, len(parts), 2):
        parts[i] = re.sub(r"(?<!\\)\|", r"\\|", parts[i])
        parts[i] = re.sub(r"(?<![\\\w*])\*(?=[.\w]*\.\w)", r"\\*", parts[i])
    return "".join(parts)


def escape_docstring(lines: list[str]) -> list[str]:
    """:func:`escape_text` on every line of a docstring but those of literal blocks (after ``::``) and doctests."""
    out, literal = [], None
    for line in lines:
        stripped = line.lstrip()
        indent = len(line) - len(stripped)
        if literal is not None and (not stripped or indent > literal):
            out.append(line)
            continue
        literal = None
        out.append(line if stripped.startswith(">>>") else escape_text(line))
        if line.rstrip().endswith("::"):
            literal = indent
    return out


def _process_docstring(app, what, name, obj, options, lines):
    lines[:] = escape_docstring(lines)


def module_page(modname: str, names: list[Name]) -> str:
    """The reST source of one module's page."""
    module = sys.modules[modname]
    title = f"``{modname}``"
    lines = [f".. This page is generated by docs/_ext/greybox_api.py from {modname}.__all__: do not edit.", "",
             title, "=" * len(title), "", f".. automodule:: {modname}", "   :no-members:", "",
             f"``{modname}.__all__`` has {len(names)} name{'s' * (len(names) != 1)}.", ""]
    if names:
        lines += [".. list-table::", "   :header-rows: 1", "   :widths: 24 22 54", "   :class: api-table", "", "   * - name", "     - kind",
                  "     - summary"]
        for n in names:
            obj = getattr(module, n.name)
            if n.kind == "module":
                link, kind = f":py:mod:`{n.name} <{n.target}>`", "module"
                summary = _summary(obj, modname, n.name, n.kind)
            else:
                link, kind = f":py:obj:`{n.name} <{n.target}>`", n.kind
                summary = _summary(obj, n.home, n.home_name, n.kind)
                if not n.defined_here:
                    kind += f" (from :py:mod:`{n.home}`)" if n.home_name == n.name else \
                        f" (``{n.home}.{n.home_name}``)"
            lines += [f"   * - {link}", f"     - {kind}", f"     - {_cell(summary)}"]
        lines.append("")
    own = [n for n in names if n.defined_here]
    if own:
        lines += ["Reference", "---------", ""]
    for n in own:
        obj = getattr(module, n.name)
        if n.kind == "class":
            lines += [f".. autoclass:: {n.full}", "   :members:", "   :show-inheritance:", ""]
        elif n.kind == "exception":
            lines += [f".. autoexception:: {n.full}", "   :members:", "   :show-inheritance:", ""]
        elif n.kind == "function":
            lines += [f".. autofunction:: {n.full}", ""]
        else:
            value = repr(obj)
            lines += [f".. py:data:: {n.name}", f"   :module: {modname}", f"   :type: {type(obj).__name__}"]
            if len(value) <= 120 and "\n" not in value:
                lines.append(f"   :value: {value}")
            lines.append("")
            lines += [f"   {line}" if line else "" for line in escape_docstring(_attr_doc(modname, n.name))]
            lines.append("")
    return "\n".join(lines) + "\n"


def _group(package: str, modules: list[str]) -> list[str]:
    """The modules listed under one package's heading of the API index: the package and its own modules."""
    if package in ENTRY_POINTS:
        return [package]
    others = [p for p in PACKAGES + ENTRY_POINTS if p != package and p.startswith(package + ".")]
    return [m for m in modules if (m == package or m.startswith(package + "."))
            and not any(m == o or m.startswith(o + ".") for o in others)]


def write_pages(srcdir: Path) -> dict[str, list[Name]]:
    """Write docs/api/<module>.rst for every public module (only the files whose text changed, so that an
    incremental build rereads only those) and remove pages of modules that are gone."""
    modules = public_modules()
    names = api_names(modules)
    by_module = {m: [n for n in names if n.module == m] for m in modules}
    folder = srcdir / API_DIR
    folder.mkdir(exist_ok=True)
    wanted = set()
    for modname in modules:
        path = folder / f"{modname}.rst"
        wanted.add(path.name)
        text = module_page(modname, by_module[modname])
        if not path.exists() or path.read_text(encoding="utf-8") != text:
            path.write_text(text, encoding="utf-8")
    for path in folder.glob("*.rst"):
        if path.name not in wanted:
            path.unlink()
    return by_module


class ApiIndex(SphinxDirective):
    """``.. greybox-api-index:: PACKAGE``: a table of the package's documented modules (name, first line of the
    docstring, number of public names) and their toctree."""

    required_arguments = 1
    has_content = False

    def run(self):
        package = self.arguments[0]
        by_module = self.env.greybox_api_modules
        modules = _group(package, list(by_module))
        if not modules:
            raise self.error(f"greybox-api-index: no documented module under {package}")
        rst = [".. list-table::", "   :header-rows: 1", "   :widths: 30 60 10", "   :class: api-table", "", "   * - module", "     - summary",
               "     - names"]
        for m in modules:
            doc = inspect.getdoc(sys.modules[m]) or ""
            rst += [f"   * - :doc:`{m} <{API_DIR}/{m}>`", f"     - {_cell(_summary(sys.modules[m], m, '', 'module'))}"
                    if doc else "     - ", f"     - {len(by_module[m])}"]
        rst += ["", ".. toctree::", "   :hidden:", ""] + [f"   {API_DIR}/{m}" for m in modules] + [""]
        node = nodes.container()
        nested_parse_with_titles(self.state, StringList(rst, source=self.get_source_info()[0]), node)
        return node.children


def _generate(app):
    app.env.greybox_api_modules = write_pages(Path(app.srcdir))
    app.env.greybox_api_names = [n for ns in app.env.greybox_api_modules.values() for n in ns]


def _register_aliases(app, env):
    """After every page is read: each re-exported name becomes an alias of the entry where it is documented, and a
    name without an entry is a warning."""
    from sphinx.domains.python import ObjectEntry

    domain = env.get_domain("py")
    for n in getattr(env, "greybox_api_names", []):
        if n.kind == "module":
            if n.target not in domain.modules:
                logger.warning(f"API reference: {n.full} (module {n.target}) has no page")
            continue
        entry = domain.objects.get(n.target)
        if entry is None:
            logger.warning(f"API reference: {n.full} ({n.target}) has no entry")
        elif n.full not in domain.objects:
            domain.objects[n.full] = ObjectEntry(entry.docname, entry.node_id, entry.objtype, True)


def setup(app):
    app.connect("builder-inited", _generate)
    app.connect("autodoc-process-docstring", _process_docstring, priority=400)
    app.connect("env-updated", lambda app, env: _register_aliases(app, env) or [])
    app.add_directive("greybox-api-index", ApiIndex)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
