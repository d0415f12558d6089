"""Where one build's time goes: cProfile of the gym car's ``jacobian`` build at 300 x 300 x 3.

The least total of 5 profiled builds (after 3 warm-up builds, kernels cached); cumulative
seconds of the stages, which nest (the tapes and the radii are part of the successor boxes).
Profiling adds overhead, so the total is above the benchmark's figure.

    OMP_NUM_THREADS=1 PYTHONPATH=. python benchmarks/build_profile.py
"""

from __future__ import annotations

import cProfile
import pstats

import certq

STAGES = {
    "enclosures.py:successor_boxes": "successor boxes, all told",
    "compiled.py:__call__": "interval tapes, compiled (image, centre, Jacobian)",
    "inclusion.py:output_value": "NaN check of tape outputs",
    "enclosures.py:_scaled_sum": "radii (Jacobian magnitudes times half-widths)",
    "successors.py:index_ranges": "index ranges of the successor boxes",
    "successors.py:write_ids": "successor ids (compiled)",
}


def main() -> None:
    model = certq.load_model("mountain_car_gym")
    values = [[-1.0], [0.0], [1.0]]
    for _ in range(3):
        certq.abstract(model, cells=(300, 300), input_values=values)
    best = None
    for _ in range(5):
        profile = cProfile.Profile()
        profile.enable()
        certq.abstract(model, cells=(300, 300), input_values=values)
        profile.disable()
        stats = pstats.Stats(profile)
        if best is None or stats.total_tt < best.total_tt:
            best = stats
    print(f"| stage | cumulative CPU s |\n|---|---:|\n| whole build (profiled) | {best.total_tt:.3f} |")
    found = {f"{f.split('/')[-1]}:{name}": v[3] for (f, _, name), v in best.stats.items()}
    for key, label in STAGES.items():
        print(f"| {label} | {found.get(key, 0.0):.3f} |")


if __name__ == "__main__":
    main()
