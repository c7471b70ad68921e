"""The controller Diagram: its interface, and that its beliefs carry the configured errors."""

import numpy as np
import pytest

from stereo_vs.controller import estimated_rig, make_controller, prior_R_ClB, virtual_camera
from stereo_vs.scenario import ScenarioError, load_scenario
from stereo_vs.station import base_pose, true_rig
from stereo_vs.trajectories import look_at_rotation
from stereo_vs.vision.virtual_camera import UnsafeVirtualCameraError


@pytest.fixture(scope="module", params=["fused", "diagram"])
def controller(request):
    return make_controller(load_scenario(), request.param)


def test_the_deployable_interface_is_pixels_and_joint_state_in_torque_out(controller):
    d = controller.diagram
    inputs = {d.get_input_port(i).get_name() for i in range(d.num_input_ports())}
    assert inputs == {
        "tx90.position_measured",
        "tx90.velocity_measured",
        "target_stereo_pixels",
        "end_effector_stereo_pixels",
    }
    assert d.GetOutputPort("tx90.torque_commanded").size() == 6
    outputs = {d.get_output_port(i).get_name() for i in range(d.num_output_ports())}
    assert outputs == {"tx90.torque_commanded", "X_s", "X_s_desired", "S_s_delta", "mode",
                       "R_ClB", "orientation_status", "torque_status", "Theta_hat",
                       "target_estimate_status", "end_effector_estimate_status"}


@pytest.mark.parametrize("build", ["fused", "diagram"])
def test_both_builds_export_the_same_ports_with_constraints(build):
    d = make_controller(load_scenario("hri_obstacle"), build).diagram
    assert d.HasOutputPort("constraint_status")
    assert d.GetOutputPort("constraint_status").size() == 22
    assert d.get_name() == "controller"


def test_an_unknown_build_is_a_scenario_error():
    with pytest.raises(ScenarioError, match="controller.build"):
        load_scenario(None, ["controller.build=fast"])


def test_the_beliefs_carry_the_configured_errors():
    s = load_scenario(None, ["controller.knowledge.focal_error_fraction=0.05",
                             "controller.knowledge.principal_point_offset_px=[5, -3]",
                             "controller.knowledge.prior_rotation_error_deg=10"])
    truth, belief = true_rig(s), estimated_rig(s)
    assert belief.left.fx == pytest.approx(truth.left.fx * 1.05)
    assert belief.right.fy == pytest.approx(truth.right.fy * 1.05)
    assert belief.left.cx - truth.left.cx == pytest.approx(5.0)
    assert belief.left.cy - truth.left.cy == pytest.approx(-3.0)
    pose = s.cameras.rig_poses[0]
    R_true = look_at_rotation(pose.position, pose.look_at).T @ base_pose(s).rotation().matrix()
    R_err = prior_R_ClB(s) @ R_true.T
    angle = np.degrees(np.arccos(np.clip((np.trace(R_err) - 1) / 2, -1, 1)))
    assert angle == pytest.approx(10.0, abs=1e-9)


def test_theta_initial_comes_from_the_mass_scaled_nominal_model():
    light = make_controller(load_scenario(None, ["controller.knowledge.mass_scale=1.0"]))
    heavy = make_controller(load_scenario(None, ["controller.knowledge.mass_scale=1.3"]))
    assert light.theta_initial.shape == heavy.theta_initial.shape
    assert not np.allclose(light.theta_initial, heavy.theta_initial)


def test_an_unsafe_virtual_camera_is_refused_at_construction():
    # lambda inside the workspace: a zero-depth plane crosses the box.
    unsafe = ["controller.virtual_camera.auto=false", "controller.virtual_camera.lam=0.3"]
    with pytest.raises(ScenarioError, match="unsafe"):  # the scenario's validation refuses it
        load_scenario(None, unsafe)
    s = load_scenario(None, unsafe[:1])
    s.controller.virtual_camera.lam = 0.3  # hand-built past validation: the builder refuses
    with pytest.raises(ScenarioError, match="unsafe") as info:
        virtual_camera(s)
    assert isinstance(info.value.__cause__, UnsafeVirtualCameraError)


def test_the_ekf_history_is_derived_from_the_cameras_unless_set():
    from stereo_vs.controller import controller_elements
    # Derived: a frame is applied latency + one tick after its exposure; one camera period
    # and one more tick of margin (ekf_history_s).
    s = load_scenario(None, ["cameras.period_s=0.033", "cameras.latency_s=0.01"])
    for params in controller_elements(s)[0].estimators.values():
        assert params.history_s == pytest.approx(0.01 + 0.033 + 0.002)
        assert params.slots == 46  # 45 ticks back, and the current one
    explicit = load_scenario(None, ["controller.estimation.ekf_history_s=0.1"])
    assert all(p.slots == 101 for p in controller_elements(explicit)[0].estimators.values())
    with pytest.raises(ScenarioError, match="ekf_history_s"):
        controller_elements(load_scenario(None, ["controller.estimation.ekf_history_s=0.0005"]))
