"""The documentation runs as written.

Every ```python block of README.md and docs/*.md is executed: the blocks of one file in order,
in one fresh namespace, in a temporary working directory, with matplotlib's Agg backend. In
the files of ``CLI_FILES``, ```bash blocks whose first command starts with ``certq `` are run
too, each command as ``python -m certq ...`` in the same directory.

Markers are HTML comments on the line just before a block:

* ``<!-- skip-doctest -->``: an illustrative fragment; it is not run.
* ``<!-- file: PATH -->``: the block is the repository file PATH, verbatim. It is compared with
  that file and written to PATH in the working directory (so later blocks can use it); it is
  not run.
* ``<!-- output -->`` before a ```text block: what the block before it printed on stdout. It is
  compared as doctest compares output, with ELLIPSIS and NORMALIZE_WHITESPACE: ``...`` stands
  for any text, and runs of whitespace compare equal.
"""

from __future__ import annotations

import contextlib
import doctest
import io
import os
import re
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC_FILES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
CLI_FILES = {"docs/quickstart.md", "docs/tutorial.md"}
MARKERS = ("skip-doctest", "file:", "output")
OPTIONAL = {"gymnasium"}
"""Optional dependencies: a block that needs a missing one skips the rest of its file."""

_FENCE = re.compile(r"^(\s*)```\s*([\w+-]*)\s*$")
_COMMENT = re.compile(r"^\s*<!--\s*(.*?)\s*-->\s*$")


@dataclass(frozen=True)
class Block:
    """One fenced code block of a Markdown file."""

    path: Path
    line: int  # 1-based line of the opening fence
    lang: str
    code: str
    marker: str  # the HTML comment on the line before the fence, "" if none

    @property
    def where(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line}"


def blocks(path: Path) -> list[Block]:
    """The fenced blocks of a Markdown file, with their markers."""
    lines = path.read_text(encoding="utf-8").splitlines()
    out: list[Block] = []
    i = 0
    while i < len(lines):
        opening = _FENCE.match(lines[i])
        if not opening:
            i += 1
            continue
        indent, lang = opening.group(1), opening.group(2)
        start = i
        body: list[str] = []
        i += 1
        while i < len(lines) and not _FENCE.match(lines[i]):
            body.append(lines[i].removeprefix(indent))
            i += 1
        if i == len(lines):
            raise AssertionError(f"{path.relative_to(ROOT)}:{start + 1}: unclosed code block")
        i += 1
        before = start - 1
        while before >= 0 and not lines[before].strip():
            before -= 1
        comment = _COMMENT.match(lines[before]) if before >= 0 else None
        marker = comment.group(1) if comment else ""
        if not marker.startswith(MARKERS):
            if "doctest" in marker:
                raise AssertionError(f"{path.relative_to(ROOT)}:{start + 1}: unknown marker "
                                     f"<!-- {marker} -->")
            marker = ""
        out.append(Block(path, start + 1, lang, "\n".join(body) + "\n", marker))
    return out


