"""The package's import structure, read from its source (no import executed):

- no module imports another module's private (``_``) names, and no module outside a package
  imports that package's private modules; the root toolbox modules (``torchpromp/_validation.py``,
  ``_progress.py``, ...) are shared by all and exempt;
- no import cycle between modules, lazy imports inside functions included (``if TYPE_CHECKING:``
  blocks are not run and are left out).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "torchpromp"

# (importing module, imported module, name or None for a private module) that are known and
# being removed elsewhere. The lead removes an entry when its fix is merged.
ALLOWED_PRIVATE: set[tuple[str, str, str | None]] = set()  # (module, target, name): none


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules(root: Path = PACKAGE) -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(root.rglob("*.py"))}


def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _is_toolbox(module: str, root: str) -> bool:
    """A private module directly under the root package (``torchpromp._validation``)."""
    parts = module.split(".")
    return len(parts) == 2 and parts[0] == root and _is_private(parts[1])


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    skipped: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skipped.update(id(child) for stmt in node.body for child in ast.walk(stmt))
    return skipped


def _imports(module: str, path: Path, modules: dict[str, Path]):
    """Yield ``(line, imported module, imported name or None)`` for every import in ``path``,
    at any depth; a ``from X import y`` of a submodule ``X.y`` yields ``(line, "X.y", None)``.
    Attribute reads ``alias._name`` of an imported module yield ``(line, module, "_name")``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skipped = _type_checking_nodes(tree)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    root = module.split(".")[0]
    aliases: dict[str, str] = {}
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == root:
                    if alias.asname:
                        aliases[alias.asname] = alias.name
                    yield node.lineno, alias.name, None
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            if source.split(".")[0] != root:
                continue
            for alias in node.names:
                if f"{source}.{alias.name}" in modules:
                    aliases[alias.asname or alias.name] = f"{source}.{alias.name}"
                    yield node.lineno, f"{source}.{alias.name}", None
                else:
                    yield node.lineno, source, alias.name
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in aliases
            and _is_private(node.attr)
            and id(node) not in skipped
        ):
            yield node.lineno, aliases[node.value.id], node.attr


def private_crossings(modules: dict[str, Path]) -> list[tuple[str, int, str, str | None]]:
    """``(module, line, imported module, private name or None)`` of every private crossing."""
    found = []
    for module, path in modules.items():
        root = module.split(".")[0]
        for line, target, name in _imports(module, path, modules):
            if _is_toolbox(target, root) or target == module:
                continue
            if name is not None and _is_private(name):
                found.append((module, line, target, name))
                continue
            # a private module is shared inside the package that holds it, and only there
            parts = target.split(".")
            for depth, part in enumerate(parts):
                owner = ".".join(parts[:depth])
                if _is_private(part) and not (module == owner or module.startswith(owner + ".")):
                    found.append((module, line, target, None))
                    break
    return found


def import_cycles(modules: dict[str, Path]) -> list[list[str]]:
    """The strongly connected components (Tarjan) of more than one module of the import graph."""
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for module, path in modules.items():
        for _, target, _ in _imports(module, path, modules):
            if target in modules and target != module:
                graph[module].add(target)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for succ in sorted(graph[node]):
            if succ not in index:
                visit(succ)
                low[node] = min(low[node], low[succ])
            elif succ in on_stack:
                low[node] = min(low[node], index[succ])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                components.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return components


def test_no_private_name_crosses_modules():
    modules = _modules()
    found = sorted(
        {c for c in private_crossings(modules) if (c[0], c[2], c[3]) not in ALLOWED_PRIVATE}
    )
    assert not found, (
        "private imports across modules (make the name public where it belongs):\n"
        + "\n".join(
            f"  {m}:{line} imports {target}{'.' + name if name else ''}"
            for m, line, target, name in found
        )
    )


def test_allow_list_is_still_needed():
    """An entry whose crossing is gone must leave the list (it would hide a new one)."""
    present = {(c[0], c[2], c[3]) for c in private_crossings(_modules())}
    assert ALLOWED_PRIVATE <= present, (
        f"remove from ALLOWED_PRIVATE: {sorted(ALLOWED_PRIVATE - present)}"
    )


def test_no_import_cycles():
    cycles = import_cycles(_modules())
    assert not cycles, "import cycles (lazy imports included):\n" + "\n".join(
        "  " + " <-> ".join(c) for c in cycles
    )


