"""Real-time factor of the whole ``tx90_circle`` simulation, and where a 1 ms tick goes.

Runs the bundled ``tx90_circle`` scenario (pinhole cameras) for ``--seconds`` of simulated
time twice:

- ``plain``: nothing wrapped; the real-time factor is ``sim_time / wall_time`` (and the same
  with process CPU time, less sensitive to the other work on this machine).
- ``timed``: every LeafSystem callback of ``stereo_vs`` (every method whose first or second
  argument after ``self`` is ``context``: output calculations, cache entries, events such as
  the fused controller's ``_tick`` and ``_kabsch_update``, their helpers) is wrapped like
  ``camera_chain.ExclusiveTimer`` (exclusive time: nested upstream callbacks reached through
  ``Eval`` are subtracted) but with CPU time, reported per system name as microseconds per
  1 ms tick and calls per tick (less the timer's own cost per call, measured first: reading
  the thread clock is a system call, ~5 us on this machine). Whatever is not in a Python
  callback (plant, SceneGraph, Drake's framework) is ``other_us_per_tick`` (timed CPU time
  per tick minus the callbacks and the timers' own cost).

With ``--baseline DIR`` (another checkout's root, e.g. the main branch), the ``plain`` run is
repeated ``--repeats`` times alternately for this checkout and for DIR, each in a fresh
process (``PYTHONPATH`` set to the checkout), and ``comparison`` reports each side's best
and median real-time factor and their ratio: on a shared machine only a ratio measured in
one run means something.

Target (ISSUE): real-time factor >= 2.0 on this 2-core machine. Provisional: 2 shared
cores, other helpers run simulations at the same time. Usage::

    python3 benchmarks/realtime_factor.py [--seconds 3] [--scenario tx90_circle]
                                          [--baseline DIR [--repeats 3]]

writes ``benchmarks/results/realtime_factor.json``.
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import LeafSystem

sys.path.insert(0, str(Path(__file__).resolve().parent))
from camera_chain import ExclusiveTimer  # noqa: E402  (benchmarks/ is not a package)

from stereo_vs import station as station_module  # noqa: E402
from stereo_vs import systems  # noqa: E402
from stereo_vs.scenario import load_scenario  # noqa: E402
from stereo_vs.simulation import build_simulation  # noqa: E402

RESULT = Path(__file__).resolve().parent / "results" / "realtime_factor.json"
TARGET_RTF = 2.0


def leaf_system_classes():
    """Every LeafSystem class defined in ``stereo_vs.systems.*`` and ``stereo_vs.station``."""
    import importlib
    import pkgutil

    modules = [station_module] + [
        importlib.import_module(f"{systems.__name__}.{info.name}")
        for info in pkgutil.iter_modules(systems.__path__)
    ]
    for module in modules:
        for _, cls in inspect.getmembers(module, inspect.isclass):
            if issubclass(cls, LeafSystem) and cls.__module__ == module.__name__:
                yield cls


class PerSystemTimer(ExclusiveTimer):
    """ExclusiveTimer keyed by the system's name (``self.get_name()``), not the method, and
    counting CPU time of this thread (``time.thread_time_ns``): on a shared machine the
    wall clock also counts the time other processes hold the core."""

    def overhead_ns(self) -> float:
        """CPU time [ns] one wrapped call adds (two readings of the thread clock, a system
        call here, and the bookkeeping), measured on an empty method: subtracted per call."""
        class Probe:
            def get_name(self):
                return "probe"

        saved = self.samples.pop("probe", None)
        empty = self.wrap("probe", lambda system: None)
        probe, calls = Probe(), 2000
        start = time.thread_time_ns()
        for _ in range(calls):
            empty(probe)
        elapsed = time.thread_time_ns() - start
        self.samples.pop("probe")
        if saved is not None:
            self.samples["probe"] = saved
        return elapsed / calls

    def wrap(self, name, function):
        def timed(system, *args, **kwargs):
            self._children_ns.append(0)
            start = time.thread_time_ns()
            try:
                return function(system, *args, **kwargs)
            finally:
                total = time.thread_time_ns() - start
                children = self._children_ns.pop()
                self.samples[system.get_name()].append(total - children)
                if self._children_ns:
                    self._children_ns[-1] += total
        return timed


def is_callback(function) -> bool:
    """A method taking ``(self, context, ...)`` (or ``(self, bound_argument, context, ...)``,
    a ``functools.partial`` callback): what Drake calls back, or a helper of it (the exclusive
    timing keeps a helper's time apart from its caller's; both count for their system)."""
    names = list(inspect.signature(function).parameters)
    return len(names) >= 2 and names[0] == "self" and "context" in names[1:3]


def install(timer):
    originals = []
    for cls in leaf_system_classes():
        for name, member in list(vars(cls).items()):
            if inspect.isfunction(member) and is_callback(member):
                originals.append((cls, name, member))
                setattr(cls, name, timer.wrap(name, member))
    return originals


def restore(originals):
    for cls, name, original in originals:
        setattr(cls, name, original)


def run(scenario_name: str, seconds: float) -> dict:
    """Builds the scenario's simulation as ``run_scenario`` does and times ``AdvanceTo`` only
    (wall clock and CPU time of this thread; building the Diagrams is not counted)."""
    scenario = load_scenario(scenario_name, [f"duration_s={seconds}"])
    simulator = Simulator(build_simulation(scenario).diagram)
    simulator.Initialize()
    wall, cpu = time.perf_counter(), time.thread_time()
    simulator.AdvanceTo(seconds)
    wall, cpu = time.perf_counter() - wall, time.thread_time() - cpu
    return {"sim_time_s": seconds, "wall_time_s": wall, "cpu_time_s": cpu,
            "realtime_factor": seconds / wall, "realtime_factor_cpu": seconds / cpu,
            "wall_us_per_tick": 1e3 * wall / seconds, "cpu_us_per_tick": 1e3 * cpu / seconds}


def run_in_checkout(root: Path, scenario_name: str, seconds: float) -> dict:
    """:func:`run` in a fresh process importing ``stereo_vs`` from the checkout ``root``."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    command = [sys.executable, str(Path(__file__).resolve()), "--plain-only",
               "--seconds", str(seconds), "--scenario", scenario_name]
    done = subprocess.run(command, env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def compare(baseline: Path, scenario_name: str, seconds: float, repeats: int) -> dict:
    """Alternating fresh-process runs of this checkout and ``baseline``; best and median."""
    here = Path(__file__).resolve().parent.parent
    runs = {"this": [], "baseline": []}
    for _ in range(repeats):
        for side, root in (("baseline", baseline), ("this", here)):
            runs[side].append(run_in_checkout(root, scenario_name, seconds))
            print(f"  {side}: RTF {runs[side][-1]['realtime_factor']:.2f} "
                  f"(CPU {runs[side][-1]['realtime_factor_cpu']:.2f})")
    out = {"baseline_root": str(baseline), "repeats": repeats}
    for side, results in runs.items():
        rtf = [r["realtime_factor"] for r in results]
        cpu = [r["realtime_factor_cpu"] for r in results]
        out[side] = {"realtime_factor_best": max(rtf), "realtime_factor_median": median(rtf),
                     "realtime_factor_cpu_best": max(cpu),
                     "realtime_factor_cpu_median": median(cpu), "runs": results}
    out["ratio_cpu_best"] = out["this"]["realtime_factor_cpu_best"] / out["baseline"][
        "realtime_factor_cpu_best"]
    out["ratio_cpu_median"] = out["this"]["realtime_factor_cpu_median"] / out["baseline"][
        "realtime_factor_cpu_median"]
    return out


def median(values) -> float:
    return float(np.median(np.asarray(values, float)))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--scenario", default="tx90_circle")
    parser.add_argument("--baseline", type=Path, default=None,
                        help="another checkout's root to compare with (same run)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--plain-only", action="store_true",
                        help="(internal) print the plain run as JSON and exit")
    args = parser.parse_args()
    if args.plain_only:
        print(json.dumps(run(args.scenario, args.seconds)))
        return

    comparison = None
    if args.baseline is not None:
        comparison = compare(args.baseline.resolve(), args.scenario, args.seconds,
                             args.repeats)
        print(f"  ratio this / baseline (CPU, best): {comparison['ratio_cpu_best']:.2f}")

    plain = run(args.scenario, args.seconds)
    ticks = args.seconds / 1e-3
    print(f"plain: RTF {plain['realtime_factor']:.2f} (CPU {plain['realtime_factor_cpu']:.2f}),"
          f" {plain['wall_us_per_tick']:.0f} us wall, {plain['cpu_us_per_tick']:.0f} us CPU per"
          " 1 ms tick")

    timer = PerSystemTimer()
    overhead_ns = timer.overhead_ns()
    originals = install(timer)
    try:
        timed = run(args.scenario, args.seconds)
    finally:
        restore(originals)
    per_system = {}
    for name, samples in sorted(timer.samples.items(), key=lambda kv: -sum(kv[1])):
        ns = np.asarray(samples, float) - overhead_ns  # the timer's own cost per call
        per_system[name] = {
            "us_per_tick": float(ns.sum() / 1e3 / ticks),
            "calls_per_tick": float(ns.size / ticks),
            "median_us_per_call": float(np.median(ns) / 1e3),
        }
    callbacks_us = sum(v["us_per_tick"] for v in per_system.values())
    # The timers' own cost, taken out of the callbacks above, is not "other" either.
    timer_us = overhead_ns / 1e3 * sum(len(v) for v in timer.samples.values()) / ticks
    timed_us = timed["cpu_us_per_tick"] - timer_us
    for name, v in per_system.items():
        print(f"  {name:32s} {v['us_per_tick']:7.1f} us/tick  {v['calls_per_tick']:5.2f} calls")
    print(f"  callbacks {callbacks_us:.0f} us/tick, rest {timed_us - callbacks_us:.0f} us/tick"
          f" (timers' own {timer_us:.0f} us/tick left out)")

    report = {
        "benchmark": "realtime_factor",
        "provisional": "2 shared cores; other work runs at the same time",
        "python": platform.python_version(),
        "machine": platform.machine(),
        "scenario": args.scenario,
        "simulated_seconds": args.seconds,
        "target_realtime_factor": TARGET_RTF,
        "plain": plain,
        "timed": {
            "cpu_us_per_tick": timed_us,  # less the timers' own cost
            "timer_overhead_us_per_tick": timer_us,
            "callbacks_us_per_tick": callbacks_us,
            "other_us_per_tick": timed_us - callbacks_us,
            "callbacks_per_tick": sum(v["calls_per_tick"] for v in per_system.values()),
            "timer_overhead_us_per_call_subtracted": overhead_ns / 1e3,
            "per_system": per_system,
        },
    }
    if comparison is not None:
        report["comparison"] = comparison
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {RESULT}")


if __name__ == "__main__":
    main()
