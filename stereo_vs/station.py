"""The simulated world: the ``station`` Diagram (plant, scene, cameras, motions).

Everything here uses the TRUE parameters. The ``controller`` Diagram (``controller.py``) never
reads any of it except through the ports below, which are the same on the real robot
(``hardware_interface``).

.. pydrake_system::

    name: station
    input_ports:
    - tx90.torque_commanded
    output_ports:
    - tx90.position_measured
    - tx90.velocity_measured
    - tx90.torque_measured
    - target_stereo_pixels
    - end_effector_stereo_pixels
    - truth.p_W_target
    - truth.p_W_end_effector
    - truth.X_WCl
    - truth.R_ClB
    - truth.clearance
    - query_object

With ``target.kind: sliders`` (the interactive notebook) the station has two more inputs,
``target_offset_W`` and ``rig_offset_W`` (3 each, m, world): the person's cube at
``target.static_position`` plus the first, the rig's scheduled pose translated by the second;
unfixed inputs are zero offsets.

With ``robot.payload_kg > 0`` a rigid payload is welded to the true arm's flange
(``tx90.add_payload``); attached mid-run (``robot.payload_attach_time_s > 0``) it is massless
until :func:`advance_to` reaches that time and gives it its mass (a plant Context parameter).

Units: rad, rad/s, N m, px, m. ``truth.*`` ports exist for logging and metrics only;
``truth.clearance`` is [min obstacle distance, min self distance, min table clearance (m),
elbow margin (deg)] of the true arm (``ClearanceMonitor``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Box, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, CoulombFriction
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Demultiplexer

from stereo_vs import measurement
from stereo_vs.rig import base_pose, intrinsics_from_config, rig_extrinsics  # noqa: F401
from stereo_vs.robot import tx90
from stereo_vs.robot.controller_scene import add_obstacles
from stereo_vs.scenario import Scenario
from stereo_vs.systems.actuator import Tx90Actuator
from stereo_vs.systems.clearance_monitor import ClearanceMonitor
from stereo_vs.systems.marker_occlusion import MarkerOcclusion
from stereo_vs.systems.rendered_cameras import add_rendered_cameras
from stereo_vs.systems.stereo_cameras import PinholeStereoCameras
from stereo_vs.systems.world_motion import RigMotion, TargetMotion
from stereo_vs.vision.projection import StereoRig


def true_rig(scenario: Scenario) -> StereoRig:
    """The stereo rig the simulated cameras project with."""
    c = scenario.cameras
    R_CrCl, p_CrCl = rig_extrinsics(c.baseline_m, c.vergence_deg)
    return StereoRig(intrinsics_from_config(c.left), intrinsics_from_config(c.right),
                     R_CrCl, p_CrCl)


class MarkerPosition(LeafSystem):
    """Extracts one body point's world position from the plant's body poses.

    .. pydrake_system::

        name: MarkerPosition
        input_ports:
        - body_poses
        output_ports:
        - p_W

    ``p_W`` [m] = X_WBody * p_BodyP.
    """

    def __init__(self, plant, body, p_BodyP):
        super().__init__()
        self._index = int(body.index())
        self._p = np.asarray(p_BodyP, float)
        self._poses = self.DeclareAbstractInputPort(
            "body_poses", plant.get_body_poses_output_port().Allocate()
        )
        # Only the poses: not invalidated (nor its dependents notified) by every tick's
        # time and state changes as an all-sources output would be.
        self.DeclareVectorOutputPort("p_W", 3, self._calc,
                                     prerequisites_of_calc={self._poses.ticket()})

    def _calc(self, context, output):
        X_WBody = self._poses.Eval(context)[self._index]
        output.SetFromVector(X_WBody.multiply(self._p))


class TrueOrientation(LeafSystem):
    """R_ClB (the paper's R_Cl^b: base coordinates -> left camera) from X_WCl and X_WB.

    .. pydrake_system::

        name: TrueOrientation
        input_ports:
        - X_WCl
        output_ports:
        - R_ClB

    Output row-major (9). For metrics only: the controller estimates it (Kabsch, eq. 15).
    """

    def __init__(self, X_WB: RigidTransform):
        super().__init__()
        self._R_WB = X_WB.rotation()
        self._X_WCl = self.DeclareAbstractInputPort("X_WCl", AbstractValue.Make(RigidTransform()))
        self.DeclareVectorOutputPort("R_ClB", 9, self._calc,
                                     prerequisites_of_calc={self._X_WCl.ticket()})

    def _calc(self, context, output):
        R_WCl = self._X_WCl.Eval(context).rotation()
        output.SetFromVector((R_WCl.inverse() @ self._R_WB).matrix().ravel())


@dataclasses.dataclass
class Station:
    """The built station and handles to its parts (for tests, loggers and visualisation)."""

    diagram: object
    plant: object
    scene_graph: object
    model: object
    target_motion: TargetMotion
    rig_motion: RigMotion
    cameras: object
    rig: StereoRig
    X_WB: RigidTransform
    payload: object = None  # the payload RigidBody (robot.payload_kg > 0) or None
    payload_kg: float = 0.0
    payload_attach_time_s: float | None = None  # None: no payload, or attached from the start


def attach_payload(station: Station, root_context) -> None:
    """Give the station's payload its mass in ``root_context`` (the Diagram containing the
    station, or the station's own context): the moment the arm grips it."""
    if station.payload is None:
        raise ValueError("this station has no payload (robot.payload_kg is 0)")
    plant_context = station.plant.GetMyMutableContextFromRoot(root_context)
    tx90.set_payload_mass(station.plant, plant_context, station.payload, station.payload_kg)


def advance_to(simulator, station: Station, t: float) -> None:
    """``simulator.AdvanceTo(t)``, stopping at the payload's attach time on the way to attach it.

    The step that starts at the attach time already sees the payload's mass; deterministic
    (the same step boundary every run). The payload is handed over moving with the flange:
    the joint velocities are kept, there is no grasp impulse.
    """
    context = simulator.get_mutable_context()
    attach = station.payload_attach_time_s
    if attach is not None and context.get_time() < attach <= t:
        simulator.AdvanceTo(attach)
        attach_payload(station, context)
    simulator.AdvanceTo(t)


def add_table(plant, table) -> None:
    """The table as a welded box (illustration + proximity), top face at ``table.top_z``."""
    if not table.enabled:
        return
    size = (table.size_xy[0], table.size_xy[1], table.thickness)
    X_WT = RigidTransform([table.center_xy[0], table.center_xy[1],
                           table.top_z - 0.5 * table.thickness])
    body = plant.world_body()
    plant.RegisterVisualGeometry(body, X_WT, Box(*size), "table_visual",
                                 np.array([0.55, 0.45, 0.35, 1.0]))
    plant.RegisterCollisionGeometry(body, X_WT, Box(*size), "table_collision",
                                    CoulombFriction(0.5, 0.5))


def make_station(scenario: Scenario, meshcat=None) -> Station:
    """The ``station`` Diagram (its ports are listed in this module's docstring).

    With ``meshcat``, a MeshcatVisualizer (illustration role) is added inside it. The target
    cube's and the rig's geometry are in its SceneGraph (and ``query_object``) only with
    ``meshcat`` or rendered cameras, the two that see them.
    """
    builder = DiagramBuilder()
    r = scenario.robot
    # The plant: the TX90 with its true parameters, and the table.
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=r.time_step)
    plant.set_name("plant")
    X_WB = base_pose(scenario)
    model = tx90.add_tx90(plant, X_WB=X_WB)
    if r.torque_limits_lifted:
        # The plant itself clamps actuation to the URDF's effort limits (as a drive would); a
        # scenario that lifts the limits must lift these too, not only the actuator's clip.
        # (By name: GetJointActuatorIndices is empty before Finalize.)
        for name in tx90.JOINT_NAMES:
            actuator = plant.GetJointActuatorByName(name, model)
            plant.get_mutable_joint_actuator(actuator.index()).set_effort_limit(np.inf)
    payload, attach_time = None, None
    if r.payload_kg > 0.0:  # massless until gripped when attached mid-run
        attach_time = r.payload_attach_time_s if r.payload_attach_time_s > 0.0 else None
        payload = tx90.add_payload(plant, model, r.payload_com_m,
                                   0.0 if attach_time is not None else r.payload_kg)
    add_table(plant, scenario.table)
    add_obstacles(plant, scenario.obstacles)
    plant.Finalize()
    plant.SetDefaultPositions(model, np.radians(r.q_initial_deg))

    # The robot side of the actuators: the drive's torque limit and Coulomb friction.
    limit = tx90.applied_torque_limit(r.torque_limits_lifted)
    actuator = builder.AddNamedSystem(
        "actuator", Tx90Actuator(torque_limit=limit, coulomb=r.coulomb_friction)
    )
    state_split = builder.AddNamedSystem("state_split", Demultiplexer([6, 6]))
    builder.Connect(plant.get_state_output_port(model), state_split.get_input_port())
    builder.Connect(state_split.get_output_port(1), actuator.GetInputPort("velocity"))
    builder.Connect(actuator.GetOutputPort("actuation"), plant.get_actuation_input_port(model))

    # The world's motions: target cube and stereo rig, with their own geometry.
    # Their geometry (illustration and perception roles only: nothing collides with it) is
    # registered only when something sees it, Meshcat or the rendered cameras: SceneGraph
    # pulls every source's poses at each plant step, two Python callbacks per tick for no one.
    rig = true_rig(scenario)
    p_ClCr = -rig.R_CrCl.T @ rig.p_CrCl
    seen = scene_graph if meshcat is not None or scenario.cameras.kind != "pinhole" else None
    target_motion = builder.AddNamedSystem(
        "target_motion", TargetMotion(seen, scenario.target, seed=scenario.seed)
    )
    rig_motion = builder.AddNamedSystem("rig_motion", RigMotion(seen, scenario.cameras, p_ClCr))
    if seen is not None:
        builder.Connect(target_motion.GetOutputPort("geometry_pose"),
                        scene_graph.get_source_pose_port(target_motion.source_id()))
        builder.Connect(rig_motion.GetOutputPort("geometry_pose"),
                        scene_graph.get_source_pose_port(rig_motion.source_id()))

    # The red marker on the tool: what the cameras see of the end-effector.
    marker_body = plant.GetBodyByName(tx90.MARKER_FRAME, model)
    marker = builder.AddNamedSystem(
        "marker_position", MarkerPosition(plant, marker_body, tx90.p_MarkerFrame_Marker)
    )
    builder.Connect(plant.get_body_poses_output_port(), marker.get_input_port())

    # The cameras (30 ms): pinhole projection of the true points (seeded noise, dropouts), or
    # rendered images (RgbdSensor, VTK) and an OpenCV colour-blob tracker; same output ports.
    c = scenario.cameras
    if c.kind == "pinhole":
        cameras = builder.AddNamedSystem(
            "cameras",
            PinholeStereoCameras(
                rig, period_s=c.period_s, latency_s=c.latency_s,
                pixel_noise_std_px=c.pixel_noise_std_px,
                dropout_probability=c.dropout_probability, seed=scenario.seed,
            ),
        )
        builder.Connect(target_motion.GetOutputPort("p_W_target_visible"),
                        cameras.GetInputPort("p_W_target"))
        marker_seen = marker.get_output_port()
        if c.end_effector_occlusions:  # a hand over the marker: NaN, i.e. invalid pixels
            hand = builder.AddNamedSystem("marker_occlusion",
                                          MarkerOcclusion(c.end_effector_occlusions))
            builder.Connect(marker_seen, hand.get_input_port())
            marker_seen = hand.get_output_port()
        builder.Connect(marker_seen, cameras.GetInputPort("p_W_end_effector"))
        builder.Connect(rig_motion.GetOutputPort("X_WCl"), cameras.GetInputPort("X_WCl"))
    else:
        cameras = add_rendered_cameras(builder, scene_graph, rig_motion.frame_id(), rig, c)

    # True clearances (obstacles, self, table, elbow) for metrics; evaluated at log rate only.
    clearance = builder.AddNamedSystem(
        "clearance_monitor",
        ClearanceMonitor(plant, scene_graph, model,
                         table_top_z=scenario.table.top_z if scenario.table.enabled else None),
    )
    builder.Connect(scene_graph.get_query_output_port(), clearance.GetInputPort("query_object"))
    builder.Connect(state_split.get_output_port(0), clearance.GetInputPort("q"))

    truth_R = builder.AddNamedSystem("truth_orientation", TrueOrientation(X_WB))
    builder.Connect(rig_motion.GetOutputPort("X_WCl"), truth_R.get_input_port())

    # Exported names (the robot's and the cameras' are the hardware's names too).
    builder.ExportInput(actuator.GetInputPort("tx90.torque_commanded"), "tx90.torque_commanded")
    if scenario.target.kind == "sliders":  # the interactive notebook's person and rig inputs
        builder.ExportInput(target_motion.GetInputPort("target_offset_W"), "target_offset_W")
        builder.ExportInput(rig_motion.GetInputPort("rig_offset_W"), "rig_offset_W")
    builder.ExportOutput(state_split.get_output_port(0), "tx90.position_measured")
    builder.ExportOutput(state_split.get_output_port(1), "tx90.velocity_measured")
    builder.ExportOutput(actuator.GetOutputPort("tx90.torque_measured"), "tx90.torque_measured")
    for m in measurement.MARKERS:
        builder.ExportOutput(cameras.GetOutputPort(measurement.port_name(m)),
                             measurement.port_name(m))
    builder.ExportOutput(target_motion.GetOutputPort("p_W_target"), "truth.p_W_target")
    builder.ExportOutput(marker.get_output_port(), "truth.p_W_end_effector")
    builder.ExportOutput(rig_motion.GetOutputPort("X_WCl_vector"), "truth.X_WCl")
    builder.ExportOutput(truth_R.get_output_port(), "truth.R_ClB")
    builder.ExportOutput(clearance.GetOutputPort("clearance"), "truth.clearance")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")

    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(
            builder, scene_graph, meshcat,
            MeshcatVisualizerParams(role=Role.kIllustration, prefix="station"),
        )
    diagram = builder.Build()
    diagram.set_name("station")
    return Station(diagram, plant, scene_graph, model, target_motion, rig_motion, cameras, rig,
                   X_WB, payload, float(r.payload_kg), attach_time)
