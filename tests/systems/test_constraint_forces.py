"""ConstraintForces on the controller's own scene: ports, each force's direction (a small
motion along the torque increases the clearance it guards, by finite difference), the
mapped torque J_c^T F against an independent computation (closed-form sphere/capsule
distances here, Jacobians from a separate Drake plant), edges, damping, bad input."""

import dataclasses

import numpy as np
import pytest
from pydrake.geometry import SignedDistancePair
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import DiagramBuilder

from stereo_vs.constraints import singularity as sing
from stereo_vs.constraints.potentials import repulsive_magnitude
from stereo_vs.robot import controller_scene as cs
from stereo_vs.robot import tx90
from stereo_vs.scenario import ConstraintsConfig, ObstacleConfig, TableConfig
from stereo_vs.systems.constraint_forces import (
    FORCE_NAMES,
    STATUS,
    STATUS_NAMES,
    STATUS_SIZE,
    ConstraintForces,
    potential_from_config,
    witness_arm_first,
)

RNG_SEED = 414
Q_FAR_DEG = [-90.0, 30.0, 90.0, 0.0, -30.0, 0.0]  # the default initial pose: nothing near
Q_TABLE_DEG = [-90.0, 90.0, 60.0, 0.0, -30.0, 0.0]  # wrist 15-25 mm above the table top
Q_FOLDED_DEG = [19.0, -32.0, -128.0, 0.0, -105.0, 0.0]  # marker 37 mm from link_1
STEP = 1e-3  # [rad] length of the finite-difference motion along the torque


def config(*only, **changes):
    """Constraints enabled, with only the named forces on (all of them if none named)."""
    c = ConstraintsConfig(enabled=True)
    for name in FORCE_NAMES:
        force = getattr(c, name)
        on = (not only and name != "manipulability") or name in only
        setattr(c, name, dataclasses.replace(force, enabled=on, **changes.get(name, {})))
    return c


def make(constraints, obstacles_W=(), table=None, X_WB=None):
    X_WB = X_WB or RigidTransform()
    scene = cs.make_controller_scene(
        1.3, cs.obstacles_in_base(obstacles_W, X_WB),
        None if table is None else cs.table_in_base(table, X_WB))
    system = ConstraintForces(scene, constraints)
    return system, system.CreateDefaultContext()


def evaluate(system, context, q, v=None):
    system.GetInputPort("q").FixValue(context, np.asarray(q, float))
    system.GetInputPort("v").FixValue(context, np.zeros(6) if v is None else np.asarray(v))
    return (system.GetOutputPort("tau_constraint").Eval(context).copy(),
            system.GetOutputPort("constraint_status").Eval(context).copy())


def step_along(tau):
    return STEP * tau / np.linalg.norm(tau)


@pytest.fixture(scope="module")
def arm():
    """A separate plant (no SceneGraph) for independent kinematics."""
    plant = tx90.make_tx90_plant()
    return plant, plant.CreateDefaultContext()


def point_kinematics(arm, q, body_name, p_W):
    """(p_BodyP, J (3 x 6)) of the world point p_W fixed in the body at q."""
    plant, context = arm
    plant.SetPositions(context, q)
    frame, W = plant.GetBodyByName(body_name).body_frame(), plant.world_frame()
    X_WF = frame.CalcPoseInWorld(context)
    p_F = X_WF.inverse() @ p_W
    J = plant.CalcJacobianTranslationalVelocity(context, JacobianWrtVariable.kV, frame, p_F,
                                                W, W)
    return p_F, J


def body_point(arm, q, body_name, p_F):
    plant, context = arm
    plant.SetPositions(context, q)
    return plant.GetBodyByName(body_name).body_frame().CalcPoseInWorld(context) @ np.asarray(
        p_F, float)


# ---- ports and layout --------------------------------------------------------------------
def test_ports_and_status_layout():
    system, _ = make(config())
    assert [system.get_input_port(i).get_name() for i in range(2)] == ["q", "v"]
    assert [system.get_input_port(i).size() for i in range(2)] == [6, 6]
    assert [system.get_output_port(i).get_name() for i in range(2)] == [
        "tau_constraint", "constraint_status"]
    assert system.get_output_port(0).size() == 6
    assert system.get_output_port(1).size() == STATUS_SIZE == len(STATUS_NAMES) == 22
    assert STATUS_NAMES[:6] == ("min_obstacle_distance_m", "min_self_distance_m",
                                "min_table_clearance_m", "elbow_margin_deg", "shoulder_r_m",
                                "manipulability_m3")
    assert STATUS_NAMES[-2:] == ("ok", "bad_evaluations")
    assert system.query_range == pytest.approx(0.15)  # the obstacles' influence


