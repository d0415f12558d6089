"""The rounding-call mutants: one per use of ``up`` or ``down`` in certq, that one use removed.

Every call ``up(x)`` or ``down(x)`` in certq's Python files and in its C sources
(certq/native/*.c, *.h; the C twins are defined in certq/native/rounding.h, which is left
alone) becomes a mutant that drops the call and keeps its argument, ``(x)``: that expression
then rounds to nearest. A Python ``up`` or ``down`` passed as a value (a rounding step handed
to a helper) becomes ``(lambda x: x)``. The sites are found afresh from the files on disk:
Python's by its own parser, C's by blanking comments and strings and balancing parentheses.
A mutant is named by file, enclosing function and rank there (``rounding:arithmetic.py:add#2``
is the second use in ``add``), so that names stay put when lines move. Each mutant changes one
twin only: a twin comparison that kills it counts.
"""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass
from pathlib import Path

from catalog import EDGES, EXACT, Mutant, Patch

CALLS = ("up", "down")
DEFINITIONS = ("certq/native/rounding.h",)
"""Where the C twins of ``up`` and ``down`` are defined: their definitions are not mutated."""
IDENTITY = "(lambda x: x)"
SITES = "tests/test_rounding_sites.py"

_INCLUSION = ("tests/test_interval.py", "tests/test_inclusion.py", "tests/test_native.py",
              "tests/test_float_error.py", "tests/test_float_map.py")
_ABSTRACTION = (EXACT, SITES, EDGES, "tests/test_affine.py", "tests/test_avoid_edges.py",
                "tests/test_abstraction.py", "tests/test_successors.py", "tests/test_partition.py",
                "tests/test_leaves.py", "tests/test_soundness.py")
_SOLUTION = (EXACT, SITES, "tests/test_sweep_kernel.py", "tests/test_solve.py",
             "tests/test_strategy.py", "tests/test_learn.py", "tests/test_theorem3.py")
_CERTIFICATE = (EXACT, SITES, "tests/test_apriori.py", "tests/test_stability.py",
                "tests/test_lipschitz.py", "tests/test_refinement.py")
KILLERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("certq/inclusion/float_", (SITES, "tests/test_float_error.py") + _INCLUSION),
    ("certq/inclusion/", _INCLUSION),
    ("certq/native/interval.c", ("tests/test_inclusion.py", "tests/test_native.py")
     + _INCLUSION),
    ("certq/native/solve_kernel.c", _SOLUTION),
    ("certq/native/affine.c", _ABSTRACTION),
    ("certq/native/learn_kernel.c", (EXACT, "tests/test_learn.py")),
    ("certq/model/validated.py", ("tests/test_validated_rounding.py",
                                  "tests/test_validated_parts.py", "tests/test_validated.py")),
    ("certq/model/", (SITES, EXACT, "tests/test_model.py", "tests/test_disturbances.py")),
    ("certq/abstraction/", _ABSTRACTION),
    ("certq/solution/", _SOLUTION),
    ("certq/solvers/games.py", ("tests/test_game_tables.py",) + _SOLUTION),
    ("certq/solvers/", _SOLUTION),
    ("certq/certificate/", _CERTIFICATE),
)
"""The test files likeliest to kill a mutant of each part of certq (first prefix that
matches), run ahead of the rest of the suite."""


@dataclass(frozen=True)
class Site:
    """One use of a rounding function: the file, the enclosing function, the span of the text
    that the mutant replaces and its replacement."""

    path: str
    scope: str
    start: int
    end: int
    new: str


# ----------------------------------------------------------------------------- Python
def _offsets(lines: list[str]) -> list[int]:
    """The offset of the start of each line (line 1 first) of the text split at newlines."""
    starts = [0]
    for line in lines:
        starts.append(starts[-1] + len(line) + 1)
    return starts


def _scopes(tree: ast.AST) -> dict[ast.AST, str]:
    """Each node's enclosing function (or class), dotted like a qualified name."""
    scope: dict[ast.AST, str] = {}

    def visit(node: ast.AST, name: str) -> None:
        for child in ast.iter_child_nodes(node):
            inner = name
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                inner = f"{name}.{child.name}" if name else child.name
            scope[child] = inner
            visit(child, inner)

    visit(tree, "")
    return scope


def _imported(tree: ast.AST) -> set[str]:
    """Which of ``up``, ``down`` the module imports (certq's rounding functions)."""
    return {alias.asname or alias.name for node in ast.walk(tree)
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("certq")
            for alias in node.names if alias.name in CALLS}


def _bound_locally(tree: ast.AST, scope: dict[ast.AST, str]) -> dict[str, set[str]]:
    """The names each function (by dotted name) binds itself: there ``up`` is not the import."""
    bound: dict[str, set[str]] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.arg) or (isinstance(node, ast.Name)
                                         and isinstance(node.ctx, ast.Store)):
            bound.setdefault(scope.get(node, ""), set()).add(getattr(node, "id", None)
                                                              or node.arg)
    return bound


