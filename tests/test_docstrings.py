"""The public API: every package re-exports its public names with ``__all__``, and every public function, class and
method has a numpydoc docstring (in the manner of python-control's ``doctest``/docstring checks):

- functions with parameters have a ``Parameters`` section naming each of them;
- functions that return a value (annotated, not ``-> None``) have a ``Returns`` section;
- functions that raise directly have a ``Raises`` section;
- classes document their constructor's parameters (``Parameters`` or ``Attributes``);
- public signatures are annotated: every parameter and the return value.
"""

import ast
import importlib
import importlib.util
import inspect
import textwrap

import pytest

PACKAGES = ("greybox", "greybox.fitting", "greybox.control_design", "greybox.dvd", "greybox.dvd.procedures")


def public_objects():
    seen = set()
    for name in PACKAGES:
        package = importlib.import_module(name)
        assert hasattr(package, "__all__") and package.__all__, f"{name} has no __all__"
        for attr in package.__all__:
            if inspect.ismodule(getattr(package, attr, None)) or importlib.util.find_spec(f"{name}.{attr}") is not None:
                continue  # a subpackage named in __all__ (checked under its own name)
            obj = getattr(package, attr)
            if (inspect.isfunction(obj) or inspect.isclass(obj)) and id(obj) not in seen:
                seen.add(id(obj))
                yield f"{name}.{attr}", obj


def section(doc: str, title: str) -> str:
    """The text of a numpydoc section, '' when absent."""
    lines = doc.splitlines()
    for i, line in enumerate(lines[:-1]):
        if line.strip() == title and set(lines[i + 1].strip()) == {"-"}:
            body = []
            for nxt, under in zip(lines[i + 2:], lines[i + 3:] + [""]):
                if under.strip() and set(under.strip()) == {"-"}:
                    break
                body.append(nxt)
            return "\n".join(body)
    return ""


def documented_names(text: str) -> set[str]:
    names = set()
    for line in text.splitlines():
        if line and not line.startswith((" ", "\t")) and (":" in line or line.strip().isidentifier()):
            head = line.split(":")[0]
            names |= {n.strip().lstrip("*") for n in head.split(",")}
    return names


def parameters(func) -> list[str]:
    sig = inspect.signature(func)
    return [p.name for p in sig.parameters.values()
            if p.name not in ("self", "cls") and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]


def raises_directly(func) -> bool:
    try:
        source = textwrap.dedent(inspect.getsource(func))
    except (OSError, TypeError):
        return False
    tree = ast.parse(source).body[0]

    def walk(node):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
                continue
            if isinstance(child, ast.Raise) and child.exc is not None:
                return True
            if walk(child):
                return True
        return False

    return walk(tree)


def check_function(name: str, func) -> list[str]:
    doc = inspect.getdoc(func) or ""
    problems = []
    if not doc:
        return [f"{name}: no docstring"]
    params = parameters(func)
    if params:
        documented = documented_names(section(doc, "Parameters"))
        missing = [p for p in params if p not in documented]
        if missing:
            problems.append(f"{name}: parameters not documented: {', '.join(missing)}")
    unannotated = [p.name for p in inspect.signature(func).parameters.values()
                   if p.name in params and p.annotation is inspect.Parameter.empty]
    if unannotated:
        problems.append(f"{name}: parameters without a type hint: {', '.join(unannotated)}")
    ret = inspect.signature(func).return_annotation
    if ret is inspect.Signature.empty:
        problems.append(f"{name}: no return annotation")
    elif ret not in (None, "None") and not section(doc, "Returns"):
        problems.append(f"{name}: no Returns section")
    if raises_directly(func) and not section(doc, "Raises"):
        problems.append(f"{name}: raises but has no Raises section")
    return problems


def check_class(name: str, cls) -> list[str]:
    doc = inspect.getdoc(cls) or ""
    if not doc or cls.__doc__ is None:
        return [f"{name}: no docstring"]
    problems = []
    init = cls.__init__
    if init is not object.__init__ and "__init__" in {k for c in cls.__mro__ if c is not object for k in vars(c)}:
        params = parameters(init)
        unannotated = [p.name for p in inspect.signature(init).parameters.values()
                       if p.name in params and p.annotation is inspect.Parameter.empty]
        if unannotated:
            problems.append(f"{name}: constructor parameters without a type hint: {', '.join(unannotated)}")
        documented = documented_names(section(doc, "Parameters")) | documented_names(section(doc, "Attributes"))
        missing = [p for p in params if p not in documented]
        if missing:
            problems.append(f"{name}: constructor parameters not documented: {', '.join(missing)}")
    for attr, member in vars(cls).items():
        if attr.startswith("_"):
            continue
        target = member.fget if isinstance(member, property) else getattr(member, "__func__", member)
        if inspect.isfunction(target) and not inspect.getdoc(target):
            problems.append(f"{name}.{attr}: no docstring")
    return problems


@pytest.mark.parametrize("name, obj", list(public_objects()), ids=lambda v: v if isinstance(v, str) else "")
def test_numpydoc(name, obj):
    problems = check_class(name, obj) if inspect.isclass(obj) else check_function(name, obj)
    assert not problems, "; ".join(problems)


def test_the_checker_finds_gaps():
    def undocumented(a, b: int) -> int:
        """Adds.

        Parameters
        ----------
        a : int
            A number.
        """
        raise ValueError(a + b)

    problems = check_function("undocumented", undocumented)
    assert any("b" in p for p in problems) and any("Returns" in p for p in problems)
    assert any("type hint: a" in p for p in problems)
    assert any("Raises" in p for p in problems)
