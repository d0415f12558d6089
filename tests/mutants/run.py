"""Run the soundness mutants of tests/mutants/catalog.py against the default test suite.

    python tests/mutants/run.py                 # every mutant, one at a time
    python tests/mutants/run.py --list          # what each mutant changes
    python tests/mutants/run.py --only locate-strict --only bellman-low-nearest
    python tests/mutants/run.py --jobs 2 --write-docs   # the table of docs/testing.md
    python tests/mutants/run.py --rounding-calls --write-docs   # each up()/down() removed

Each mutant is applied to a fresh copy of the working tree (the files ``git ls-files`` lists,
tracked or new and not ignored, as they are on disk: the repository itself is never written),
and the default suite (``pytest -x``, every tests/test_*.py with the project's options) runs in
that copy, the mutant's likeliest killers first. A mutant is "killed" when a test fails, and
the failing test is checked to pass on an unmutated copy; "survived" when the whole suite
passes; "stale" when a patch's search text no longer matches; "broken" when the mutant does not
import or a mutated kernel does not compile; "twin only" when a mutant marked ``twins`` is
caught by a twin comparison alone. ``--rounding-calls`` runs the generated family of
tests/mutants/sites.py instead (one mutant per use of ``up`` or ``down`` in certq). Compiled
kernels go to a cache of this run (seeded from the user's cache, keyed by source hash, so a
mutated kernel always compiles fresh). ``certq.models`` lives in the repository's models/
folder, which an editable install maps to the repository itself: tests/mutants/site/
sitecustomize.py points it at the copy's. The exit status is 0 when every mutant run was killed.

This is a script, not a test module: pytest does not collect it (no test_ prefix).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import datetime
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from catalog import MUTANTS, TWIN_TESTS, Mutant
from sites import rounding_mutants

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs" / "testing.md"
MARKERS = {False: ("<!-- mutants: begin -->", "<!-- mutants: end -->"),
           True: ("<!-- rounding calls: begin -->", "<!-- rounding calls: end -->")}
"""The section of docs/testing.md of each family (hand-made, or ``--rounding-calls``)."""
SITE = Path(__file__).resolve().parent / "site"
"""Holds the ``sitecustomize`` that makes ``certq.models`` the copy's (CERTQ_MUTANT_COPY)."""
KERNELS = ("successors.c", "solve_kernel.c", "learn_kernel.c", "affine.c", "safety_kernel.c",
           "product_kernel.c", "reverse_kernel.c", "partition_kernel.c")
"""The kernels compiled from a file each (interval.c is compiled into every tape); the
headers every kernel is compiled after are rounding.h and csr.h."""


@dataclass
class Result:
    """What became of one mutant."""

    name: str
    files: list[str]
    status: str  # killed, survived, stale, broken, timeout, twin only, invalid
    killer: str = ""
    seconds: float = 0.0
    detail: str = ""


# ------------------------------------------------------------------ the copy of the tree
def tree_files() -> list[str]:
    """The repository's files as they are on disk: tracked, or new and not ignored."""
    out = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                         cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return sorted({f for f in out.split("\0") if f and (ROOT / f).is_file()})


def copy_tree(files: list[str], dest: Path) -> None:
    for name in files:
        target = dest / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / name, target)


def patched(mutant: Mutant, base: Path) -> tuple[dict[str, str], str]:
    """The mutated texts of the files under ``base``, and why a patch does not apply ("" when
    all do); nothing is written."""
    texts: dict[str, str] = {}
    for patch in mutant.patches:
        path = base / patch.path
        if not path.is_file():
            return {}, f"{patch.path} does not exist"
        text = texts.get(patch.path, path.read_text())
        found = text.count(patch.old)
        if found != patch.count:
            return {}, f"{patch.path}: {patch.old!r} occurs {found} times, not {patch.count}"
        texts[patch.path] = text.replace(patch.old, patch.new)
    return texts, ""


def apply(mutant: Mutant, dest: Path) -> str:
    """Patch the copy; returns why a patch does not apply ("" when all do)."""
    texts, why = patched(mutant, dest)
    for name, text in texts.items():
        (dest / name).write_text(text)
    return why


