"""Sweep throughput with 1 and 2 Dask workers, and the engine's per-case overhead.

The same sweep (``tx90_circle``, 1 s simulated per case, pixel noise 0.3 / 1.0 px x seeds 1-4:
8 cases) runs through :func:`stereo_vs.sweep.engine.run_sweep` on a fresh ``LocalCluster``
of 1, then 2, single-threaded worker processes, each into its own empty folder. The clock runs
from the first dispatch to the last result (cluster start and the workers' first import
excluded: ``run_sweep`` warms every worker up first). Reported:

- ``throughput_cases_per_min`` per worker count and their ratio (issue 10 target: 2 workers
  >= 1.7x one worker on this 2-core machine);
- per case, from its row: ``case_wall_time_s`` (the call in the worker) minus the metric
  ``wall_time_s`` (the simulation's own ``AdvanceTo`` time) = ``in_worker_overhead_s``
  (scenario parsing, building the Diagram, metrics);
- ``case_wall_over_cpu_median``: a case's wall time over its process CPU time; above 1 the
  worker waited for a core, so a ratio below target with this well above 1 in the 2-worker
  run says the machine was busy, not that the engine does not scale;
- ``dispatch_overhead_s_per_case``: (workers x sweep wall time - sum of the cases' in-worker
  times) / cases, the time a worker was not running a case (scheduling, transfers, the
  client writing rows, and the tail where one worker waits for the other).

Ratios within one run are meaningful on a busy machine; absolute times are not. Usage::

    python3 benchmarks/sweep_scaling.py [--seconds 1.0] [--seeds 4] [--repeats 1]

writes ``benchmarks/results/sweep_scaling.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
from pathlib import Path

import pyarrow.parquet as pq
from distributed import Client, LocalCluster

from stereo_vs.sweep.engine import run_sweep
from stereo_vs.sweep.spec import SweepSpec, validate_spec

RESULT = Path(__file__).resolve().parent / "results" / "sweep_scaling.json"
TARGET_RATIO = 1.7


def measure(spec: SweepSpec, workers: int, out: Path) -> dict:
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      dashboard_address=":0", silence_logs=40) as cluster, \
            Client(cluster) as client:
        summary = run_sweep(spec, out, client=client, progress=False)
    rows = pq.read_table(out / "results.parquet").to_pylist()
    assert summary.failed == 0 and len(rows) == summary.executed, [r["error"] for r in rows]
    in_worker = [r["case_wall_time_s"] for r in rows]
    cpu = [r["case_cpu_time_s"] for r in rows]
    simulation = [r["wall_time_s"] for r in rows]
    overhead = [w - s for w, s in zip(in_worker, simulation, strict=True)]
    return {
        "workers": workers,
        "cases": summary.executed,
        "sweep_wall_time_s": summary.wall_s,
        "throughput_cases_per_min": 60.0 * summary.executed / summary.wall_s,
        "case_wall_time_s_median": statistics.median(in_worker),
        "case_cpu_time_s_median": statistics.median(cpu),
        # Above 1: the worker waited for a core (the machine's other load, or too many workers).
        "case_wall_over_cpu_median": statistics.median(
            w / c for w, c in zip(in_worker, cpu, strict=True)),
        "simulation_wall_time_s_median": statistics.median(simulation),
        "in_worker_overhead_s_median": statistics.median(overhead),
        "in_worker_overhead_s_max": max(overhead),
        "dispatch_overhead_s_per_case": (workers * summary.wall_s - sum(in_worker))
        / summary.executed,
        "workers_used": len({r["worker"] for r in rows}),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=1.0, help="simulated time per case")
    parser.add_argument("--seeds", type=int, default=4, help="seeds per noise level")
    parser.add_argument("--repeats", type=int, default=1,
                        help="pairs of runs, in alternating order (the ratio pools them)")
    args = parser.parse_args()
    spec = validate_spec(SweepSpec(
        description="sweep scaling benchmark", base="tx90_circle", duration_s=args.seconds,
        seeds=list(range(1, args.seeds + 1)),
        axes={"cameras.pixel_noise_std_px": [0.3, 1.0]}))
    load_before = os.getloadavg()
    # Repeats alternate the order (1, 2), (2, 1), ... so a drift of the machine's other load
    # weighs on both worker counts alike.
    orders = [(1, 2) if k % 2 == 0 else (2, 1) for k in range(args.repeats)]
    with tempfile.TemporaryDirectory() as tmp:
        runs = [measure(spec, n, Path(tmp) / f"run_{k}_workers_{n}")
                for k, order in enumerate(orders) for n in order]

    def throughput(n):
        chosen = [r for r in runs if r["workers"] == n]
        return 60.0 * sum(r["cases"] for r in chosen) / sum(r["sweep_wall_time_s"]
                                                            for r in chosen)

    ratio = throughput(2) / throughput(1)
    report = {
        "benchmark": "sweep_scaling",
        "provisional": "2 shared cores; other work runs at the same time (see load_average)",
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "load_average_1_5_15_min": {"before": load_before, "after": os.getloadavg()},
        "scenario": spec.base,
        "simulated_seconds_per_case": spec.duration_s,
        "runs": runs,
        "throughput_cases_per_min": {"1": throughput(1), "2": throughput(2)},
        "throughput_ratio_2_over_1": ratio,
        "target_ratio": TARGET_RATIO,
        "meets_target": ratio >= TARGET_RATIO,
    }
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(json.dumps(report, indent=2) + "\n")
    for run in runs:
        print(f"{run['workers']} worker(s): {run['cases']} cases in "
              f"{run['sweep_wall_time_s']:.1f} s ({run['throughput_cases_per_min']:.1f}/min); "
              f"per case {run['case_wall_time_s_median']:.2f} s in the worker, of which "
              f"{run['in_worker_overhead_s_median']:.2f} s outside the simulation, wall/cpu "
              f"{run['case_wall_over_cpu_median']:.2f}; dispatch "
              f"{run['dispatch_overhead_s_per_case']:.2f} s")
    print(f"2 workers / 1 worker: {ratio:.2f}x (target {TARGET_RATIO}x); wrote {RESULT}")


if __name__ == "__main__":
    main()
