"""One scenario -> one Diagram (station + controller + loggers) -> one run.

The top-level Diagram wires the ``station`` to the ``controller`` by port name only; the same
``controller`` Diagram is wired to the hardware in ``hardware_interface``.

The log (``log.npz``) holds, sampled every ``scenario.log_period_s`` (N samples):

=====================  ========  ===============================================
key                    shape     meaning [units]
=====================  ========  ===============================================
t                      (N,)      simulation time [s]
q, v                   (N, 6)    joint positions [rad], velocities [rad/s]
tau_commanded          (N, 6)    the controller's torque command [N m]
tau_measured           (N, 6)    the torque the drives applied (after their limits)
p_W_target             (N, 3)    true target position [m, world]
p_W_end_effector       (N, 3)    true marker position [m, world]
X_WCl                  (N, 12)   true left-camera pose: R row-major (9), p (3)
R_ClB_true             (N, 9)    true R_Cl^b, row-major
clearance              (N, 4)    true min obstacle / self / table distance [m], elbow [deg]
R_ClB_estimate         (N, 9)    the controller's Kabsch estimate, row-major
X_s, X_s_desired       (N, 3)    end-effector / target in the 3D visual space [px]
S_s_delta              (N, 3)    the visual error surface (eq. 21) [px/s]
mode                   (N,)      supervisor mode (``stereo_vs.control.modes.Mode``)
orientation_status     (N, 5)    valid, residual [m], points, restarts, reason
torque_status          (N, 8)    saturated ticks per joint (6), total ticks, nonfinite
Theta_hat              (N, m)    adapted lumped parameters (eq. 27)
=====================  ========  ===============================================

plus ``torque_limit`` (6,) [N m], ``perturbation_times_s`` (k,), ``desired_offset_W`` (3,)
[m] (the standoff the end-effector keeps from the target, world axes), and the controller's
virtual camera, ``virtual_camera`` (7,) = [lam, o11, o21, o22 (m), fb (px/m), cx, cy (px)]
and ``R_VCl`` (9,) row-major, so ``X_s`` maps back to the controller's belief in Cl
(``metrics.virtual_to_Cl``), as constants.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from stereo_vs.controller import Controller, make_controller
from stereo_vs.robot import tx90
from stereo_vs.scenario import Scenario, perturbation_times
from stereo_vs.station import Station, advance_to, make_station

# log key -> (subsystem, port name)
STATION_LOGS = {
    "q": "tx90.position_measured",
    "v": "tx90.velocity_measured",
    "tau_measured": "tx90.torque_measured",
    "p_W_target": "truth.p_W_target",
    "p_W_end_effector": "truth.p_W_end_effector",
    "X_WCl": "truth.X_WCl",
    "R_ClB_true": "truth.R_ClB",
    "clearance": "truth.clearance",
}
CONTROLLER_LOGS = {
    "tau_commanded": "tx90.torque_commanded",
    "R_ClB_estimate": "R_ClB",
    "X_s": "X_s",
    "X_s_desired": "X_s_desired",
    "S_s_delta": "S_s_delta",
    "mode": "mode",
    "orientation_status": "orientation_status",
    "torque_status": "torque_status",
    "Theta_hat": "Theta_hat",
}
WIRED_PORTS = (
    "tx90.position_measured",
    "tx90.velocity_measured",
    "target_stereo_pixels",
    "end_effector_stereo_pixels",
)


@dataclasses.dataclass
class Simulation:
    diagram: object
    station: Station
    controller: Controller
    loggers: dict
    meshcat: object
    visualizer: object


def build_simulation(scenario: Scenario, meshcat=None) -> Simulation:
    """The top-level Diagram: station and controller wired by name, plus loggers."""
    builder = DiagramBuilder()
    station = make_station(scenario, meshcat=meshcat)
    controller = make_controller(scenario)
    s = builder.AddNamedSystem("station", station.diagram)
    c = builder.AddNamedSystem("controller", controller.diagram)
    for name in WIRED_PORTS:
        builder.Connect(s.GetOutputPort(name), c.GetInputPort(name))
    builder.Connect(c.GetOutputPort("tx90.torque_commanded"),
                    s.GetInputPort("tx90.torque_commanded"))
    # Loggers sample at t = k log_period_s, on the 1 ms grid (k * 0.01 == 10 k * 0.001 in
    # floating point for every k up to 1000 s, checked), at the end of the step that reaches
    # t. What they pull is shared with the next step where both see the same values: the
    # plant's step at t starts from the logged state (body poses, SceneGraph's poses and the
    # clearance query are reused), and state output ports (torque, mode, statuses, Theta_hat,
    # R_ClB, and every diagnostic a controller keeps as state) cost a copy. A direct-
    # feedthrough controller output cannot be reused: the plant's sampled step (an
    # unrestricted update) runs before the controller's discrete updates at t, so those see
    # the next plant state. In the Diagram build X_s and S_s_delta are such outputs: their
    # chain (kinematics, virtual camera, Jacobians, sliding-mode reference) runs once more
    # on each log tick, 0.8 callbacks per 1 ms tick on average.
    loggers = {}
    for key, port in STATION_LOGS.items():
        loggers[key] = LogVectorOutput(s.GetOutputPort(port), builder, scenario.log_period_s)
    for key, port in CONTROLLER_LOGS.items():
        loggers[key] = LogVectorOutput(c.GetOutputPort(port), builder, scenario.log_period_s)
    if c.HasOutputPort("constraint_status"):  # only with the constraint forces enabled
        loggers["constraint_status"] = LogVectorOutput(
            c.GetOutputPort("constraint_status"), builder, scenario.log_period_s)
    diagram = builder.Build()
    diagram.set_name(f"simulation:{scenario.name}")
    visualizer = None
    if meshcat is not None:
        visualizer = station.diagram.GetSubsystemByName("meshcat_visualizer(station)")
    return Simulation(diagram, station, controller, loggers, meshcat, visualizer)


@dataclasses.dataclass
class RunResult:
    scenario: Scenario
    log: dict
    sim_time_s: float
    wall_time_s: float
    replay_html: str | None


def collect_log(sim: Simulation, context, scenario: Scenario) -> dict:
    """The loggers' data as the dict documented in this module's docstring."""
    log = {}
    t = None
    for key, logger in sim.loggers.items():
        data = logger.FindLog(context)
        if t is None:
            t = data.sample_times().copy()
        values = data.data().T.copy()
        log[key] = values[:, 0] if values.shape[1] == 1 else values
    log["t"] = t
    limit = tx90.applied_torque_limit(scenario.robot.torque_limits_lifted)
    log["torque_limit_applied"] = limit
    log["torque_limit"] = tx90.TORQUE_LIMIT.copy()
    log["perturbation_times_s"] = np.asarray(perturbation_times(scenario), float)
    R_WB = sim.station.X_WB.rotation().matrix()
    log["desired_offset_W"] = R_WB @ np.asarray(scenario.controller.desired_offset_B, float)
    camera = getattr(getattr(sim, "controller", None), "camera", None)  # deploy: no controller
    if camera is not None:
        log["virtual_camera"] = np.array([camera.lam, camera.o11, camera.o21, camera.o22,
                                          camera.fb, camera.cx, camera.cy])
        log["R_VCl"] = np.asarray(camera.R_VCl, float).ravel()
    return log


def run_scenario(scenario: Scenario, meshcat=None, progress=None, realtime_rate=0.0,
                 chunk_s=0.1) -> RunResult:
    """Simulates ``scenario.duration_s``; ``progress(t_now, t_end)`` is called per chunk.

    With ``meshcat``, the run is recorded and ``replay_html`` holds Meshcat's self-contained
    page. Every random draw comes from ``scenario.seed``.
    """
    sim = build_simulation(scenario, meshcat)
    simulator = Simulator(sim.diagram)
    simulator.set_target_realtime_rate(realtime_rate)
    context = simulator.get_mutable_context()
    if sim.visualizer is not None:
        sim.visualizer.StartRecording(False)
    simulator.Initialize()
    end = scenario.duration_s
    start_wall = time.perf_counter()
    t = 0.0
    while t < end - 1e-12:
        t = min(end, t + chunk_s)
        advance_to(simulator, sim.station, t)  # attaches a mid-run payload on the way
        if progress is not None:
            progress(t, end)
    wall = time.perf_counter() - start_wall
    replay = None
    if sim.visualizer is not None:
        sim.visualizer.StopRecording()
        sim.visualizer.PublishRecording()
        replay = meshcat.StaticHtml()
    log = collect_log(sim, context, scenario)
    return RunResult(scenario, log, float(context.get_time()), wall, replay)
