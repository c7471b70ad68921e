"""Cost of one 1 ms tick of the ``controller`` alone, both builds, on inputs from a real run.

1. Records: runs the full ``tx90_circle`` simulation (station + controller) for
   ``--seconds`` and, at every 1 ms tick, keeps the four inputs the controller sees at that
   instant (``tx90.position_measured``, ``tx90.velocity_measured`` and both markers'
   ``*_stereo_pixels``) and the torque it commands after each tick
   (:mod:`stereo_vs.systems.controller_replay`).
2. Replays: each build (``controller.build``: ``diagram``, one LeafSystem per element;
   ``fused``, one LeafSystem calling the same steps), alone in its own Simulator, gets those
   inputs with ``FixValue`` before each ``AdvanceTo(t + 1 ms)``; only the ``AdvanceTo`` is
   timed (``time.perf_counter_ns``): the discrete updates and the output evaluations they
   pull. The builds are replayed in alternating rounds (``--rounds``, default 2) so that
   both see the same machine load; the per-tick time is the minimum over the rounds.
   Each replayed torque is compared with the recorded one, tick by tick
   (``replayed_torque_identical_ticks``: all of them, for both builds).

Reports median / p99 / max per tick [us], wall clock and CPU time of this thread (the
latter leaves out the time other processes take the core: this machine is shared), over
all ticks after the first 100 (start-up), and the same for the ticks that carry a new camera
frame (every 30 ms: EKF correction, Kabsch), plus the diagram / fused ratio of the medians
and p99s. Targets (ISSUE): fused p99 <= 500 us over all ticks, median <= 250 us.
Provisional: 2 shared cores, other work runs at the same time. With ``--baseline DIR``
(another checkout's root, e.g. the main branch) the whole measurement is first repeated
``--repeats`` times alternately for DIR and this checkout, each in a fresh process
(``PYTHONPATH`` set to the checkout), and ``comparison`` holds each side's best CPU median
and p99 per build and their ratio: on a loaded machine only a ratio measured in one run
means something. Usage::

    python3 benchmarks/controller_tick.py [--seconds 3] [--scenario tx90_circle] [--rounds 2]
                                          [--baseline DIR [--repeats 2]]

writes ``benchmarks/results/controller_tick.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np

from stereo_vs.controller import BUILDS, make_controller
from stereo_vs.scenario import load_scenario
from stereo_vs.simulation import WIRED_PORTS
from stereo_vs.station import make_station
from stereo_vs.systems.controller_replay import TORQUE, record, replay

RESULT = Path(__file__).resolve().parent / "results" / "controller_tick.json"
TARGET_P99_US = 500.0
TARGET_MEDIAN_US = 250.0
WARM_UP_TICKS = 100


def summary(ns: np.ndarray) -> dict:
    us = ns / 1e3
    return {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)),
            "max_us": float(us.max()), "mean_us": float(us.mean()), "ticks": int(us.size)}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--scenario", default="tx90_circle")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--baseline", type=Path, default=None,
                        help="another checkout's root to compare with (same run)")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--json-only", action="store_true",
                        help="(internal) print the report as JSON, write nothing")
    args = parser.parse_args()
    comparison = None
    if args.baseline is not None:
        comparison = compare(args.baseline.resolve(), args)
    report = measure(args, quiet=args.json_only)
    if args.json_only:
        print(json.dumps(report))
        return
    if comparison is not None:
        report["comparison"] = comparison
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {RESULT}")


def compare(baseline: Path, args) -> dict:
    """Alternating fresh-process runs (record and replay, both builds) of this checkout and
    ``baseline`` (``PYTHONPATH`` set to each root): per side the best (smallest) median and
    p99 of each build's thread CPU time per tick over the repeats, and this / baseline."""
    here = Path(__file__).resolve().parent.parent
    command = [sys.executable, str(Path(__file__).resolve()), "--json-only", "--seconds",
               str(args.seconds), "--scenario", args.scenario, "--rounds", str(args.rounds)]
    runs = {"baseline": [], "this": []}
    for _ in range(args.repeats):
        for side, root in (("baseline", baseline), ("this", here)):
            done = subprocess.run(command, env={**os.environ, "PYTHONPATH": str(root)},
                                  capture_output=True, text=True, check=True)
            runs[side].append(json.loads(done.stdout.strip().splitlines()[-1]))
            fused = runs[side][-1]["fused"]["cpu"]["all_ticks"]
            print(f"  {side}: fused CPU median {fused['median_us']:.0f} us, "
                  f"p99 {fused['p99_us']:.0f} us")
    out = {"baseline_root": str(baseline), "repeats": args.repeats}
    for side, reports in runs.items():
        out[side] = {build: {f"{ticks}_{stat}": min(r[build]["cpu"][ticks][stat]
                                                    for r in reports)
                             for ticks in ("all_ticks", "ticks_with_frame")
                             for stat in ("median_us", "p99_us")} for build in BUILDS}
    out["this_over_baseline"] = {
        build: {key: out["this"][build][key] / out["baseline"][build][key]
                for key in out["this"][build]} for build in BUILDS}
    for build, ratios in out["this_over_baseline"].items():
        print(f"  this / baseline, {build} (CPU, best of {args.repeats}): " + ", ".join(
            f"{key} {value:.2f}" for key, value in ratios.items()))
    return out


