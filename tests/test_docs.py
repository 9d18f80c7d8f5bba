"""The documentation site (docs/): the API reference covers every public name, the CLI reference every subcommand
(as its --help prints it), and the site builds with warnings as errors, gallery included."""

import argparse
import contextlib
import importlib
import io
import pkgutil
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

pytest.importorskip("sphinx")
pytest.importorskip("myst_parser")
pytest.importorskip("numpydoc")
pytest.importorskip("pydata_sphinx_theme")

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
sys.path.insert(0, str(DOCS / "_ext"))

import greybox_api  # noqa: E402
import greybox_cli  # noqa: E402

from greybox.cli import build_parser  # noqa: E402


def expected_modules() -> set[str]:
    """The public modules, found without the extension: the packages pyproject.toml installs (greybox.cli only as
    the entry point) and their non-private modules."""
    packages = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    out = {"greybox.cli"}
    for package in packages:
        if package == "greybox.cli":
            continue
        module = importlib.import_module(package)
        out.add(package)
        out |= {f"{package}.{m.name}" for m in pkgutil.iter_modules(module.__path__)
                if not m.ispkg and not m.name.startswith("_")}
    return out


def expected_names() -> list[tuple[str, str]]:
    return [(m, n) for m in sorted(expected_modules()) for n in importlib.import_module(m).__all__]


def test_api_walk_finds_every_public_module():
    assert set(greybox_api.public_modules()) == expected_modules()


def test_every_public_name_is_in_the_api_reference(tmp_path):
    """Every (module, name) of every __all__ is in its module's generated page, and what it links to has an entry
    (autodoc or py:data directive) on the page of the module where it is defined."""
    pages = greybox_api.write_pages(tmp_path)
    text = {m: (tmp_path / greybox_api.API_DIR / f"{m}.rst").read_text() for m in pages}
    names = expected_names()
    assert len(names) > 100
    found = 0
    for module, name in names:
        obj = getattr(importlib.import_module(module), name)
        row = re.search(rf":py:(obj|mod):`{re.escape(name)} <([\w.]+)>`", text[module])
        assert row, f"{module}.{name} is not in the table of {module}'s page"
        target = row.group(2)
        if row.group(1) == "mod":
            assert target == obj.__name__ and target in text, f"{module}.{name}: no page for module {target}"
        else:
            home, _, short = target.rpartition(".")
            assert getattr(importlib.import_module(home), short) is obj, f"{module}.{name} links to {target}"
            entry = re.search(rf"^\.\. (autoclass|autofunction|autoexception):: {re.escape(target)}$", text[home], re.M) \
                or re.search(rf"^\.\. py:data:: {re.escape(short)}\n   :module: {re.escape(home)}$", text[home], re.M)
            assert entry, f"{module}.{name}: {target} has no entry on {home}'s page"
        found += 1
    assert found == len(names) == sum(len(v) for v in pages.values())


def _walk(parser: argparse.ArgumentParser, words=()):
    """Every subcommand, found with argparse's own structures: nested subparsers, and the fixed choices of a
    subcommand's first positional argument (``case-study dvd``)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield (*words, name), sub
                first = next((a for a in sub._actions if not a.option_strings), None)
                if first is not None and first.choices and not isinstance(first, argparse._SubParsersAction):
                    for choice in first.choices:
                        yield (*words, name, choice), None
                yield from _walk(sub, (*words, name))


def _help(words, monkeypatch) -> str:
    """What ``greybox WORDS --help`` prints on an 80-column terminal."""
    monkeypatch.setenv("COLUMNS", "80")
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as stop:
        build_parser().parse_args([*words, "--help"])
    assert stop.value.code == 0
    return out.getvalue()


def test_every_subcommand_is_in_the_cli_reference(monkeypatch):
    sections = {s["ids"][0]: s for s in greybox_cli.reference_nodes()}
    commands = list(_walk(build_parser()))
    assert len(commands) >= 10
    top = sections["cli-greybox"].astext()
    assert _help([], monkeypatch).strip() in top
    for words, sub in commands:
        if sub is None:  # a form: listed under its subcommand
            parent = sections["cli-" + "-".join(words[:-1])].astext()
            assert "greybox " + " ".join(words) in parent, words
            continue
        section = sections.get("cli-" + "-".join(words))
        assert section is not None, f"greybox {' '.join(words)} has no section"
        assert section.astext().splitlines()[0] == "greybox " + " ".join(words)
        assert _help(list(words), monkeypatch).strip() in section.astext(), f"greybox {' '.join(words)} --help differs"


def test_cli_page_keeps_its_convention_text_and_the_generated_reference():
    text = (DOCS / "cli.md").read_text()
    assert text.startswith("# The `greybox` command line: one convention")
    assert text.index("## Exit codes") < text.index("```{greybox-cli}")


@pytest.mark.slow
def test_site_builds_without_warnings(tmp_path):
    out = tmp_path / "html"
    proc = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", str(DOCS),
                           str(out)], cwd=ROOT, capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-5000:]
    assert "WARNING" not in proc.stderr and "ERROR" not in proc.stderr, proc.stderr[-5000:]
    for page in ("index.html", "api.html", "cli.html", "auto_examples/index.html", "api/greybox.rs.html"):
        assert (out / page).is_file(), page

    # the inventory has every public name (re-exports as aliases of the entry where the name is defined)
    from sphinx.util.inventory import InventoryFile

    with open(out / "objects.inv", "rb") as f:
        inventory = InventoryFile.load(f, "", lambda base, uri: uri)
    data = inventory.data if hasattr(inventory, "data") else inventory
    known = {name for kind, entries in data.items() if kind.startswith("py:") for name in entries}
    names = expected_names()
    assert len(names) > 100
    assert [f"{m}.{n}" for m, n in names if f"{m}.{n}" not in known] == []

    cli = (out / "cli.html").read_text()
    for words, _ in _walk(build_parser()):
        assert "greybox " + " ".join(words) in cli

    # the gallery ran: an executed example's figure is on the gallery index and on its page, which says exit 0
    index = (out / "auto_examples" / "index.html").read_text()
    assert re.search(r'<img[^>]+src="[^"]*_images/seed_2_5\.png"', index), "no executed figure on the gallery index"
    page = (out / "auto_examples" / "seed_2_5.html").read_text()
    assert "exit 0" in page and "_images/seed_2_5.png" in page
    assert (out / "_images" / "seed_2_5.png").stat().st_size > 10_000
    for script in (ROOT / "examples").glob("*.py"):
        assert (out / "auto_examples" / f"{script.stem}.html").is_file(), script.name


def test_cli_page_names_every_subcommand():
    from greybox.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    text = (DOCS / "cli.md").read_text()
    sentence = " ".join(text[text.index("Every subcommand ("):].split(")")[0].split())
    listed = re.findall(r"`([a-z-]+)`", sentence)
    assert sorted(listed) == sorted(sub.choices), f"docs/cli.md's first sentence lists {listed}"
