"""Metrics and run times of the Section IV constraint scenarios, with and without their force.

Runs ``hri_singularity``, ``hri_table``, ``hri_self_collision`` and ``hri_obstacle`` (paper
Fig. 5a-b, 6c-f) as bundled, then each again with its force switched off (the must-fail
twins of ``tests/test_hri_constraints.py``, here over the full duration so both rows cover
the same motion), and records per run: the true minimum clearances and elbow margin, the
time in contact (negative true clearance) per category, the final and largest task error,
the RMS joint 1-3 speed and q3's peak-to-peak over the last 0.5 s, and the wall time.
Provisional: 2 shared cores. Usage::

    python3 benchmarks/hri_constraints.py

writes ``benchmarks/results/hri_constraints.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path

import numpy as np

from stereo_vs.metrics import CLEARANCE_KEYS, compute_metrics
from stereo_vs.scenario import load_scenario
from stereo_vs.simulation import run_scenario

RESULT = Path(__file__).resolve().parent / "results" / "hri_constraints.json"
#: scenario -> the force its twin switches off
SCENARIOS = {
    "hri_singularity": "elbow",
    "hri_table": "table",
    "hri_self_collision": "self_collision",
    "hri_obstacle": "obstacles",
}
STILL_WINDOW_S = 0.5


def _round(x, digits=4):
    return None if x is None else round(float(x), digits)


def run(name: str, overrides: list[str]) -> dict:
    scenario = load_scenario(name, overrides)
    result = run_scenario(scenario)
    log = result.log
    m = compute_metrics(log, scenario, result.wall_time_s)
    t = np.asarray(log["t"], float)
    dt = float(np.median(np.diff(t)))
    clearance = np.asarray(log["clearance"], float)
    still = t >= t[-1] - STILL_WINDOW_S
    speed = np.degrees(np.asarray(log["v"], float)[still, :3])
    return {
        "overrides": overrides,
        **{key: _round(m[key]) for key in CLEARANCE_KEYS},
        "contact_time_s": {key.removeprefix("min_").removesuffix("_m"):
                           _round(np.count_nonzero(clearance[:, k] < 0.0) * dt, 3)
                           for k, key in enumerate(CLEARANCE_KEYS[:3])},
        "final_task_error_mm": _round(m["final_task_error_mm"], 1),
        "max_task_error_mm": _round(m["max_task_error_mm"], 1),
        "still_window_joint_speed_rms_deg_s": [_round(x, 2) for x in
                                               np.sqrt(np.mean(speed ** 2, axis=0))],
        "still_window_q3_peak_to_peak_deg": _round(
            np.ptp(np.degrees(np.asarray(log["q"], float)[still, 2])), 2),
        "nan_detected": m["nan_detected"],
        "sim_time_s": m["sim_time_s"],
        "wall_time_s": _round(m["wall_time_s"], 2),
        "realtime_factor": _round(m["realtime_factor"], 3),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.parse_args()
    results = {}
    for name, force in SCENARIOS.items():
        results[name] = {
            "with_force": run(name, []),
            "force_off": run(name, [f"controller.constraints.{force}.enabled=false"]),
        }
        for case, row in results[name].items():
            print(f"{name:20s} {case:10s} " + ", ".join(
                f"{k} {row[k]}" for k in (*CLEARANCE_KEYS, "final_task_error_mm",
                                          "wall_time_s")))
    report = {
        "benchmark": "hri_constraints",
        "provisional": "2 shared cores; other work runs at the same time",
        "python": platform.python_version(),
        "machine": platform.machine(),
        "scenarios": results,
    }
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {RESULT}")


if __name__ == "__main__":
    main()
