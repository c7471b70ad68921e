"""The interactive HRI run (``notebooks/hri.ipynb``): Meshcat sliders move the person's cube and
the stereo rig while the simulation runs in real time; a Meshcat button stops it.

The station never reads Meshcat. With ``target.kind: sliders`` it has two ordinary inputs,
``target_offset_W`` and ``rig_offset_W`` [m, world] (``stereo_vs.station``); this loop fixes
them between ``AdvanceTo`` chunks, from the sliders or from a scripted function of time
(the notebook under test), so a scripted run is as deterministic as any scenario.

A slider is a step input; the loop moves each offset towards its slider value by at most
``max_speed_m_s * chunk_s`` per chunk (:func:`rate_limited`), as a hand would, so the EKF
and the controller see a bounded target speed.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from pydrake.systems.analysis import Simulator

from stereo_vs.scenario import Scenario, ScenarioError
from stereo_vs.simulation import RunResult, build_simulation, collect_log
from stereo_vs.trajectories import smoothstep

#: Slider labels in Meshcat: the cube's offset from ``target.static_position`` and the rig's
#: offset from its scheduled pose, world axes [m].
TARGET_SLIDERS = ("target x [m]", "target y [m]", "target z [m]")
RIG_SLIDERS = ("rig x [m]", "rig y [m]", "rig z [m]")
STOP_BUTTON = "Stop"
SLIDER_RANGE_M = 0.3  # each slider spans [-SLIDER_RANGE_M, SLIDER_RANGE_M]
SLIDER_STEP_M = 0.005

Offsets = Callable[[float], tuple[np.ndarray, np.ndarray]]


def scripted_offsets(t: float) -> tuple[np.ndarray, np.ndarray]:
    """A scripted person: (target offset, rig offset) [m, world] at time t [s].

    The cube circles 0.08 m around its rest position in the horizontal plane at 0.5 rad/s
    (starting at rest, offset 0 at t = 0); the rig is pushed 0.04 m along world x over the
    second second.
    """
    ramp = float(smoothstep(t))  # the circle's radius grows in over the first second
    target = 0.08 * ramp * np.array([np.sin(0.5 * t), 1.0 - np.cos(0.5 * t), 0.0])
    rig = 0.04 * float(smoothstep(t - 1.0)) * np.array([1.0, 0.0, 0.0])
    return target, rig


def rate_limited(current, goal, max_step) -> np.ndarray:
    """``current`` moved towards ``goal`` by at most ``max_step`` (Euclidean) [m]."""
    current = np.asarray(current, float)
    delta = np.asarray(goal, float) - current
    norm = float(np.linalg.norm(delta))
    if norm <= max_step:
        return current + delta
    return current + delta * (max_step / norm)


def add_controls(meshcat) -> None:
    """The six sliders (at 0) and the Stop button."""
    for name in TARGET_SLIDERS + RIG_SLIDERS:
        meshcat.AddSlider(name, -SLIDER_RANGE_M, SLIDER_RANGE_M, SLIDER_STEP_M, 0.0)
    meshcat.AddButton(STOP_BUTTON)


def remove_controls(meshcat) -> None:
    for name in TARGET_SLIDERS + RIG_SLIDERS:
        meshcat.DeleteSlider(name, strict=False)
    meshcat.DeleteButton(STOP_BUTTON, strict=False)


def slider_offsets(meshcat) -> tuple[np.ndarray, np.ndarray]:
    """(target offset, rig offset) [m] as the sliders are set now."""
    return (np.array([meshcat.GetSliderValue(n) for n in TARGET_SLIDERS]),
            np.array([meshcat.GetSliderValue(n) for n in RIG_SLIDERS]))


def run_interactive(scenario: Scenario, meshcat=None, duration_s: float | None = None,
                    offsets: Offsets | None = None, chunk_s: float = 1.0 / 30.0,
                    realtime_rate: float = 1.0, max_speed_m_s: float = 0.5,
                    progress=None) -> RunResult:
    """Runs ``scenario`` (``target.kind: sliders``) with the person and rig driven live.

    Args:
        scenario: needs ``target.kind == "sliders"``.
        meshcat: shows the run and holds the sliders and the Stop button; required unless
            both ``offsets`` and ``duration_s`` are given.
        duration_s: stop at this simulated time [s]; None: run until Stop is pressed.
        offsets: ``t -> (target offset, rig offset)`` [m, world] instead of the sliders (e.g.
            :func:`scripted_offsets`).
        chunk_s: simulated time between two readings of the controls [s].
        realtime_rate: ``Simulator.set_target_realtime_rate`` (1: real time, when the
            machine is fast enough; 0: as fast as possible).
        max_speed_m_s: the most an offset moves per second of simulated time [m/s].
        progress: ``progress(t_now)`` after each chunk.

    Returns the run's :class:`~stereo_vs.simulation.RunResult` (log up to the stop).
    """
    if scenario.target.kind != "sliders":
        raise ScenarioError("run_interactive needs target.kind: sliders")
    if meshcat is None and (offsets is None or duration_s is None):
        raise ValueError("without meshcat, give both offsets and duration_s")
    sim = build_simulation(scenario, meshcat)
    station = sim.diagram.GetSubsystemByName("station")
    ports = (station.GetInputPort("target_offset_W"), station.GetInputPort("rig_offset_W"))
    simulator = Simulator(sim.diagram)
    simulator.set_target_realtime_rate(realtime_rate)
    context = simulator.get_mutable_context()
    station_context = station.GetMyMutableContextFromRoot(context)
    current = [np.zeros(3), np.zeros(3)]
    for port, value in zip(ports, current, strict=True):
        port.FixValue(station_context, value)
    if meshcat is not None:
        add_controls(meshcat)
    clicks = meshcat.GetButtonClicks(STOP_BUTTON) if meshcat is not None else 0
    simulator.Initialize()
    start_wall = time.perf_counter()
    try:
        while duration_s is None or context.get_time() < duration_s - 1e-12:
            if meshcat is not None and meshcat.GetButtonClicks(STOP_BUTTON) > clicks:
                break
            now = context.get_time()
            goals = offsets(now) if offsets is not None else slider_offsets(meshcat)
            for k, (port, goal) in enumerate(zip(ports, goals, strict=True)):
                current[k] = rate_limited(current[k], goal, max_speed_m_s * chunk_s)
                port.FixValue(station_context, current[k])
            end = now + chunk_s if duration_s is None else min(duration_s, now + chunk_s)
            simulator.AdvanceTo(end)
            if progress is not None:
                progress(context.get_time())
    finally:
        if meshcat is not None:
            remove_controls(meshcat)
    wall = time.perf_counter() - start_wall
    log = collect_log(sim, context, scenario)
    return RunResult(scenario, log, float(context.get_time()), wall, None)