def test_far_from_everything_gives_exactly_zero():
    system, context = make(config(), [ObstacleConfig()], TableConfig())
    q = np.radians(Q_FAR_DEG)
    tau, status = evaluate(system, context, q, v=np.full(6, 0.3))
    assert not np.any(tau)
    assert status[STATUS["ok"]] == 1.0
    for name in FORCE_NAMES:
        assert status[STATUS[f"{name}_active"]] == 0.0
    assert status[STATUS["elbow_margin_deg"]] == pytest.approx(90.0)
    assert status[STATUS["shoulder_r_m"]] == pytest.approx(sing.shoulder_distance(q))
    assert status[STATUS["manipulability_m3"]] == pytest.approx(sing.manipulability(q))


# ---- obstacle ----------------------------------------------------------------------------
MARKER_RADIUS, OBSTACLE_RADIUS = 0.015, 0.03


def obstacle_beyond_marker(arm, q, gap):
    """A sphere obstacle on the tool axis, ``gap`` [m] beyond the marker's surface."""
    tip = body_point(arm, q, tx90.MARKER_FRAME, [0, 0, 0])
    axis = tip - body_point(arm, q, tx90.MARKER_FRAME, [0, 0, -1])
    centre = tip + (MARKER_RADIUS + gap + OBSTACLE_RADIUS) * axis
    return ObstacleConfig(name="ball", shape="sphere", size=[OBSTACLE_RADIUS],
                          position=list(centre)), centre


def test_obstacle_force_is_J_transpose_F_at_the_witness_point(arm):
    q = np.radians(Q_FAR_DEG)
    obstacle, centre = obstacle_beyond_marker(arm, q, gap=0.03)
    # Influence 0.05 m: only the marker sphere is inside (link_6 is ~0.1 m away).
    c = config("obstacles", obstacles=dict(influence=0.05))
    system, context = make(c, [obstacle])
    v = np.array([0.0, 0.2, -0.1, 0.0, 0.0, 0.0])
    tau, status = evaluate(system, context, q, v)

    # Independent: sphere-sphere distance, normal and witness point, separate-plant Jacobian.
    tip = body_point(arm, q, tx90.MARKER_FRAME, [0, 0, 0])
    n = (tip - centre) / np.linalg.norm(tip - centre)  # pushes the marker away
    d = np.linalg.norm(tip - centre) - MARKER_RADIUS - OBSTACLE_RADIUS
    _, J = point_kinematics(arm, q, tx90.MARKER_FRAME, tip - MARKER_RADIUS * n)
    f = repulsive_magnitude(d, float(n @ J @ v), potential_from_config(c.obstacles))
    assert d == pytest.approx(0.03, abs=1e-12) and f > 0
    np.testing.assert_allclose(tau, J.T @ (f * n), rtol=1e-6, atol=1e-9)
    assert status[STATUS["min_obstacle_distance_m"]] == pytest.approx(d, abs=1e-9)
    assert status[STATUS["obstacles_magnitude"]] == pytest.approx(f, rel=1e-6)
    assert status[STATUS["obstacles_active"]] == 1.0

    # A small motion along the torque increases the clearance.
    _, moved = evaluate(system, context, q + step_along(tau), v)
    assert moved[STATUS["min_obstacle_distance_m"]] > d + 1e-5


def test_obstacle_force_is_continuous_at_the_influence_edge(arm):
    q = np.radians(Q_FAR_DEG)
    c = config("obstacles", obstacles=dict(influence=0.05))
    for gap, zero in ((0.05 + 1e-6, True), (0.05 - 1e-6, False)):
        obstacle, _ = obstacle_beyond_marker(arm, q, gap)
        system, context = make(c, [obstacle])
        tau, status = evaluate(system, context, q, v=np.array([0, 0.5, 0.5, 0, 0, 0]))
        assert np.all(tau == 0.0) == zero
        assert np.linalg.norm(tau) < 1e-6  # C1 spring, band-weighted damping: O(e^2)


def test_damping_only_when_approaching(arm):
    q = np.radians(Q_FAR_DEG)
    obstacle, centre = obstacle_beyond_marker(arm, q, gap=0.03)
    system, context = make(config("obstacles", obstacles=dict(influence=0.05)), [obstacle])
    tip = body_point(arm, q, tx90.MARKER_FRAME, [0, 0, 0])
    _, J = point_kinematics(arm, q, tx90.MARKER_FRAME, tip)
    toward = np.linalg.pinv(J) @ (0.1 * (centre - tip))  # the marker moves at 0.1 m/s
    k = STATUS["obstacles_magnitude"]
    still = evaluate(system, context, q)[1][k]
    assert evaluate(system, context, q, toward)[1][k] > still * 1.01
    assert evaluate(system, context, q, -toward)[1][k] == pytest.approx(still, rel=1e-12)