def python_sites(path: str, text: str) -> list[Site]:
    """Every call of the imported ``up``/``down`` (dropped) and every one passed as a value
    (made the identity) in a Python file."""
    tree = ast.parse(text)
    scope = _scopes(tree)
    names, bound = _imported(tree), _bound_locally(tree, scope)
    lines = text.split("\n")  # ast's lines end at newlines only
    starts = _offsets(lines)

    def offset(line: int, col: int) -> int:  # ast's columns count UTF-8 bytes
        return starts[line - 1] + len(lines[line - 1].encode()[:col].decode())

    called = {id(n.func) for n in ast.walk(tree) if isinstance(n, ast.Call)}
    sites = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Name) and node.id in names
                and isinstance(node.ctx, ast.Load)
                and node.id not in bound.get(scope.get(node, ""), set())):
            continue
        start = offset(node.lineno, node.col_offset)
        end = offset(node.end_lineno, node.end_col_offset)
        new = "" if id(node) in called else IDENTITY
        sites.append(Site(path, scope.get(node, "") or "<module>", start, end, new))
    return sorted(sites, key=lambda s: s.start)


# ---------------------------------------------------------------------------------- C
_C_BLANKS = re.compile(r'/\*.*?\*/|//[^\n]*|"(?:\\.|[^"\\\n])*"|\'(?:\\.|[^\'\\\n])*\'', re.DOTALL)
_C_CALL = re.compile(rf"(?<![\w.>])({'|'.join(CALLS)})\s*\(")


def _blank(text: str) -> str:
    """``text`` with its C comments and string literals made spaces (newlines kept)."""
    return _C_BLANKS.sub(lambda m: re.sub(r"[^\n]", " ", m.group()), text)


def closing(code: str, opening: int) -> int:
    """The offset of the parenthesis that closes the one at ``opening``."""
    depth = 0
    for i in range(opening, len(code)):
        depth += {"(": 1, ")": -1}.get(code[i], 0)
        if depth == 0:
            return i
    raise ValueError(f"unbalanced parenthesis at offset {opening}")


def _functions(code: str) -> list[tuple[int, str]]:
    """(offset of its opening brace, name) of each top-level block: a function's name is the
    identifier before the first parenthesis of its declaration."""
    code = re.sub(r"^[ \t]*#.*$", lambda m: " " * len(m.group()), code, flags=re.MULTILINE)
    found, depth, head = [], 0, 0
    for i, ch in enumerate(code):
        if ch == "{" and depth == 0:
            decl = code[head:i]
            named = re.search(r"(\w+)\s*\(", decl) or re.search(r"(\w+)\s*$", decl)
            found.append((i, named.group(1) if named else "<block>"))
        depth += {"{": 1, "}": -1}.get(ch, 0)
        if depth == 0 and ch in ";}":
            head = i + 1
    return found


def c_sites(path: str, text: str) -> list[Site]:
    """Every call of ``up``/``down`` in a C source, dropped."""
    code = _blank(text)
    blocks = _functions(code)
    sites = []
    for match in _C_CALL.finditer(code):
        closing(code, match.end() - 1)  # the call must be balanced
        owner = [name for at, name in blocks if at < match.start()]
        sites.append(Site(path, owner[-1] if owner else "<file>", match.start(),
                          match.end() - 1, ""))
    return sites


# ---------------------------------------------------------------------------- mutants
def certq_files(root: Path) -> list[str]:
    """certq's Python files and C sources, relative to ``root``, the definitions left out."""
    found = [p for pattern in ("*.py", "*.c", "*.h") for p in (root / "certq").rglob(pattern)]
    names = sorted(str(p.relative_to(root)) for p in found)
    return [n for n in names if n not in DEFINITIONS]


def sites(root: Path) -> list[Site]:
    """Every use of a rounding function in certq."""
    out = []
    for name in certq_files(root):
        text = (root / name).read_text()
        out += python_sites(name, text) if name.endswith(".py") else c_sites(name, text)
    return out


def _patch(site: Site, text: str) -> Patch:
    """The site's change as a search/replace of the whole lines around it, widened upwards
    until that text occurs once in the file."""
    first = text.rfind("\n", 0, site.start) + 1
    last = text.find("\n", site.end)
    last = len(text) if last < 0 else last
    while text.count(text[first:last]) > 1 and first > 0:
        first = text.rfind("\n", 0, first - 1) + 1
    old = text[first:last]
    new = text[first:site.start] + site.new + text[site.end:last]
    return Patch(site.path, old, new)


def killers(path: str, root: Path) -> tuple[str, ...]:
    """The test files likeliest to kill a mutant of ``path`` (those that exist)."""
    chosen = next((files for prefix, files in KILLERS if path.startswith(prefix)), ())
    return tuple(dict.fromkeys(f for f in chosen if (root / f).is_file()))


def _label(path: str, everything: list[str]) -> str:
    """A file's base name, or its path under certq/ where two files share that name."""
    base = Path(path).name
    same = [p for p in everything if Path(p).name == base]
    return base if len(same) == 1 else path.removeprefix("certq/")


def rounding_mutants(root: Path) -> tuple[Mutant, ...]:
    """One mutant per use of ``up`` or ``down`` in certq, in file order."""
    found = sites(root)
    paths = sorted({s.path for s in found})
    texts = {p: (root / p).read_text() for p in paths}
    rank: dict[tuple[str, str], int] = {}
    mutants = []
    for site in found:
        key = (site.path, site.scope)
        rank[key] = rank.get(key, 0) + 1
        patch = _patch(site, texts[site.path])
        call = texts[site.path][site.start:site.end].strip()
        verb = " passed as the identity" if site.new else "() dropped (to nearest)"
        line = texts[site.path].count("\n", 0, site.start) + 1
        mutants.append(Mutant(f"rounding:{_label(site.path, paths)}:{site.scope}#{rank[key]}",
                              f"line {line}: {call}{verb} in {patch.old.strip()!r}",
                              (patch,), first=killers(site.path, root)))
    return tuple(mutants)