# --------------------------------------------------------------------------- the suite
def suite_files(dest: Path, first: tuple[str, ...]) -> list[str]:
    """Every test module of the default suite (testpaths = tests), ``first`` ahead."""
    found = sorted(str(p.relative_to(dest)) for pattern in ("test_*.py", "*_test.py")
                   for p in (dest / "tests").rglob(pattern))
    return [f for f in first if f in found] + [f for f in found if f not in first]


def environment(dest: Path, cache: Path) -> dict[str, str]:
    """The copy first on the path (subprocesses of the tests inherit it), then ``SITE``
    (certq.models from the copy too), the run's kernel cache, and compiled kernels on."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(dest), str(SITE)]
                                        + [p for p in [env.get("PYTHONPATH")] if p])
    env["CERTQ_MUTANT_COPY"] = str(dest)
    env["CERTQ_CACHE"] = str(cache)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    env.pop("CERTQ_NATIVE", None)
    return env


def run_pytest(dest: Path, args: list[str], env: dict[str, str],
               timeout: float) -> tuple[int | None, str]:
    """pytest in the copy; (exit status, output), status None after ``timeout`` seconds (the
    run and its children are then ended: they have their own process group)."""
    proc = subprocess.Popen([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", *args],
                            cwd=dest, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
        return proc.returncode, out
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
        return None, out


def first_failure(output: str) -> str:
    """The node id of the first FAILED or ERROR line of pytest's short summary."""
    for line in output.splitlines():
        for tag in ("FAILED ", "ERROR "):
            if line.startswith(tag):
                return line[len(tag):].split(" - ")[0].strip()
    return ""


def last_module(output: str) -> str:
    """The test module pytest was running when its output stopped (a crash)."""
    modules = [line.split()[0] for line in output.splitlines()
               if line.startswith("tests/") and line.split()[0].endswith(".py")]
    return modules[-1] if modules else ""


# ----------------------------------------------------------------------------- one run
@dataclass
class Run:
    """What every mutant shares: the run's directory and cache, the options."""

    work: Path
    cache: Path
    timeout: float
    keep: bool
    first_only: bool = False
    clean: Path | None = None
    confirmed: dict[str, bool] = field(default_factory=dict)

    def fresh(self, name: str) -> Path:
        dest = Path(tempfile.mkdtemp(prefix=f"{name}-", dir=self.work))
        copy_tree(tree_files(), dest)  # listed afresh: a file added since the start is copied
        return dest

    def passes_clean(self, node: str) -> bool:
        """Whether the test passes on the unmutated tree (once per test)."""
        if node not in self.confirmed:
            status, _ = run_pytest(self.clean, ["-q", node],
                                   environment(self.clean, self.cache), self.timeout)
            self.confirmed[node] = status == 0
        return self.confirmed[node]


def imports_copy(dest: Path, cache: Path) -> list[str]:
    """Where ``import certq`` and ``import certq.models`` find the packages in the copy's
    environment."""
    done = subprocess.run([sys.executable, "-c", "import certq, certq.models as m; "
                           "print(certq.__file__); print(m.__file__)"],
                          cwd=dest, env=environment(dest, cache), capture_output=True,
                          text=True, check=True)
    return done.stdout.splitlines()


def compiles(mutant: Mutant, dest: Path, env: dict[str, str]) -> str:
    """Which mutated kernel does not compile ("" if all do): certq would fall back to numpy."""
    names = {Path(f).name for f in mutant.files if f.startswith("certq/native/")}
    names = set(KERNELS) if names & {"rounding.h", "csr.h"} else names & set(KERNELS)
    for name in sorted(names):
        check = f"from certq import native; raise SystemExit(native.kernel({name!r}) is None)"
        done = subprocess.run([sys.executable, "-c", check], cwd=dest, env=env,
                              capture_output=True, text=True, check=False)
        if done.returncode != 0:
            return f"{name} does not compile: {done.stderr.strip()[-300:]}"
    return ""


