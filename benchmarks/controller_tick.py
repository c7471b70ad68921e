"""Cost of one 1 ms tick of the ``controller`` Diagram alone, on inputs from a real run.

1. Records: runs the full ``tx90_circle`` simulation (station + controller) for
   ``--seconds`` and, at every 1 ms tick, reads the four inputs the controller sees at that
   instant (``tx90.position_measured``, ``tx90.velocity_measured`` and both markers'
   ``*_stereo_pixels``) and the torque it commands after each tick, with a benchmark-only
   recorder whose 1 ms update reads them in the same Context as the controller's updates.
2. Replays: a second ``controller`` Diagram, alone in its own Simulator, gets those inputs
   with ``FixValue`` before each ``AdvanceTo(t + 1 ms)``; only the ``AdvanceTo`` is timed
   (``time.perf_counter_ns``), i.e. the discrete updates of every controller system and the
   output evaluations they pull. The replayed torque is compared with the recorded one: it
   is identical tick for tick until the first Kabsch update whose event time (30 ms k +
   1 ms, in floating point) falls an ulp off the 1 ms grid; in the full simulation such an
   update runs in a step of its own and reads the station after the 1 ms updates, which a
   replay on the 1 ms grid does not reproduce. ``identical_ticks`` reports where that
   happens; the cost per tick is unaffected.

Reports median / p99 / max per tick [us], wall clock and CPU time of this thread (the
latter leaves out the time other processes take the core: this machine is shared), over
all ticks after the first 100 (start-up),
and the same for the ticks that carry a new camera frame (every 30 ms: EKF correction,
Kabsch). Target (ISSUE): p99 <= 400 us. Provisional: 2 shared cores, other helpers run
simulations at the same time. Usage::

    python3 benchmarks/controller_tick.py [--seconds 3] [--scenario tx90_circle]

writes ``benchmarks/results/controller_tick.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from stereo_vs.controller import make_controller
from stereo_vs.scenario import load_scenario
from stereo_vs.simulation import WIRED_PORTS
from stereo_vs.station import make_station

RESULT = Path(__file__).resolve().parent / "results" / "controller_tick.json"
TARGET_P99_US = 400.0
WARM_UP_TICKS = 100
TORQUE = "tx90.torque_commanded"


class InputRecorder(LeafSystem):
    """Benchmark-only: at every tick, keeps what the controller's updates read at that tick
    (its four inputs) and its torque command before the tick's update."""

    def __init__(self, sizes: dict, h: float):
        super().__init__()
        self.samples = {name: [] for name in sizes}
        self._ports = {name: self.DeclareVectorInputPort(name, n) for name, n in sizes.items()}
        # A discrete update is handled with the same pre-update Context as the controller's.
        self.DeclarePeriodicDiscreteUpdateEvent(h, 0.0, self._update)

    def _update(self, context, discrete_state):
        for name, port in self._ports.items():
            self.samples[name].append(port.Eval(context).copy())


def record(scenario, ticks: int, h: float):
    """(inputs per tick {port: (ticks, n)}, torque command after each tick (ticks - 1, 6))."""
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", make_station(scenario).diagram)
    controller = builder.AddNamedSystem("controller", make_controller(scenario).diagram)
    for name in WIRED_PORTS:
        builder.Connect(station.GetOutputPort(name), controller.GetInputPort(name))
    builder.Connect(controller.GetOutputPort(TORQUE), station.GetInputPort(TORQUE))
    sizes = {name: station.GetOutputPort(name).size() for name in WIRED_PORTS}
    recorder = builder.AddSystem(InputRecorder({**sizes, TORQUE: 6}, h))
    for name in WIRED_PORTS:
        builder.Connect(station.GetOutputPort(name), recorder.GetInputPort(name))
    builder.Connect(controller.GetOutputPort(TORQUE), recorder.GetInputPort(TORQUE))
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    simulator.AdvanceTo((ticks - 0.5) * h)  # the updates at 0, h, ..., (ticks - 1) h
    samples = {name: np.array(v[:ticks]) for name, v in recorder.samples.items()}
    return {name: samples[name] for name in WIRED_PORTS}, samples[TORQUE][1:]


def replay(scenario, inputs, h: float):
    """Per-tick wall and CPU (this thread) time [ns] of the controller alone, and its torque
    command after each tick.

    After ``Initialize`` and after ``AdvanceTo(k h)`` the updates at k h are still pending:
    ``AdvanceTo((k + 1) h)`` handles them with the inputs fixed just before."""
    controller = make_controller(scenario).diagram
    simulator = Simulator(controller)
    context = simulator.get_mutable_context()
    ports = {name: controller.GetInputPort(name) for name in WIRED_PORTS}
    ticks = len(inputs[WIRED_PORTS[0]])
    for name, port in ports.items():
        port.FixValue(context, inputs[name][0])
    simulator.Initialize()
    torque = controller.GetOutputPort(TORQUE)
    wall_ns, cpu_ns = np.zeros(ticks), np.zeros(ticks)
    commanded = np.zeros((ticks, 6))
    for k in range(ticks):
        for name, port in ports.items():
            port.FixValue(context, inputs[name][k])
        start, start_cpu = time.perf_counter_ns(), time.thread_time_ns()
        simulator.AdvanceTo((k + 1) * h)
        wall_ns[k] = time.perf_counter_ns() - start
        cpu_ns[k] = time.thread_time_ns() - start_cpu
        commanded[k] = torque.Eval(context)
    return wall_ns, cpu_ns, commanded


def summary(ns: np.ndarray) -> dict:
    us = ns / 1e3
    return {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)),
            "max_us": float(us.max()), "mean_us": float(us.mean()), "ticks": int(us.size)}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--scenario", default="tx90_circle")
    args = parser.parse_args()
    scenario = load_scenario(args.scenario, [f"duration_s={args.seconds}"])
    h = scenario.controller.period_s
    ticks = int(round(args.seconds / h))

    inputs, recorded = record(scenario, ticks, h)
    wall_ns, cpu_ns, replayed = replay(scenario, inputs, h)
    differs = np.nonzero(np.any(replayed[:-1] != recorded, axis=1))[0]
    identical_ticks = int(differs[0]) if differs.size else len(recorded)

    frames = scenario.cameras.period_s / h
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
        "ticks_per_camera_frame": frames,
        "target_p99_us": TARGET_P99_US,
        "replayed_torque_identical_ticks": identical_ticks,
    }
    for clock, ns in (("wall", wall_ns), ("cpu", cpu_ns)):
        report[clock] = {
            "all_ticks": summary(ns[steady]),
            "ticks_without_frame": summary(ns[steady & ~with_frame]),
            "ticks_with_frame": summary(ns[steady & with_frame]),
        }
        for key, s in report[clock].items():
            print(f"{clock:4s} {key:20s} median {s['median_us']:6.0f} us  p99 {s['p99_us']:6.0f}"
                  f" us  max {s['max_us']:6.0f} us  ({s['ticks']} ticks)")
    print(f"replayed torque identical to the recorded one for the first {identical_ticks} of "
          f"{len(recorded)} ticks")
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {RESULT}")


if __name__ == "__main__":
    main()
