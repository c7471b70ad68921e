"""Does the derived EKF history drop frames the former fixed 0.1 s history kept?

``controller.estimation.ekf_history_s = 0`` derives each EKF's ring-buffer length from the
cameras (``stereo_vs.controller.ekf_history_s``: latency + period + two controller ticks,
32 ms for 30 ms cameras) where 0.1 s was fixed before. A frame older than the history is
dropped; this runs every bundled scenario for ``--seconds`` (at most its duration) with the
derived length and with 0.1 s and reports, per marker, the EKF's ``dropped_count`` and
``accepted_count`` at the end (``{marker}_estimate_status``). Pass: equal counts everywhere.
Not a timing benchmark. Usage::

    python3 benchmarks/ekf_history.py [--seconds 3]

writes ``benchmarks/results/ekf_history.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pydrake.systems.analysis import Simulator

from stereo_vs import measurement
from stereo_vs.control.estimator_step import STATUS_INDEX
from stereo_vs.controller import ekf_history_s
from stereo_vs.scenario import bundled_scenarios, load_scenario
from stereo_vs.simulation import build_simulation

RESULT = Path(__file__).resolve().parent / "results" / "ekf_history.json"
LENGTHS = {"derived": [], "fixed_0.1s": ["controller.estimation.ekf_history_s=0.1"]}


def counts(name: str, seconds: float, overrides: list[str]) -> dict:
    """Each marker's dropped and accepted frame counts after ``seconds`` of ``name``."""
    duration = min(seconds, load_scenario(name).duration_s)
    scenario = load_scenario(name, [f"duration_s={duration}", *overrides])
    sim = build_simulation(scenario)
    simulator = Simulator(sim.diagram)
    simulator.Initialize()
    simulator.AdvanceTo(duration)
    controller = sim.controller.diagram
    context = controller.GetMyContextFromRoot(simulator.get_context())
    out = {}
    for m in measurement.MARKERS:
        status = controller.GetOutputPort(f"{m}_estimate_status").Eval(context)
        out[m] = {key: int(status[STATUS_INDEX[f"{key}_count"]])
                  for key in ("dropped", "accepted")}
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    args = parser.parse_args()
    rows = {}
    for name, _ in bundled_scenarios():
        row = {"derived_history_s": ekf_history_s(load_scenario(name))}
        row.update({label: counts(name, args.seconds, extra) for label, extra in LENGTHS.items()})
        row["same_counts"] = row["derived"] == row["fixed_0.1s"]
        rows[name] = row
        print(name, json.dumps(row), flush=True)
    result = {"benchmark": "ekf_history", "simulated_seconds_at_most": args.seconds,
              "all_same": all(r["same_counts"] for r in rows.values()), "scenarios": rows}
    RESULT.parent.mkdir(exist_ok=True)
    RESULT.write_text(json.dumps(result, indent=2) + "\n")
    print("all the same:", result["all_same"])


if __name__ == "__main__":
    main()
