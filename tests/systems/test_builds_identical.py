"""The two builds of the controller (``controller.build``) command the same torques, bit for
bit: a closed-loop run's controller inputs are recorded, then replayed into each build alone;
both must reproduce the closed loop's torque on every tick (``np.array_equal``).

Also checks the replay itself is exact: the recording is made with one build in the closed
loop, so the other build's replay matching it means the builds agree, and the same build's
replay matching it means no event falls off the 1 ms grid.
"""

import numpy as np
import pytest

from stereo_vs.control.modes import Mode
from stereo_vs.controller import make_controller
from stereo_vs.scenario import load_scenario
from stereo_vs.simulation import WIRED_PORTS
from stereo_vs.station import make_station
from stereo_vs.systems.controller_replay import TORQUE, record, replay

pytestmark = pytest.mark.slow

CASES = {
    # The paper's circle, 3 s (before the first rig move): IDENTIFYING, then tracking.
    "tx90_circle": ("tx90_circle", ["duration_s=3"], 3.0),
    # Constraint forces on (Section IV), the target hidden for 0.5 s: the supervisor holds,
    # then resumes tracking (servoing from the start, so the loss falls in tracking).
    "hri_target_lost": ("hri_target_lost",
                        ["duration_s=2", "target.occlusions=[[0.8, 1.3]]",
                         "controller.supervisor.identify_before_first_fit=false"], 2.0),
    # A classical method (controller.method): Broyden, the most stateful (probing moves,
    # then secant updates), with the prior R_ClB (controller.orientation: no Kabsch update).
    # The switches beside the faithful law: the reference limits (binding after the
    # identification), the Gamma rule and the rate-keeping EKF re-initialisation.
    "tx90_circle_limits": ("tx90_circle", [
        "duration_s=1.5", "controller.gains.reference_speed_error_limit_rad_s=0.2",
        "controller.gains.reference_acceleration_limit_rad_s2=5",
        "controller.gains.adaptation_time_constant_s=0.05",
        "controller.estimation.ekf_reinit_keeps_rates=true"], 1.5),
    "tx90_circle_broyden_prior": ("tx90_circle", ["duration_s=1.5", "controller.method=broyden",
                                                  "controller.orientation=prior"], 1.5),
}


@pytest.fixture(scope="module", params=list(CASES))
def recorded(request):
    name, overrides, seconds = CASES[request.param]
    scenario = load_scenario(name, overrides)
    h = scenario.controller.period_s
    ticks = int(round(seconds / h))
    inputs, torques = record(make_station(scenario).diagram,
                             make_controller(scenario, "fused").diagram, WIRED_PORTS, ticks, h)
    return scenario, inputs, torques


def _replay(scenario, inputs, build):
    controller = make_controller(scenario, build).diagram
    names = [TORQUE, "mode"]
    if controller.HasOutputPort("constraint_status"):
        names.append("constraint_status")
    outputs, _, _ = replay(controller, inputs, scenario.controller.period_s, names)
    return outputs


def test_both_builds_replay_the_closed_loop_torque_bit_for_bit(recorded):
    scenario, inputs, torques = recorded
    assert np.abs(torques).max() > 1.0  # a real run, not zeros
    outputs = {build: _replay(scenario, inputs, build) for build in ("diagram", "fused")}
    for build, out in outputs.items():
        replayed = out[TORQUE][:-1]
        matching = int(np.all(replayed == torques, axis=1).sum())
        assert matching == len(torques), f"{build}: {matching} of {len(torques)} ticks"
        assert np.array_equal(replayed, torques)
    np.testing.assert_array_equal(outputs["diagram"]["mode"], outputs["fused"]["mode"])
    if "constraint_status" in outputs["diagram"]:
        # A function of (q, v) only in both builds: the same tick for tick.
        np.testing.assert_array_equal(outputs["diagram"]["constraint_status"],
                                      outputs["fused"]["constraint_status"])
    if scenario.target.occlusions:  # the hold was exercised: held, then tracking again
        mode = outputs["fused"]["mode"][:, 0]
        t = np.arange(mode.size) * scenario.controller.period_s
        assert np.any(mode[(t > 0.9) & (t < 1.3)] == Mode.HOLD_TARGET_LOST)
        assert mode[-1] == Mode.TRACKING
    # Identified, then tracking (with the prior R_ClB kept no fit comes, so no identification).
    if (scenario.controller.supervisor.identify_before_first_fit
            and scenario.controller.orientation == "online"):
        mode = outputs["fused"]["mode"][:, 0]
        assert np.any(mode == Mode.IDENTIFYING)
        assert mode[-1] == Mode.TRACKING
