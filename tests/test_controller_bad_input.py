"""Bad pixels into the deployable controller: never a non-finite torque, and a defined mode."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from stereo_vs import measurement
from stereo_vs.control.estimator_step import STATUS_FIELDS
from stereo_vs.control.modes import Mode
from stereo_vs.controller import estimated_rig, make_controller, virtual_camera
from stereo_vs.scenario import load_scenario
from stereo_vs.simulation import build_simulation
from stereo_vs.vision import virtual_camera as vc
from stereo_vs.vision.projection import project_points, transform_points


def _recorded_inputs(scenario, t):
    """Realistic controller inputs: the station's outputs at time t of a real run."""
    sim = build_simulation(scenario)
    simulator = Simulator(sim.diagram)
    simulator.AdvanceTo(t)
    station = sim.diagram.GetSubsystemByName("station")
    context = station.GetMyContextFromRoot(simulator.get_context())
    names = ("tx90.position_measured", "tx90.velocity_measured",
             "target_stereo_pixels", "end_effector_stereo_pixels")
    inputs = {n: station.GetOutputPort(n).Eval(context).copy() for n in names}
    # The inputs are held fixed below: a still arm, or the encoders contradict the pixels.
    inputs["tx90.velocity_measured"][:] = 0.0
    return inputs


@pytest.fixture(scope="module")
def setup():
    # Servoing from the start, so that a lost target is a target-lost hold (during the
    # start-up identification the visual term is off and the supervisor stays IDENTIFYING).
    scenario = load_scenario("tx90_circle",
                             ["controller.supervisor.identify_before_first_fit=false"])
    return scenario, _recorded_inputs(scenario, 0.6)


def _running_controller(scenario, inputs, build=None):
    """(controller, simulator, context) at t = 0.75 s after 0.15 s of the good ``inputs``
    from t = 0.6 s: the estimators have initialised."""
    controller = make_controller(scenario, build=build).diagram
    simulator = Simulator(controller)
    context = simulator.get_mutable_context()
    context.SetTime(0.6)
    for name, v in inputs.items():
        controller.GetInputPort(name).FixValue(context, v)
    simulator.Initialize()
    simulator.AdvanceTo(0.75)
    return controller, simulator, context


def _corrupt(vector, value):
    """Pixel values replaced by ``value`` while the valid flags still say 1."""
    bad = vector.copy()
    for cam in range(len(measurement.CAMERAS)):
        base = cam * measurement.PER_CAMERA
        bad[base + measurement.U] = value
        bad[base + measurement.VALID] = 1.0
    return bad


@pytest.mark.parametrize("marker", measurement.MARKERS)
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_pixels_never_reach_the_torque(setup, marker, value):
    scenario, inputs = setup
    controller, simulator, context = _running_controller(scenario, inputs)
    port = measurement.port_name(marker)
    torques = []
    for k in range(1, 60):
        # Capture times advance so every frame is "new": the corruption is fed 60 times and
        # the other marker keeps being measured.
        t_capture = context.get_time()  # exposed now, read by the next 1 ms ticks
        for name in (measurement.port_name(m) for m in measurement.MARKERS):
            frame = _corrupt(inputs[name], value) if name == port else inputs[name].copy()
            frame[measurement.CAPTURE_TIME] = t_capture
            frame[measurement.PER_CAMERA + measurement.CAPTURE_TIME] = t_capture
            controller.GetInputPort(name).FixValue(context, frame)
        simulator.AdvanceTo(0.75 + k * 0.03)
        torques.append(controller.GetOutputPort("tx90.torque_commanded").Eval(context).copy())
    torques = np.array(torques)
    assert np.all(np.isfinite(torques))
    status = controller.GetOutputPort("torque_status").Eval(context)
    assert status[-1] == 0, "the torque stage never saw a non-finite torque"
    # The bad marker is never measured again, so the supervisor holds (a defined behaviour).
    mode = Mode(int(controller.GetOutputPort("mode").Eval(context)[0]))
    expected = Mode.HOLD_TARGET_LOST if marker == "target" else Mode.HOLD_MARKER_LOST
    assert mode == expected


# A point in front of both (estimated) real cameras and inside both images, but behind
# virtual camera 1 of tx90_circle's virtual camera (R_VCl = I, lam = 1.8 m: y_V >= lam): eqs.
# 8-13 have no value there.
OUTSIDE_VIRTUAL_DOMAIN_Cl = np.array([0.2, 2.0, 6.0])


def _pixels_of(rig, p_Cl, t_capture):
    """The marker's 8-vector of a true point seen through ``rig`` at ``t_capture``."""
    p_Cr = transform_points(rig.R_CrCl, rig.p_CrCl, p_Cl)
    frame = np.zeros(measurement.SIZE)
    for cam, (intrinsics, p_C) in enumerate(((rig.left, p_Cl), (rig.right, p_Cr))):
        uv, ok = project_points(intrinsics, p_C)
        assert ok, "the test point must be seen by both real cameras"
        base = cam * measurement.PER_CAMERA
        frame[base + measurement.U], frame[base + measurement.V] = uv
        frame[base + measurement.VALID] = 1.0
        frame[base + measurement.CAPTURE_TIME] = t_capture
    return frame


@pytest.mark.parametrize("build", ["fused", "diagram"])
@pytest.mark.parametrize("marker", measurement.MARKERS)
def test_a_stereo_pair_outside_the_virtual_cameras_domain_is_rejected_not_raised(
        setup, marker, build):
    """Plausible pixels (finite, inside both images, a consistent stereo pair) of a point
    eqs. 8-13 cannot map: the estimator refuses to start from it (the gate refuses the jump
    first), the controller holds with finite torques and never raises."""
    scenario, inputs = setup
    camera = virtual_camera(scenario)
    assert not vc.in_domain(camera, OUTSIDE_VIRTUAL_DOMAIN_Cl)
    controller, simulator, context = _running_controller(scenario, inputs, build)
    port = measurement.port_name(marker)
    before = controller.GetOutputPort(f"{marker}_estimate_status").Eval(context).copy()
    rig = estimated_rig(scenario)
    torques = []
    for k in range(1, 40):
        t_capture = context.get_time()
        for name in (measurement.port_name(m) for m in measurement.MARKERS):
            if name == port:
                frame = _pixels_of(rig, OUTSIDE_VIRTUAL_DOMAIN_Cl, t_capture)
            else:
                frame = inputs[name].copy()
                frame[measurement.CAPTURE_TIME] = t_capture
                frame[measurement.PER_CAMERA + measurement.CAPTURE_TIME] = t_capture
            controller.GetInputPort(name).FixValue(context, frame)
        simulator.AdvanceTo(0.75 + k * 0.03)  # raised ValueError before the domain check
        torques.append(controller.GetOutputPort("tx90.torque_commanded").Eval(context).copy())
    assert np.all(np.isfinite(torques))
    status = dict(zip(STATUS_FIELDS,
                      controller.GetOutputPort(f"{marker}_estimate_status").Eval(context),
                      strict=True))
    assert status["valid"] == 0.0
    old = dict(zip(STATUS_FIELDS, before, strict=True))
    assert status["rejected_count"] > old["rejected_count"]  # the gate, then the domain
    assert status["reinitialisation_count"] > old["reinitialisation_count"]
    assert status["dropped_count"] > old["dropped_count"]  # no start from the pair
    mode = Mode(int(controller.GetOutputPort("mode").Eval(context)[0]))
    expected = Mode.HOLD_TARGET_LOST if marker == "target" else Mode.HOLD_MARKER_LOST
    assert mode == expected
