"""The house rules of ARCHITECTURE.md, checked on the source: one-way imports, no cycles,
no import inside a function without its reason."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "nasfm"

#: The chain of folders: a module may import from its own folder, from folders before it and
#: from the foundations. Top-level adapters (bench, teleop, gym, cli) may import anything.
CHAIN = ("world", "sim", "perception", "control", "episodes", "learn", "people", "evaluation",
         "report", "pipeline")  # fmt: skip
FOUNDATIONS = {"config", "stages", "io_utils", "loaders", "noise", "intervals", "_threads", "data",
               "__init__"}  # fmt: skip
ADAPTERS = {"bench", "teleop", "gym", "gym_vector", "cli", "deploy"}


def _module(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path) -> list[tuple[str, int, bool]]:
    """(imported nasfm module, line, at module level) for every import of a file."""
    tree = ast.parse(path.read_text(), str(path))
    pkg = _module(path).split(".")
    if path.name != "__init__.py":
        pkg = pkg[:-1]
    top = {id(n) for n in tree.body}
    for node in tree.body:  # `if TYPE_CHECKING:` / try blocks at the top level count as top
        if isinstance(node, ast.If | ast.Try):
            top |= {id(n) for n in ast.walk(node)}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg[: len(pkg) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            names = [mod] + [f"{mod}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        for name in names:
            if name == "nasfm" or name.startswith("nasfm."):
                out.append((name, node.lineno, id(node) in top))
    return out


def _files() -> list[Path]:
    return sorted(SRC.rglob("*.py"))


def _known_modules() -> set[str]:
    return {_module(p) for p in _files()}


def _resolve(name: str, known: set[str]) -> str | None:
    """The module an import names (``pkg.mod.attr`` -> ``pkg.mod``), or None if not ours."""
    while name and name not in known:
        name = name.rpartition(".")[0]
    return name or None


def _folder(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def test_imports_flow_one_way():
    order = {f: i for i, f in enumerate(CHAIN)}
    known = _known_modules()
    bad = []
    for path in _files():
        here = _folder(_module(path))
        if here in ADAPTERS or here in FOUNDATIONS and here != "__init__":
            if here in FOUNDATIONS:  # foundations import only foundations
                for name, line, _ in _imports(path):
                    mod = _resolve(name, known)
                    if mod and _folder(mod) not in FOUNDATIONS:
                        bad.append(f"{path.relative_to(SRC)}:{line}: foundation imports {mod}")
            continue
        if here not in order:
            continue
        for name, line, _ in _imports(path):
            mod = _resolve(name, known)
            if mod is None:
                continue
            there = _folder(mod)
            if there in FOUNDATIONS or there == here:
                continue
            if there in ADAPTERS or order.get(there, -1) > order[here]:
                bad.append(f"{path.relative_to(SRC)}:{line}: {here}/ imports {mod}")
    bad = sorted(set(bad))
    assert not bad, "imports against the chain of ARCHITECTURE.md:\n" + "\n".join(bad)


def test_no_import_cycles():
    known = _known_modules()
    graph: dict[str, set[str]] = {m: set() for m in known}
    for path in _files():
        me = _module(path)
        for name, _, at_top in _imports(path):
            mod = _resolve(name, known)
            if at_top and mod and mod != me and not me.startswith(mod + "."):
                graph[me].add(mod)
    # a package's __init__ re-exporting its own submodules is no cycle
    for m in graph:
        graph[m] = {d for d in graph[m] if not d.startswith(m + ".")}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                cycle = stack[stack.index(d) :] + [d]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def _unexplained_imports(path: Path) -> list[str]:
    """Imports inside functions with no comment on their line or the three lines above."""
    lines = path.read_text().splitlines()
    tree = ast.parse("\n".join(lines), str(path))
    bad = []
    for fn in ast.walk(tree):
        if not isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        for node in ast.walk(fn):
            if isinstance(node, ast.Import | ast.ImportFrom):
                near = lines[max(0, node.lineno - 4) : node.end_lineno]
                if not any("#" in line for line in near):
                    bad.append(f"{path.relative_to(SRC)}:{node.lineno}: {ast.unparse(node)}")
    return bad


def test_imports_inside_functions_say_why():
    """An import is hidden in a function only to keep an optional dependency optional (or, in
    cli/, to keep ``nasfm --help`` fast and a command whose extra is missing failing alone):
    a comment beside it says which."""
    bad = []
    for path in _files():
        if path.relative_to(SRC).parts[0] != "cli":
            bad += _unexplained_imports(path)
    assert not bad, "imports inside functions without a reason:\n" + "\n".join(bad)


def test_the_import_checker_sees_a_hidden_import(tmp_path, monkeypatch):
    (tmp_path / "m.py").write_text("def f():\n    import json\n\n\ndef g():\n"
                                   "    import yaml  # pyyaml: optional\n")  # fmt: skip
    monkeypatch.setattr(sys.modules[__name__], "SRC", tmp_path)
    assert _unexplained_imports(tmp_path / "m.py") == ["m.py:2: import json"]


def test_the_checker_sees_a_cycle(tmp_path, monkeypatch):
    """The cycle check is no test that cannot fail: a made-up package with a cycle fails it."""
    pkg = tmp_path / "nasfm"
    (pkg / "world").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "world" / "__init__.py").write_text("")
    (pkg / "world" / "a.py").write_text("from . import b\n")
    (pkg / "world" / "b.py").write_text("from .a import x\n")
    monkeypatch.setattr(sys.modules[__name__], "SRC", pkg)
    with pytest.raises(pytest.fail.Exception, match="import cycle"):
        test_no_import_cycles()


def _private_imports(root: Path) -> list[str]:
    """``from ..x import _name`` across folders: a private name used outside its folder."""
    found = []
    for f in sorted(root.rglob("*.py")):
        rel = f.relative_to(root)
        here = rel.parts[0] if len(rel.parts) > 1 else ""
        for node in ast.walk(ast.parse(f.read_text())):
            if not isinstance(node, ast.ImportFrom) or node.level == 0:
                continue
            parts = list(rel.parent.parts)
            parts = parts[: len(parts) - (node.level - 1)] if node.level > 1 else parts
            target = parts + (node.module.split(".") if node.module else [])
            there = target[0] if target and (root / target[0]).is_dir() else ""
            for alias in node.names:
                private = alias.name.startswith("_") and not alias.name.startswith("__")
                if private and there != here:
                    found.append(f"{rel}: {alias.name} from {'.'.join(target)}")
    return found


def test_no_module_imports_a_private_name_of_another_folder(tmp_path):
    assert _private_imports(SRC) == []
    # the check can fail: a private name taken across folders is found
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "m.py").write_text("from ..a.x import _secret\nfrom .y import _own\n")
    assert _private_imports(tmp_path) == ["b/m.py: _secret from a.x"]


def _njit_without_numpy_errors(path: Path) -> list[int]:
    """Lines of ``@njit`` decorators in ``path`` that do not say ``error_model="numpy"``."""
    tree = ast.parse(path.read_text(), str(path))
    lines = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.FunctionDef):
            continue
        for dec in node.decorator_list:
            call = dec if isinstance(dec, ast.Call) else None
            func = call.func if call else dec
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if name != "njit":
                continue
            kw = {k.arg: k.value for k in (call.keywords if call else [])}
            model = kw.get("error_model")
            if not (isinstance(model, ast.Constant) and model.value == "numpy"):
                lines.append(dec.lineno)
    return lines


def test_every_kernel_is_compiled_with_numpys_error_model():
    """Python's error model puts a raising zero check on every division, which keeps loops
    from vectorising (ARCHITECTURE.md, "numba's cache...")."""
    bad = [
        f"{p.relative_to(SRC.parent)}:{n}" for p in _files() for n in _njit_without_numpy_errors(p)
    ]
    assert not bad, "njit without error_model='numpy': " + ", ".join(bad)


def test_the_error_model_checker_sees_a_bare_njit(tmp_path):
    f = tmp_path / "k.py"
    f.write_text(
        "from numba import njit\n\n@njit\ndef a(x):\n    return x\n\n"
        "@njit(cache=True)\ndef b(x):\n    return x\n\n"
        "@njit(cache=True, error_model='numpy')\ndef c(x):\n    return x\n"
    )
    assert _njit_without_numpy_errors(f) == [3, 7]