@pytest.fixture()
def toy(tmp_path):
    """A package ``pkg`` written to ``tmp_path``; returns a function adding a file to it."""
    (tmp_path / "pkg").mkdir()

    def write(name: str, text: str = "") -> dict[str, Path]:
        path = tmp_path / "pkg" / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        return {_toy_name(p, tmp_path): p for p in sorted((tmp_path / "pkg").rglob("*.py"))}

    return write


def _toy_name(path: Path, root: Path) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def test_the_checks_see_lazy_cycles_and_private_names(toy):
    """The checks themselves: a lazy cycle, a private name, a private module and an attribute
    read are found; the toolbox, a package's own private module and TYPE_CHECKING are not."""
    toy("__init__.py")
    toy("_tool.py", "def _shared(): pass\n")
    toy("sub/__init__.py")
    toy("sub/_impl.py", "X = 1\n")
    toy(
        "sub/a.py",
        "from ._impl import X\nfrom .._tool import _shared\ndef f():\n    from .b import g\n",
    )
    toy(
        "sub/b.py",
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from ..c import _hidden\n"
        "def g():\n    from . import a\n    return a._secret\n",
    )
    modules = toy("c.py", "from .sub.a import _private\nfrom .sub import _impl\n_hidden = 1\n")

    found = {(m, t, n) for m, _, t, n in private_crossings(modules)}
    assert found == {
        ("pkg.c", "pkg.sub.a", "_private"),
        ("pkg.c", "pkg.sub._impl", None),
        ("pkg.sub.b", "pkg.sub.a", "_secret"),
    }
    assert import_cycles(modules) == [["pkg.sub.a", "pkg.sub.b"]]


# ------------------------------------------------------------------ no robot below sim/ and experiments/
#: Literals that name the paper's Panda: its block names and its step count.
ROBOT_LITERALS = ("robot", "object", 639)
#: The packages where a robot may be named.
ROBOT_PACKAGES = ("sim", "experiments")
#: (module, literal) that are known: the teaching task file's key ``robot``, which is the name of
#: the field ``Task.robot`` it fills (``tp.Task(robot=...)``), not a block name.
ALLOWED_ROBOT_LITERALS: set[tuple[str, object]] = {
    ("torchpromp.teach", "robot"),
}


def _docstring_nodes(tree: ast.AST) -> set[int]:
    """The string constants that are docstrings (first statement of a module, class or function)."""
    found: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                found.add(id(body[0].value))
        # attribute docstrings (a bare string after an assignment, as Sphinx reads them)
        if hasattr(node, "body") and isinstance(node.body, list):
            for prev, stmt in zip(node.body, node.body[1:]):
                if (
                    isinstance(prev, (ast.Assign, ast.AnnAssign))
                    and isinstance(stmt, ast.Expr)
                    and isinstance(stmt.value, ast.Constant)
                    and isinstance(stmt.value.value, str)
                ):
                    found.add(id(stmt.value))
    return found


def robot_literals(modules: dict[str, Path], root: str = "torchpromp"):
    """``(module, line, value)`` of every code constant in :data:`ROBOT_LITERALS` (docstrings
    aside) in the modules outside ``root.sim`` and ``root.experiments``."""
    for module, path in modules.items():
        parts = module.split(".")
        if parts[0] == root and len(parts) > 1 and parts[1] in ROBOT_PACKAGES:
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        docs = _docstring_nodes(tree)
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Constant)
                and id(node) not in docs
                and type(node.value) in (str, int)
                and node.value in ROBOT_LITERALS
            ):
                yield module, node.lineno, node.value


def test_no_robot_below_sim_and_experiments():
    found = [f for f in robot_literals(_modules()) if (f[0], f[2]) not in ALLOWED_ROBOT_LITERALS]
    assert not found, (
        "robot literals outside torchpromp/sim and torchpromp/experiments:\n"
        + "\n".join(f"  {m}:{line}: {value!r}" for m, line, value in found)
    )


def test_the_robot_check_sees_code_not_docstrings(toy):
    toy("__init__.py", '"""A "robot" in a docstring is fine."""\n')
    toy("sim/__init__.py", 'BLOCKS = {"robot": 7, "object": 3}\nN = 639\n')
    toy("experiments/run.py", "N = 639\n")
    modules = toy(
        "model.py",
        '"""Docs: robot."""\ndef f(block="object"):\n    """robot"""\n'
        '    return 639\nX = 1\n"""the attribute\'s docstring: robot"""\n',
    )
    assert sorted((m, repr(v)) for m, _, v in robot_literals(modules, "pkg")) == [
        ("pkg.model", "'object'"),
        ("pkg.model", "639"),
    ]