def measure(args, quiet=False) -> dict:
    """Records a run, replays it into both builds; the report (printed unless ``quiet``)."""
    scenario = load_scenario(args.scenario, [f"duration_s={args.seconds}"])
    h = scenario.controller.period_s
    ticks = int(round(args.seconds / h))
    inputs, recorded = record(make_station(scenario).diagram,
                              make_controller(scenario).diagram, WIRED_PORTS, ticks, h)

    k = np.arange(ticks)
    with_frame = np.zeros(ticks, bool)
    # the ticks on which a new camera frame reaches the controller's inputs
    pixels = np.concatenate([inputs[name] for name in WIRED_PORTS[2:]], axis=1)
    with_frame[1:] = np.any(pixels[1:] != pixels[:-1], axis=1)
    steady = k >= WARM_UP_TICKS
    report = {
        "benchmark": "controller_tick",
        "provisional": "2 shared cores; other work runs at the same time",
        "python": platform.python_version(),
        "machine": platform.machine(),
        "scenario": args.scenario,
        "simulated_seconds": args.seconds,
        "period_s": h,
        "ticks_per_camera_frame": scenario.cameras.period_s / h,
        "recorded_with_build": scenario.controller.build,
        "rounds": args.rounds,
        "target_p99_us": TARGET_P99_US,
        "target_median_us": TARGET_MEDIAN_US,
    }
    times = {build: {"wall": np.full(ticks, np.inf), "cpu": np.full(ticks, np.inf)}
             for build in BUILDS}
    identical = {}
    for _ in range(args.rounds):
        for build in BUILDS:
            out, wall_ns, cpu_ns = replay(make_controller(scenario, build).diagram, inputs, h)
            times[build]["wall"] = np.minimum(times[build]["wall"], wall_ns)
            times[build]["cpu"] = np.minimum(times[build]["cpu"], cpu_ns)
            identical[build] = int(np.all(out[TORQUE][:-1] == recorded, axis=1).sum())
    for build in BUILDS:
        report[build] = {"replayed_torque_identical_ticks": identical[build],
                         "recorded_ticks": len(recorded)}
        for clock in ("wall", "cpu"):
            ns = times[build][clock]
            report[build][clock] = {
                "all_ticks": summary(ns[steady]),
                "ticks_without_frame": summary(ns[steady & ~with_frame]),
                "ticks_with_frame": summary(ns[steady & with_frame]),
            }
            for key, s in report[build][clock].items():
                if not quiet:
                    print(f"{build:7s} {clock:4s} {key:20s} median {s['median_us']:6.0f} us  "
                          f"p99 {s['p99_us']:6.0f} us  max {s['max_us']:6.0f} us  "
                          f"({s['ticks']} ticks)")
        if not quiet:
            print(f"{build}: replayed torque identical to the recorded one on "
                  f"{identical[build]} of {len(recorded)} ticks")
    for clock in ("wall", "cpu"):
        d, f = report["diagram"][clock]["all_ticks"], report["fused"][clock]["all_ticks"]
        report[f"diagram_over_fused_{clock}"] = {
            "median": d["median_us"] / f["median_us"], "p99": d["p99_us"] / f["p99_us"]}
        if not quiet:
            print(f"diagram / fused ({clock}): median {d['median_us'] / f['median_us']:.2f}x, "
                  f"p99 {d['p99_us'] / f['p99_us']:.2f}x")
    return report


if __name__ == "__main__":
    main()