def _relative(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def _cli_commands(block: Block) -> list[list[str]] | None:
    """The certq commands of a bash block, or None if it is not a certq block."""
    text = block.code.replace("\\\n", " ")
    commands = [shlex.split(line, comments=True) for line in text.splitlines()]
    commands = [c for c in commands if c]
    if not commands or commands[0][0] != "certq":
        return None
    for c in commands:
        assert c[0] == "certq", f"{block.where}: a certq block may hold only certq commands, " \
                                f"found {shlex.join(c)!r}"
    return commands


def _runnable(path: Path) -> bool:
    for b in blocks(path):
        if b.marker == "skip-doctest":
            continue
        if b.lang == "python" or b.marker.startswith("file:"):
            return True
        if b.lang == "bash" and _relative(path) in CLI_FILES and _cli_commands(b):
            return True
    return False


def _run_python(block: Block, namespace: dict) -> str:
    buffer = io.StringIO()
    code = compile(block.code, block.where, "exec")
    with contextlib.redirect_stdout(buffer):
        exec(code, namespace)  # noqa: S102 - running the documentation is the point
    return buffer.getvalue()


def _run_cli(block: Block, commands: list[list[str]], cwd: Path) -> str:
    env = {**os.environ, "MPLBACKEND": "Agg",
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    out = []
    for c in commands:
        result = subprocess.run([sys.executable, "-m", "certq", *c[1:]], cwd=cwd, env=env,
                                capture_output=True, text=True, timeout=300, check=False)
        assert result.returncode == 0, (f"{block.where}: {shlex.join(c)!r} exited with "
                                        f"{result.returncode}:\n{result.stderr}")
        out.append(result.stdout)
    return "".join(out)


def _check_output(block: Block, got: str | None) -> None:
    assert got is not None, f"{block.where}: an output block must follow a block that runs"
    checker = doctest.OutputChecker()
    flags = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
    if not checker.check_output(block.code, got, flags):
        example = doctest.Example("", block.code)
        raise AssertionError(f"{block.where}: the output shown differs from the output of the "
                             f"block above it\n"
                             + checker.output_difference(example, got, flags))


@pytest.mark.parametrize("path", [p for p in DOC_FILES if _runnable(p)], ids=_relative)
def test_code_blocks_run(path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import matplotlib

    matplotlib.use("Agg", force=True)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    namespace: dict = {"__name__": "__docs__"}
    last: str | None = None
    timings = []
    for block in blocks(path):
        t0 = time.perf_counter()
        if block.marker == "skip-doctest":
            last = None
            continue
        if block.marker.startswith("file:"):
            target = block.marker[len("file:"):].strip()
            source = ROOT / target
            assert source.is_file(), f"{block.where}: {target} does not exist"
            assert block.code == source.read_text(encoding="utf-8"), \
                f"{block.where}: the block is not the current text of {target}"
            (tmp_path / target).parent.mkdir(parents=True, exist_ok=True)
            (tmp_path / target).write_text(block.code, encoding="utf-8")
            last = None
        elif block.marker == "output":
            _check_output(block, last)
            last = None
        elif block.lang == "python":
            try:
                last = _run_python(block, namespace)
            except ModuleNotFoundError as err:
                if err.name in OPTIONAL:
                    pytest.skip(f"{block.where} needs {err.name}")
                raise
            except Exception as err:
                raise AssertionError(f"{block.where}: the block raised "
                                     f"{type(err).__name__}: {err}") from err
        elif block.lang == "bash" and _relative(path) in CLI_FILES:
            commands = _cli_commands(block)
            last = _run_cli(block, commands, tmp_path) if commands else None
        else:
            last = None
        timings.append((time.perf_counter() - t0, block.where))
    slow = sorted(timings, reverse=True)[:3]
    print("slowest blocks:", ", ".join(f"{where} {t:.1f} s" for t, where in slow))


def test_markers_are_known() -> None:
    """Every marker parses, and each kind is used where it means something."""
    for path in DOC_FILES:
        for b in blocks(path):
            if b.marker == "output":
                assert b.lang == "text", f"{b.where}: an output block must be ```text"
            if b.marker.startswith("file:"):
                assert b.marker[len("file:"):].strip(), f"{b.where}: file: needs a path"


def test_api_reference_covers_the_public_names() -> None:
    """docs/api.md names every export of certq and every parameter or field of each."""
    import inspect

    import certq

    text = (ROOT / "docs" / "api.md").read_text(encoding="utf-8")
    missing = []
    for name in certq.__all__:
        if f"`{name}" not in text and f"certq.{name}" not in text:
            missing.append(name)
        obj = getattr(certq, name)
        if callable(obj):
            params = inspect.signature(obj).parameters
            missing += [f"{name}({p})" for p in params
                        if params[p].kind not in (params[p].VAR_KEYWORD, params[p].VAR_POSITIONAL)
                        and not re.search(rf"\b{re.escape(p)}\b", text)]
    assert not missing, f"docs/api.md does not mention: {', '.join(missing)}"


@pytest.mark.slow
def test_mountain_car_example(tmp_path: Path) -> None:
    """examples/mountain_car.py certifies, saves, and drives MountainCar-v0 to the goal."""
    pytest.importorskip("gymnasium")
    env = {**os.environ, "MPLBACKEND": "Agg",
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    result = subprocess.run([sys.executable, str(ROOT / "examples" / "mountain_car.py"),
                             "--out", str(tmp_path / "cert")], cwd=tmp_path, env=env,
                            capture_output=True, text=True, timeout=600, check=False)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "cert" / "reach.png").is_file()
    assert "100 episodes (seeds 0 to 99): success rate 100%" in result.stdout, result.stdout


_LINK = re.compile(r"\]\(([^)\s]+)\)")


def _slug(heading: str) -> str:
    """The anchor a Markdown renderer gives a heading: lower case, punctuation dropped."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def test_relative_links_resolve() -> None:
    """Every relative link of README.md and docs/ names a file of the repository and, with a
    #fragment, one of that file's headings: a newcomer following the docs never lands nowhere."""
    broken = []
    for path in DOC_FILES:
        for target in _LINK.findall(path.read_text(encoding="utf-8")):
            if re.match(r"[a-z]+:", target):
                continue  # http:, https:, mailto:
            file, _, fragment = target.partition("#")
            dest = (path.parent / file).resolve() if file else path
            if not dest.exists():
                broken.append(f"{path.relative_to(ROOT)}: {target} (no such file)")
            elif fragment and dest.suffix == ".md":
                headings = {_slug(h) for h in re.findall(r"^#+\s+(.*)$", dest.read_text(
                    encoding="utf-8"), re.M)}
                if fragment not in headings:
                    broken.append(f"{path.relative_to(ROOT)}: {target} (no such heading)")
    assert not broken, "\n".join(broken)


def test_nothing_points_outside_the_repository() -> None:
    """The docs, code and examples cite only what a user has: every Markdown file they name is
    one of the repository's, and no path leads into the home or work folder of a machine."""
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                             check=False).stdout.split()
    if not tracked:
        pytest.skip("not a git checkout")
    written = {"scots_vehicle.md"}  # the tables examples/scots_vehicle.py writes under --out
    ours = {Path(name).name for name in tracked} | written
    markdown = re.compile(r"[\w.-]+\.md\b")
    machine_path = re.compile(r"(?<![\w.~/])/(?:work|home|root|Users)/")
    hits = [f"{name}:{n}: {line.strip()}" for name in tracked
            if name.endswith((".py", ".md", ".toml", ".c", ".h", ".txt"))
            for n, line in enumerate((ROOT / name).read_text(encoding="utf-8",
                                                             errors="replace").splitlines(), 1)
            if machine_path.search(line)
            or any(Path(m).name not in ours for m in markdown.findall(line))]
    assert not hits, "references outside the repository:\n" + "\n".join(hits)


def _resolves(reference: str) -> bool:
    """Whether a dotted ``certq.`` name is a module, or an attribute of one, that exists."""
    import importlib

    parts = reference.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ModuleNotFoundError as err:
            if err.name and not err.name.startswith("certq"):
                return True  # an optional dependency is missing: the name cannot be checked
            continue
        try:
            for attribute in parts[i:]:
                obj = getattr(obj, attribute)
        except AttributeError:
            return False
        return True
    return False


def test_module_references_resolve() -> None:
    """Every ``certq.name.name`` the docs mention exists: after a module moves, the docs that
    send a reader to it must move too."""
    missing = sorted({f"{path.relative_to(ROOT)}: {ref}" for path in DOC_FILES
                      for ref in re.findall(r"certq(?:\.[A-Za-z_]\w*)+",
                                            path.read_text(encoding="utf-8"))
                      if not _resolves(ref)})
    assert not missing, "\n".join(missing)
