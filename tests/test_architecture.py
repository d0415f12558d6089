"""The layout's dependency rule, read from the source: every import of a certq module, lazy and
type-only ones included, goes to its own stage or a stage before it, and no chain of imports
comes back to where it started (docs/architecture.md)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "certq"

# The stages in pipeline order; a module may import from its own stage and the ones above it.
STAGES = ["_version", "_checks", "_executors", "native", "inclusion", "model", "abstraction", "solution",
          "solvers", "refinement", "certificate", "backends", "ui"]
TOP = len(STAGES)  # certq/__init__.py and __main__.py: the public face, may import anything
LIMITS = {"lines": 400, "function_lines": 60}


def module_name(path: Path) -> str:
    parts = ("certq",) + path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def stage(module: str) -> int:
    parts = module.split(".")
    if len(parts) == 1 or parts[1] == "__main__":
        return TOP
    return STAGES.index(parts[1])


def imports_of(source: str, name: str, is_package: bool, known: set[str]) -> set[str]:
    """The certq modules that the module ``name`` imports anywhere in its body."""
    package = name if is_package else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == "certq"}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            if base.split(".")[0] != "certq":
                continue
            for alias in node.names:  # a submodule named in the list is imported itself
                sub = f"{base}.{alias.name}"
                found.add(sub if sub in known else base)
    return found - {name}


def graph() -> dict[str, set[str]]:
    known = modules()
    return {m: imports_of(p.read_text(), m, p.name == "__init__.py", set(known))
            for m, p in known.items()}


def test_every_module_belongs_to_a_stage() -> None:
    strays = [m for m in modules() if len(m.split(".")) > 1 and m.split(".")[1] not in
              STAGES + ["__main__"]]
    assert not strays, f"modules outside the stage folders: {strays}"


def test_no_import_goes_up_the_pipeline() -> None:
    upward = sorted(f"{m} ({STAGES[stage(m)] if stage(m) < TOP else 'top'}) imports {t}"
                    for m, targets in graph().items() for t in targets if stage(t) > stage(m))
    assert not upward, "\n".join(upward)


def test_no_import_cycle() -> None:
    g = graph()
    state: dict[str, int] = {}  # 1 on the current path, 2 done

    def visit(m: str, path: list[str]) -> list[str] | None:
        state[m] = 1
        for t in sorted(g.get(m, ())):
            if state.get(t) == 1:
                return path[path.index(t):] + [t] if t in path else path + [m, t]
            if t not in state and (cycle := visit(t, path + [t])):
                return cycle
        state[m] = 2
        return None

    for m in sorted(g):
        if m not in state and (cycle := visit(m, [m])):
            pytest.fail("import cycle: " + " -> ".join(cycle))


def test_the_checker_sees_lazy_type_only_and_relative_imports() -> None:
    """The walk must see imports inside functions and type-only blocks, relative ones and
    submodules named in a from-import: otherwise the two tests above could not fail."""
    source = ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from certq.ui import cli\n"
              "def f():\n    from ..solvers import value_iteration\n    from . import grid\n")
    found = imports_of(source, "certq.abstraction.probe", False, set(modules()))
    assert found == {"certq.ui.cli", "certq.solvers.value_iteration", "certq.abstraction.grid"}
    assert stage("certq.ui.cli") > stage("certq.abstraction.probe")


def _long_functions(tree: ast.AST, lines: list[str]) -> list[tuple[str, int]]:
    """Functions over the limit whose def line carries no ``# long:`` reason."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            length = node.end_lineno - node.lineno + 1
            header = lines[node.lineno - 1]
            if length > LIMITS["function_lines"] and "# long:" not in header:
                out.append((node.name, length))
    return out


def test_modules_and_functions_stay_small() -> None:
    """No module over 400 lines; no function over 60 without a one-line reason on its def."""
    big = []
    for name, path in modules().items():
        lines = path.read_text().splitlines()
        if len(lines) > LIMITS["lines"]:
            big.append(f"{name}: {len(lines)} lines")
        big += [f"{name}.{fn}: {n} lines" for fn, n in _long_functions(ast.parse("\n".join(lines)),
                                                                       lines)]
    assert not big, "\n".join(big)
