"""Smoke test: every example script runs at a tiny size and writes its figures and tables."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
CASES = {
    "experiment1_policies.py": (["--cells", "30", "--fine", "40", "--episodes", "200"],
                                ["exp1_steps.md", "exp1_steps.csv", "exp1_trajectories.png",
                                 "exp1_policy_learned_low.png", "exp1_policy_exact_high.png"]),
    "experiment2_table1.py": (["--cells", "20", "--inputs", "3", "--episodes", "100"],
                              ["table1.md", "table1.csv"]),
    "experiment3_similarity.py": (["--cells", "20", "30"],
                                  ["exp3_similarity.md", "exp3_similarity.png"]),
    "van_der_pol.py": (["--episodes", "100", "--max-steps", "50", "--steps", "100"],
                       ["vdp_runs.md", "vdp_summary.csv", "vdp_uniform.png", "vdp_symbolic.png"]),
    "gym_evaluation.py": (["--grids", "60", "--episodes", "2", "--baseline-grids", "20",
                           "--baseline-episodes", "100"],
                          ["gym_mountain_car.md", "gym_mountain_car.csv"]),
    "paper_claims.py": (["--no-pytest", "--scales", "5"],
                        ["claims_theorem5.md", "claims_finer_grids.csv"]),
    "dcdc.py": (["--cells-scale", "0.2", "--runs", "5", "--steps", "50"],
                ["dcdc.csv", "dcdc.png"]),
    "scots_vehicle.py": (["--cells-scale", "0.3", "--methods", "interval"],
                         ["scots_vehicle.md", "scots_vehicle.csv"]),
    "scots_vehicle_disturbed.py": (["--cells-scale", "0.3", "--disturbances", "0", "0.05",
                                    "--runs", "20"],
                                   ["scots_vehicle_disturbed.md", "scots_vehicle_disturbed.png"]),
    "vehicle_two_targets.py": ([], ["vehicle_two_targets.png"]),
    "pendulum_reach_stay.py": ([], ["pendulum_reach_stay.png"]),
}


@pytest.mark.parametrize("script", sorted(CASES))
def test_example_runs(script: str, tmp_path: Path) -> None:
    if script == "gym_evaluation.py" and importlib.util.find_spec("gymnasium") is None:
        pytest.skip("gymnasium is not installed")
    options, outputs = CASES[script]
    run = subprocess.run([sys.executable, str(EXAMPLES / script), "--out", str(tmp_path),
                          *options], check=False, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    missing = [name for name in outputs if not (tmp_path / name).is_file()]
    assert not missing, f"{script} did not write {missing}"
