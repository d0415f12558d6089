"""The paper's claims checked by numbers: Theorem 3, Theorem 5, and finer grids tightening.

* Theorem 3 (q_low <= q <= q_high): runs ``pytest tests/test_theorem3.py`` (exhaustive
  6-step lookahead of the true models over every input sequence, over 10^4 sampled pairs per
  model) and reports its outcome; ``--no-pytest`` skips it.
* Theorem 5 (gap <= L_x^(k) eta + L_u^(k) mu): the counterexample of docs/theory.md, x' = 0.55,
  g = x on [0, 1], 10 cells of width W = 0.1, one input, gamma 0.9: the exact gap of
  ``certq.solve(iterations=k)`` against ``certq.paper_bound`` read with eta = W / 2 (the
  transition relation's radius) and eta = W (the proof's width).
* Finer grids: at eta = mu = 1/10, 1/20, 1/40 (``certq.certify``, gamma 0.9) the Van der Pol
  model and a contracting scalar map (no goal, invariant box: Theorem 5's setting): the
  a-posteriori epsilon, the mean gap, the corrected a-priori bound and the paper's bound.

    python examples/paper_claims.py [--out DIR] [--no-pytest] [--scales 10 20 40]

About 2 minutes at the default size on a 2-core machine (the pytest run is most of it).
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import casadi as ca
from _common import THREE, log, parser, write_table

import certq

ROOT = Path(__file__).resolve().parents[1]


def theorem3(out: Path) -> None:
    """Run the Theorem 3 acceptance test and tabulate its outcome."""
    t0 = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                          str(ROOT / "tests" / "test_theorem3.py")], check=False,
                         capture_output=True, text=True, cwd=ROOT)
    last = run.stdout.strip().splitlines()[-1] if run.stdout.strip() else run.stderr[-200:]
    log(f"tests/test_theorem3.py: {last}")
    write_table(out, "claims_theorem3", ["test", "outcome", "seconds"],
                [["tests/test_theorem3.py", last, f"{time.perf_counter() - t0:.0f}"]])


def theorem5(out: Path, gamma: float = 0.9, cells: int = 10) -> None:
    """Exact gaps of the constant-map counterexample against the paper's bound."""
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    model = certq.Model(x, u, dynamics=0 * x + 0.55, state_bounds=([0.0], [1.0]),
                        input_bounds=([-1.0], [1.0]), reward=x[0], name="constant_map")
    abst = certq.abstract(model, cells=[cells], input_values=[[0.0]])
    constants = {"L_fx": 0.0, "L_fu": 0.0, "L_gx": 1.0, "L_gu": 0.0}
    width = 1.0 / cells
    rows = []
    for k in (1, 2, 3, 5, 10, 50, None):
        sol = certq.solve(abst, gamma) if k is None else certq.solve(abst, gamma, iterations=k)
        gap = float((sol.q_high - sol.q_low).max())
        half = certq.paper_bound(constants, gamma, k, width / 2, 0.0)
        full = certq.paper_bound(constants, gamma, k, width, 0.0)
        exact = width * (1 - gamma ** k) / (1 - gamma) if k else width / (1 - gamma)
        rows.append(["fixed point" if k is None else k, gap, exact, half, full,
                     "fails" if gap > full * (1 + 1e-9) else "holds"])
    write_table(out, "claims_theorem5",
                ["k", "exact gap (solve)", "W (1 - gamma^k) / (1 - gamma)",
                 "paper bound, eta = W/2", "paper bound, eta = W", "paper's claim"], rows)


def contracting() -> certq.Model:
    """x' = 0.5 x + 0.1 u on [-1, 1], g = -x^2: no goal, the box is invariant, so Theorem 5's
    assumptions hold and every a-priori bound is finite."""
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    return certq.Model(x, u, dynamics=0.5 * x + 0.1 * u, state_bounds=([-1.0], [1.0]),
                       input_bounds=([-1.0], [1.0]), reward=-x[0] ** 2, name="contracting")


def finer_grids(out: Path, scales: list[int]) -> None:
    """Certificates at eta = mu = 1/scale: Van der Pol (goal, leaves the box) and the
    contracting map (Theorem 5's setting)."""
    rows = []
    for name, model, shape in (("van_der_pol", certq.load_model("van_der_pol"), (4, 6)),
                               ("contracting", contracting(), (2,))):
        for s in scales:
            cells = tuple(k * s for k in shape)
            cert = certq.certify(model, cells=cells, input_values=THREE, gamma=0.9)
            sol = cert.solution
            live = ~cert.abstraction.terminal
            mean = float((sol.sound_high - sol.sound_low)[live].mean())
            rows.append([name, f"1/{s}", " x ".join(map(str, cells)), cert.epsilon, mean,
                         cert.epsilon_apriori, cert.epsilon_paper, 2 * cert.epsilon_paper])
            log(f"{name} {cells}: epsilon {cert.epsilon:.4g}, mean gap {mean:.4g}")
    write_table(out, "claims_finer_grids",
                ["model", "eta = mu", "cells", "epsilon = max gap (a posteriori, sound)",
                 "mean gap", "corrected a-priori bound", "paper bound (half-width)",
                 "paper bound (width)"], rows)


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--no-pytest", action="store_true", help="skip the Theorem 3 test run")
    p.add_argument("--scales", type=int, nargs="+", default=[10, 20, 40],
                   help="Van der Pol grids eta = mu = 1/scale")
    args = p.parse_args()
    if not args.no_pytest:
        theorem3(args.out)
    theorem5(args.out)
    finer_grids(args.out, args.scales)


if __name__ == "__main__":
    main()