def judge(mutant: Mutant, status: int | None, output: str, run: Run) -> tuple[str, str, str]:
    """(status, killer, detail) of a finished pytest run."""
    if status is None:
        return "timeout", last_module(output), f"over {run.timeout:g} s"
    if status == 0:
        return "survived", "", ""
    killer = first_failure(output)
    if status < 0:
        return "killed", last_module(output), f"crashed (signal {-status})"
    if not killer or "::" not in killer:
        return "broken", killer, output.strip().splitlines()[-1] if output.strip() else ""
    if mutant.twins and killer.startswith(TWIN_TESTS):
        return "twin only", killer, "a twin comparison was the only test to fail"
    if not run.passes_clean(killer):
        return "invalid", killer, "the killing test fails on the unmutated tree too"
    return "killed", killer, ""


def run_mutant(mutant: Mutant, run: Run) -> Result:
    dest = run.fresh(mutant.name)
    try:
        why = apply(mutant, dest)
        if why:
            return Result(mutant.name, mutant.files, "stale", detail=why)
        env = environment(dest, run.cache)
        why = compiles(mutant, dest, env)
        if why:
            return Result(mutant.name, mutant.files, "broken", detail=why)
        deselect = [arg for t in TWIN_TESTS for arg in ("--deselect", t)] if mutant.twins else []
        t0 = time.perf_counter()
        files = list(mutant.first) if run.first_only else suite_files(dest, mutant.first)
        status, output = run_pytest(dest, ["-x", *deselect, *files], env, run.timeout)
        seconds = time.perf_counter() - t0
        verdict, killer, detail = judge(mutant, status, output, run)
        return Result(mutant.name, mutant.files, verdict, killer, round(seconds, 1), detail)
    finally:
        if not run.keep:
            shutil.rmtree(dest, ignore_errors=True)


# -------------------------------------------------------------------------- reporting
def check_catalog(mutants: tuple[Mutant, ...]) -> list[str]:
    """Problems of the catalog itself: duplicate names, test files or twin tests that do not
    exist."""
    problems = []
    names = [m.name for m in mutants]
    problems += [f"duplicate mutant {n}" for n in sorted({n for n in names if names.count(n) > 1})]
    for mutant in mutants:
        problems += [f"{mutant.name}: no test file {f}" for f in mutant.first
                     if not (ROOT / f).is_file()]
    for twin in TWIN_TESTS:
        path, _, name = twin.partition("::")
        if not (ROOT / path).is_file() or f"def {name}" not in (ROOT / path).read_text():
            problems.append(f"twin test {twin} does not exist")
    return problems


def table(results: list[Result]) -> str:
    rows = ["| mutant | files | result | killed by | seconds |", "|---|---|---|---|---:|"]
    for r in results:
        result = r.status + (f" ({r.detail})" if r.detail else "")
        rows.append(f"| `{r.name}` | {', '.join(f'`{f}`' for f in r.files)} | {result} | "
                    f"{f'`{r.killer}`' if r.killer else ''} | {r.seconds:g} |")
    return "\n".join(rows)


def write_docs(results: list[Result], command: str, minutes: float, generated: bool) -> None:
    """Replace the table between the markers of the family's section of docs/testing.md."""
    begin, end = MARKERS[generated]
    text = DOCS.read_text()
    if begin not in text or end not in text:
        raise SystemExit(f"{DOCS} has no {begin} ... {end} section")
    killed = sum(r.status == "killed" for r in results)
    body = (f"{begin}\nLast run: {datetime.date.today().isoformat()}, `{command}`, "
            f"{minutes:.0f} minutes: {killed} of {len(results)} mutants killed.\n\n"
            f"{table(results)}\n{end}")
    head, _, rest = text.partition(begin)
    DOCS.write_text(head + body + rest.partition(end)[2])


