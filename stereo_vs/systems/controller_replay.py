"""Record a closed-loop run's controller inputs, and replay them into a controller alone.

Used by ``benchmarks/controller_tick.py`` (the cost of one tick) and by the tests that require
two builds of the controller to command bit-identical torques. The caller builds the
closed loop (station and controller are passed in, so this module does not depend on the
simulated world).
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

TORQUE = "tx90.torque_commanded"


class InputRecorder(LeafSystem):
    """At every tick, keeps what the controller's updates read at that tick: its inputs and
    its torque command before the tick's update (a discrete update sees the same pre-update
    Context as the controller's own updates)."""

    def __init__(self, sizes: dict, period_s: float):
        super().__init__()
        self.samples = {name: [] for name in sizes}
        self._ports = {name: self.DeclareVectorInputPort(name, n) for name, n in sizes.items()}
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self._update)

    def _update(self, context, discrete_state):
        for name, port in self._ports.items():
            self.samples[name].append(port.Eval(context).copy())


def record(station, controller, port_names, ticks: int, period_s: float):
    """Closed loop ``station`` <-> ``controller`` (Diagrams wired by ``port_names`` and the
    torque) for ``ticks`` ticks. Returns (inputs {port: (ticks, n)}, the torque command after
    each tick (ticks - 1, 6))."""
    builder = DiagramBuilder()
    s = builder.AddNamedSystem("station", station)
    c = builder.AddNamedSystem("controller", controller)
    for name in port_names:
        builder.Connect(s.GetOutputPort(name), c.GetInputPort(name))
    builder.Connect(c.GetOutputPort(TORQUE), s.GetInputPort(TORQUE))
    sizes = {name: s.GetOutputPort(name).size() for name in port_names}
    recorder = builder.AddSystem(InputRecorder({**sizes, TORQUE: 6}, period_s))
    for name in port_names:
        builder.Connect(s.GetOutputPort(name), recorder.GetInputPort(name))
    builder.Connect(c.GetOutputPort(TORQUE), recorder.GetInputPort(TORQUE))
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    simulator.AdvanceTo((ticks - 0.5) * period_s)  # the updates at 0, h, ..., (ticks - 1) h
    samples = {name: np.array(v[:ticks]) for name, v in recorder.samples.items()}
    return {name: samples[name] for name in port_names}, samples[TORQUE][1:]


def replay(controller, inputs: dict, period_s: float, outputs=(TORQUE,)):
    """Feeds ``inputs`` ({port: (ticks, n)}) into ``controller`` alone, tick by tick.

    After ``Initialize`` and after ``AdvanceTo(k h)`` the updates at k h are still pending:
    ``AdvanceTo((k + 1) h)`` handles them with the inputs fixed just before. Returns
    ({output: (ticks, n)} read after each tick, wall-clock ns per tick, thread CPU ns per
    tick); only the ``AdvanceTo`` is timed."""
    simulator = Simulator(controller)
    context = simulator.get_mutable_context()
    ports = {name: controller.GetInputPort(name) for name in inputs}
    ticks = len(next(iter(inputs.values())))
    for name, port in ports.items():
        port.FixValue(context, inputs[name][0])
    simulator.Initialize()
    out_ports = {name: controller.GetOutputPort(name) for name in outputs}
    wall_ns, cpu_ns = np.zeros(ticks), np.zeros(ticks)
    read = {name: np.zeros((ticks, port.size())) for name, port in out_ports.items()}
    for k in range(ticks):
        for name, port in ports.items():
            port.FixValue(context, inputs[name][k])
        # The wall clock inside the CPU clock: reading the thread's CPU time is a system
        # call (~5 us here), which the wall-clock interval must not contain.
        start_cpu = time.thread_time_ns()
        start = time.perf_counter_ns()
        simulator.AdvanceTo((k + 1) * period_s)
        wall_ns[k] = time.perf_counter_ns() - start
        cpu_ns[k] = time.thread_time_ns() - start_cpu
        for name, port in out_ports.items():
            read[name][k] = port.Eval(context)
    return read, wall_ns, cpu_ns