# ---- table, self-collision -----------------------------------------------------------------
def test_table_force_lifts_the_arm():
    system, context = make(config("table"), table=TableConfig())
    q = np.radians(Q_TABLE_DEG)
    tau, status = evaluate(system, context, q)
    clearance = status[STATUS["min_table_clearance_m"]]
    assert 0.0 < clearance < 0.03 and status[STATUS["table_active"]] >= 1
    assert np.linalg.norm(tau) > 1.0
    assert status[STATUS["table_magnitude"]] <= ConstraintsConfig().table.max_force + 1e-9
    _, moved = evaluate(system, context, q + step_along(tau))
    assert moved[STATUS["min_table_clearance_m"]] > clearance + 1e-5


def test_self_collision_force_is_equal_and_opposite_on_both_links(arm):
    c = config("self_collision")
    scene = cs.make_controller_scene()
    system = ConstraintForces(scene, c)
    context = system.CreateDefaultContext()
    q = np.radians(Q_FOLDED_DEG)
    v = np.array([0.1, -0.2, 0.3, 0.0, 0.1, 0.0])
    tau, status = evaluate(system, context, q, v)
    assert status[STATUS["self_collision_active"]] == 1.0

    # Independent: link_1's capsule (segment + radius) against the marker sphere.
    plant, plant_context = arm
    plant.SetPositions(plant_context, q)
    body = plant.GetBodyByName("link_1")
    (geometry,) = [g for g, b in scene.arm_geometries.items() if b.name() == "link_1"]
    X_FG = scene.scene_graph.model_inspector().GetPoseInFrame(geometry)  # the URDF origin
    half, radius = 0.05, 0.13  # the URDF's capsule: length 0.10, radius 0.13
    X_WG = body.body_frame().CalcPoseInWorld(plant_context) @ X_FG
    a, b = X_WG @ np.array([0, 0, -half]), X_WG @ np.array([0, 0, half])
    tip = body_point(arm, q, tx90.MARKER_FRAME, [0, 0, 0])
    t = np.clip((tip - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
    s = a + t * (b - a)
    n = (tip - s) / np.linalg.norm(tip - s)  # from link_1 toward the marker
    d = np.linalg.norm(tip - s) - radius - MARKER_RADIUS
    _, J_marker = point_kinematics(arm, q, tx90.MARKER_FRAME, tip - MARKER_RADIUS * n)
    _, J_link = point_kinematics(arm, q, "link_1", s + radius * n)
    J = J_marker - J_link
    f = repulsive_magnitude(d, float(n @ J @ v), potential_from_config(c.self_collision))
    assert d == pytest.approx(0.0373, abs=1e-4)
    np.testing.assert_allclose(tau, J.T @ (f * n), rtol=1e-6, atol=1e-9)
    _, moved = evaluate(system, context, q + step_along(tau), v)
    assert moved[STATUS["min_self_distance_m"]] > status[STATUS["min_self_distance_m"]] + 1e-5


def test_excluded_pairs_are_near_by_construction():
    """The SELF_COLLISION_EXCLUDED_PAIRS claim, on an unfiltered scene: over random poses
    within the limits those pairs stay within 0.14 m (inside or at the edge of the 0.1 m
    self-collision band almost everywhere), so a distance force on them would act
    everywhere."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    tx90.add_tx90(plant)
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    inspector = scene_graph.model_inspector()
    rng = np.random.default_rng(RNG_SEED)
    worst = {}
    for q in rng.uniform(tx90.POSITION_LOWER, tx90.POSITION_UPPER, size=(150, 6)):
        plant.SetPositions(plant_context, q)
        query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(0.5):
            names = frozenset(plant.GetBodyFromFrameId(inspector.GetFrameId(g)).name()
                              for g in (pair.id_A, pair.id_B))
            worst[names] = max(worst.get(names, -np.inf), pair.distance)
    for pair in cs.SELF_COLLISION_EXCLUDED_PAIRS:
        if pair in worst:  # (link_5, ee_marker) etc.; adjacent pairs are filtered by Drake
            assert worst[pair] < 0.14, (pair, worst[pair])
    assert frozenset(("base_link", "link_4")) in worst  # a real mode stays checked
    assert worst[frozenset(("base_link", "link_4"))] > 0.3


# ---- joint-space barriers ---------------------------------------------------------------
@pytest.mark.parametrize("q3_deg", [-5.0, 4.0])
def test_elbow_barrier_in_the_system(q3_deg):
    system, context = make(config("elbow"))
    q = np.radians([-90.0, 30.0, q3_deg, 0.0, -30.0, 0.0])
    tau, status = evaluate(system, context, q)
    assert np.flatnonzero(tau).tolist() == [2] and np.sign(tau[2]) == np.sign(q3_deg)
    assert status[STATUS["elbow_margin_deg"]] == pytest.approx(abs(q3_deg))
    _, moved = evaluate(system, context, q + step_along(tau))
    assert moved[STATUS["elbow_margin_deg"]] > abs(q3_deg)


def test_shoulder_barrier_in_the_system():
    system, context = make(config("shoulder"))
    q = np.radians([-90.0, -25.0, 60.0, 0.0, -30.0, 0.0])
    r = sing.shoulder_distance(q)
    assert 0.0 < r < 0.12
    tau, status = evaluate(system, context, q)
    assert tau[1] > 0 and tau[0] == 0.0 and not np.any(tau[3:])
    assert status[STATUS["shoulder_r_m"]] == pytest.approx(r)
    _, moved = evaluate(system, context, q + step_along(tau))
    assert moved[STATUS["shoulder_r_m"]] > r + 1e-5


def test_joint_limit_barrier_in_the_system():
    system, context = make(config("joint_limits"))
    q = np.radians([-90.0, 147.5 - 4.0, 60.0, 0.0, -115.0 + 3.0, 0.0])
    tau, status = evaluate(system, context, q)
    assert np.flatnonzero(tau).tolist() == [1, 4] and tau[1] < 0 < tau[4]
    assert status[STATUS["joint_limits_active"]] == 2.0
    assert status[STATUS["joint_limits_magnitude"]] == pytest.approx(np.abs(tau).sum())


def test_manipulability_force_is_off_by_default_and_raises_w_when_on():
    assert not ConstraintsConfig().manipulability.enabled
    q = np.radians([-90.0, 30.0, 8.0, 0.0, -30.0, 0.0])
    default_system, default_context = make(config())
    _, status = evaluate(default_system, default_context, q)
    assert status[STATUS["manipulability_active"]] == 0.0
    system, context = make(config("manipulability"))
    tau, status = evaluate(system, context, q)
    w = status[STATUS["manipulability_m3"]]
    assert status[STATUS["manipulability_active"]] == 1.0 and w < 0.05
    _, moved = evaluate(system, context, q + step_along(tau))
    assert moved[STATUS["manipulability_m3"]] > w


# ---- switches and bad input ---------------------------------------------------------------
def test_disabled_constraints_give_zero_torque_but_report_distances(arm):
    c = dataclasses.replace(config(), enabled=False)
    system, context = make(c, table=TableConfig())
    tau, status = evaluate(system, context, np.radians(Q_TABLE_DEG))
    assert not np.any(tau)
    assert 0.0 < status[STATUS["min_table_clearance_m"]] < 0.03
    assert status[STATUS["table_active"]] >= 1  # what it would do


@pytest.mark.parametrize("bad", ["q", "v"])
def test_non_finite_input_gives_zero_torque_and_is_counted(bad):
    system, context = make(config(), table=TableConfig())
    q, v = np.radians(Q_TABLE_DEG), np.zeros(6)
    if bad == "q":
        q[1] = np.nan
    else:
        v[4] = np.inf
    tau, status = evaluate(system, context, q, v)
    assert np.all(tau == 0.0) and np.all(np.isfinite(status))
    assert status[STATUS["ok"]] == 0.0
    context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context))
    assert system.GetOutputPort("constraint_status").Eval(context)[
        STATUS["bad_evaluations"]] == 1.0


def test_pair_roles_swap_when_the_arm_is_second():
    """Drake reports the lower GeometryId first (the arm, registered before obstacles), so
    the swapped branch is exercised here with the same pair listed the other way round."""
    scene = cs.make_controller_scene(table_B=cs.table_in_base(TableConfig(), RigidTransform()))
    scene.set_state(np.radians(Q_TABLE_DEG))
    query = scene.query_object()
    (pair, *_) = [p for p in query.ComputeSignedDistancePairwiseClosestPoints(0.05)
                  if scene.table_id in (p.id_A, p.id_B)]
    assert pair.id_B == scene.table_id
    swapped = SignedDistancePair(id_A=pair.id_B, id_B=pair.id_A, p_ACa=pair.p_BCb,
                                 p_BCb=pair.p_ACa, distance=pair.distance,
                                 nhat_BA_W=-pair.nhat_BA_W)
    for got, want in zip(witness_arm_first(swapped, True), witness_arm_first(pair, False),
                         strict=True):
        np.testing.assert_array_equal(got, want)
    assert pair.nhat_BA_W[2] > 0.99  # the arm (A) is pushed up, away from the table top