def listing(mutants: tuple[Mutant, ...]) -> str:
    """Every mutant, its patches, and "STALE" where they no longer apply to the tree."""
    lines = []
    for m in mutants:
        why = patched(m, ROOT)[1]
        lines.append(f"{m.name}{'  [twins]' if m.twins else ''}: {m.what}"
                     + (f"\n    STALE: {why}" if why else ""))
        lines += [f"    {p.path}: {p.old.strip()!r} -> {p.new.strip()!r}" for p in m.patches]
    return "\n".join(lines)


def seed_cache(cache: Path) -> None:
    """Copy the compiled kernels of the user's cache: unmutated kernels need no compiling."""
    root = os.environ.get("CERTQ_CACHE") or os.path.join(Path.home(), ".cache", "certq")
    source, target = Path(root) / "native", cache / "native"
    target.mkdir(parents=True, exist_ok=True)
    for lib in source.glob("*.so") if source.is_dir() else []:
        shutil.copy2(lib, target / lib.name)


def run_all(chosen: list[Mutant], run: Run, jobs: int) -> list[Result]:
    """Every chosen mutant, ``jobs`` at a time, each reported as it finishes."""
    with concurrent.futures.ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        futures = {pool.submit(run_mutant, m, run): m for m in chosen}
        for future in concurrent.futures.as_completed(futures):
            r = future.result()
            print(f"{r.name}: {r.status} {r.killer} ({r.seconds:g} s) {r.detail}", flush=True)
    order = {m.name: i for i, m in enumerate(chosen)}
    return sorted((f.result() for f in futures), key=lambda r: order[r.name])


def parse(argv: list[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--list", action="store_true",
                    help="list the mutants (and the stale ones) and exit")
    ap.add_argument("--rounding-calls", action="store_true",
                    help="run the generated family instead: each use of up()/down() in certq "
                         "removed (tests/mutants/sites.py)")
    ap.add_argument("--only", action="append", default=[], metavar="NAME",
                    help="run this mutant (repeat for several)")
    ap.add_argument("--jobs", type=int, default=1, help="mutants run at once (default 1)")
    ap.add_argument("--timeout", type=float, default=3600.0, help="seconds per mutant")
    ap.add_argument("--json", type=Path, help="write the results here")
    ap.add_argument("--write-docs", action="store_true",
                    help="write the table into docs/testing.md (a full run only)")
    ap.add_argument("--keep", action="store_true", help="keep the mutated copies")
    ap.add_argument("--first-only", action="store_true",
                    help="run only each mutant's likeliest killers (to try a new test quickly; "
                         "'survived' then means only that they missed it)")
    return ap.parse_args(argv)


def main(argv: list[str]) -> int:
    args = parse(argv)
    family = rounding_mutants(ROOT) if args.rounding_calls else MUTANTS
    problems = check_catalog(family)
    if problems:
        print("\n".join(problems), file=sys.stderr)
        return 2
    if args.list:
        print(listing(family))
        return 0
    unknown = sorted(set(args.only) - {m.name for m in family})
    if unknown or ((args.only or args.first_only) and args.write_docs):
        print(f"unknown mutants: {unknown}" if unknown else
              "--write-docs records a full run: leave out --only and --first-only",
              file=sys.stderr)
        return 2
    chosen = [m for m in family if not args.only or m.name in args.only]
    work = Path(tempfile.mkdtemp(prefix="certq-mutants-"))
    t0 = time.perf_counter()
    try:
        run = Run(work, work / "cache", args.timeout, args.keep, args.first_only)
        seed_cache(run.cache)
        run.clean = run.fresh("clean")
        found = [f for f in imports_copy(run.clean, run.cache) if not f.startswith(
            str(run.clean))]
        if found:
            raise SystemExit(f"the copy imports {found}, not its own files")
        results = run_all(chosen, run, args.jobs)
    finally:
        if args.keep:
            print(f"the copies are in {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)
    print(table(results))
    command = "python tests/mutants/run.py" + "".join(f" {a}" for a in argv)
    if args.json:
        args.json.write_text(json.dumps([asdict(r) for r in results], indent=1))
    if args.write_docs:
        write_docs(results, command, (time.perf_counter() - t0) / 60, args.rounding_calls)
    return 0 if all(r.status == "killed" for r in results) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
