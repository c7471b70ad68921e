"""``stereo-vs deploy`` against ``stereo-vs emulate``: two real processes on 127.0.0.1.

The process tests (marked ``slow``) start both as ``python -m stereo_vs.cli ...``
subprocesses sharing a fresh key (:mod:`stereo_vs.hardware_interface.loopback`), bounded in
time, and stop every process in a ``finally``. Events are read from their JSON-lines stdout.

The scenario is ``tx90_circle`` as bundled, 5 s (the circle and the first rig move),
every controller system at the 4 ms bridge cycle (what ``deploy`` runs). The tracking
reference is the simulation of the same scenario with the same overrides
(``controller.period_s=0.004``), run once per module here, so the bound follows the
scenario file instead of a stored number.

Robust on a busy machine: the closed-loop runs are in ``--lockstep`` (both processes, real
sockets, the same datagrams and one-cycle latency, each cycle started by the peer's datagram
instead of the wall clock), so their results do not depend on the machine keeping up, and
the watchdog tests assert the reactions in the robot's and deploy's own clocks, never on the
wall clock. The real-time accuracy (SCHED_FIFO, packet loss, wall-clock reaction times)
is measured by ``benchmarks/deploy_accuracy.py``, the real-time loop by
``benchmarks/deploy_jitter.py``.

The first tests check the deployment's building blocks in one process with real sockets:
the split bridge cycle (the torque computed from a status leaves in the same cycle), the
robot's flags making ``LliRobot`` hold, the capture-clock conversion and the receiver's
plausibility gate.
"""

import signal
import time

import numpy as np
import pytest

from stereo_vs.hardware_interface import loopback
from stereo_vs.hardware_interface import protocol as P
from stereo_vs.hardware_interface.endpoints import UdpEndpoint
from stereo_vs.hardware_interface.loopback import (
    CYCLE_S,
    DEPLOY_WATCHDOG_CYCLES,
    EMULATOR_WATCHDOG_S,
)

SCENARIO = loopback.SCENARIO
SESSION = loopback.SESSION
# The circle and the first rig move (at 4 s), whose transient is part of the comparison.
DURATION_S = 5.0
OVERRIDES = ["controller.period_s=0.004", f"duration_s={DURATION_S}"]
# The tracking runs measure accuracy through the bridge, not the watchdogs: the margins a
# real cell would use (12 cycles = 48 ms at deploy, 100 ms at the robot).
TRACKING_EMULATOR_ARGS = ("--watchdog-ms", "100")
TRACKING_DEPLOY_ARGS = ("--watchdog-cycles", "12")
# Lockstep waits of the watchdog tests [ms]: a peer silent this long counts as a lost
# datagram, so a killed peer is detected in seconds, and a stall of the live one must last
# a whole watchdog (13 cycles of the emulator's, 6 of deploy's: seconds) to be mistaken for
# one, even on a machine whose cores are busy with other work.
WATCHDOG_LOCKSTEP_EMULATOR = ("--lockstep", "500")
WATCHDOG_LOCKSTEP_DEPLOY = ("--lockstep", "500")
# The corruption test's: each corrupted (never answered) datagram costs one wait.
CORRUPTION_LOCKSTEP_EMULATOR = ("--lockstep", "100")
CORRUPTION_LOCKSTEP_DEPLOY = ("--lockstep", "100")
# Waits for an event [s]: generous (a loaded machine makes a step slow, never wrong).
SLOW_S = loopback.STARTUP_S
EVENT_S = 120.0


@pytest.fixture
def pair_factory(tmp_path):
    pairs = []

    def make(**kwargs):
        kwargs.setdefault("overrides", OVERRIDES)
        pair = loopback.Pair(tmp_path / f"pair{len(pairs)}", **kwargs)
        pairs.append(pair)
        return pair

    yield make
    for pair in pairs:
        pair.stop()
    for pair in pairs:
        assert all(p.popen.poll() is not None for p in pair.processes)


@pytest.fixture(scope="module")
def simulated_error_mm():
    """Steady task error of the simulation of the same scenario and overrides [mm]."""
    from stereo_vs.metrics import compute_metrics
    from stereo_vs.scenario import load_scenario
    from stereo_vs.simulation import run_scenario

    scenario = load_scenario(SCENARIO, OVERRIDES)
    result = run_scenario(scenario)
    error = compute_metrics(result.log, scenario, result.wall_time_s)["steady_task_error_rms_mm"]
    assert error is not None and np.isfinite(error)
    return error


@pytest.fixture(scope="module")
def lockstep_baseline(tmp_path_factory):
    """One lockstep tracking run without interference: (code, metrics, stats, summary)."""
    pair = loopback.Pair(tmp_path_factory.mktemp("baseline"), OVERRIDES, lockstep=True,
                         emulator_args=TRACKING_EMULATOR_ARGS, deploy_args=TRACKING_DEPLOY_ARGS,
                         deploy_duration=DURATION_S)
    return pair.run()


# --- building blocks, one process ----------------------------------------------------------


def _status_datagram(sequence, q, flags=P.StatusFlag.POWER_ON):
    return P.encode_status(P.Status(SESSION, sequence, 0, 0.0, q, (0.0,) * 6, (0.0,) * 6,
                                    flags))


KEY = bytes(range(32))


def _lli_loop(robot):
    """LliRobot (split cycle) whose torque input is a ZOH at the controller's tick of ``q``."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ZeroOrderHold

    from stereo_vs.hardware_interface.deploy import split_s
    from stereo_vs.hardware_interface.lli_robot import LliRobot

    builder = DiagramBuilder()
    lli = builder.AddSystem(LliRobot(robot.address, SESSION, CYCLE_S, watchdog_cycles=5,
                                     split_s=split_s(CYCLE_S)))
    tick = builder.AddSystem(ZeroOrderHold(CYCLE_S, 6))  # samples at k * CYCLE_S
    builder.Connect(lli.GetOutputPort("tx90.position_measured"), tick.get_input_port())
    builder.Connect(tick.get_output_port(), lli.GetInputPort("tx90.torque_commanded"))
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    return lli, simulator


def test_the_split_cycle_sends_the_torque_computed_from_the_status_just_received():
    from stereo_vs.hardware_interface.deploy import split_s
    from stereo_vs.hardware_interface.lli_robot import robot_status_dict

    with UdpEndpoint() as robot:
        lli, simulator = _lli_loop(robot)
        split = split_s(CYCLE_S)
        try:
            simulator.AdvanceTo(2 * split)  # cycle 0: no status yet, so HOLD
            time.sleep(0.002)
            assert [P.decode_command(d).mode for d, _ in robot.receive_all()] == [P.Mode.HOLD]
            for k in range(1, 6):
                q = 0.01 * k * np.arange(1, 7)
                # Before cycle k (from the robot's address, as the robot would send it).
                robot.send(_status_datagram(k, q), lli.address)
                time.sleep(0.002)
                simulator.AdvanceTo(k * CYCLE_S + 2 * split)
                commands = [P.decode_command(d) for d, _ in robot.receive_all()]
                # One command per cycle, carrying the q of the status received in that cycle.
                assert len(commands) == 1
                assert commands[0].mode == P.Mode.TORQUE
                np.testing.assert_allclose(commands[0].torque, q, rtol=0, atol=1e-12)
            # A robot that reports its brakes is not available: HOLD, zero torques.
            robot.send(_status_datagram(6, np.ones(6), P.StatusFlag.BRAKES_ENGAGED
                                        | P.StatusFlag.FAULT_WATCHDOG), lli.address)
            time.sleep(0.002)
            simulator.AdvanceTo(6 * CYCLE_S + 2 * split)
            (command,) = [P.decode_command(d) for d, _ in robot.receive_all()]
            assert command.mode == P.Mode.HOLD and command.torque == (0.0,) * 6
            status = robot_status_dict(lli.GetOutputPort("robot_status").Eval(
                lli.GetMyContextFromRoot(simulator.get_context())))
            assert status["available"] == 0 and status["age_cycles"] == 0
        finally:
            lli.close()


def test_the_receiver_converts_capture_times_from_the_shared_clock():
    from pydrake.systems.analysis import Simulator

    from stereo_vs.hardware_interface import clock
    from stereo_vs.hardware_interface.tracker_receiver import TrackerReceiver, tracker_status_dict

    with pytest.raises(ValueError, match="capture_clock"):
        TrackerReceiver(("127.0.0.1", 0), SESSION, capture_clock="gps")
    with TrackerReceiver(("127.0.0.1", 0), SESSION, period_s=CYCLE_S,
                         capture_clock="monotonic") as receiver, UdpEndpoint() as tracker:
        simulator = Simulator(receiver)
        context = simulator.get_mutable_context()
        context.SetTime(2.0)
        simulator.Initialize()
        captured = clock.now() - 0.050  # exposed 50 ms ago on the shared clock
        frame = P.TrackerFrame(SESSION, 1, (10.0, 20.0, 1.0, captured) * 2,
                               (30.0, 40.0, 1.0, captured) * 2)
        tracker.send(P.encode_tracker(frame), receiver.address)
        time.sleep(0.005)
        sent_at = clock.now()
        simulator.AdvanceTo(2.0 + 0.5 * CYCLE_S)  # the poll at t = 2.0
        polled_at = clock.now()
        target = receiver.GetOutputPort("target_stereo_pixels").Eval(context)
        age_low, age_high = sent_at - captured, polled_at - captured
        for k in range(2):
            t_capture = target[k * 4 + 3]
            assert 2.0 - age_high <= t_capture <= 2.0 - age_low
        assert target[0] == 10.0 and target[4] == 10.0
        status = tracker_status_dict(receiver.GetOutputPort("tracker_status").Eval(context))
        assert age_low <= status["capture_age_s"] <= age_high


def test_the_receiver_outputs_implausible_samples_as_not_seen_and_counts_them():
    from pydrake.systems.analysis import Simulator

    from stereo_vs.hardware_interface.tracker_receiver import TrackerReceiver, tracker_status_dict

    with TrackerReceiver(("127.0.0.1", 0), SESSION, period_s=CYCLE_S, key=KEY,
                         image_sizes=[(640, 480), (640, 480)]) as receiver, \
            UdpEndpoint() as tracker:
        simulator = Simulator(receiver)
        context = simulator.get_mutable_context()
        context.SetTime(2.0)
        simulator.Initialize()

        def send(sequence, target, effector, key=KEY):
            frame = P.TrackerFrame(SESSION, sequence, target, effector, boot_id=5)
            tracker.send(P.encode_tracker(frame, key=key), receiver.address)
            time.sleep(0.005)
            simulator.AdvanceTo(context.get_time() + CYCLE_S)

        def outputs():
            status = tracker_status_dict(receiver.GetOutputPort("tracker_status").Eval(context))
            return [receiver.GetOutputPort(f"{m}_stereo_pixels").Eval(context).copy()
                    for m in ("target", "end_effector")], status

        # Outside the image, a capture 10 s in the future, one 5 s old; a good sample each.
        send(1, (1e6, 20.0, 1.0, 2.0, 100.0, 50.0, 1.0, 2.0),
             (30.0, 40.0, 1.0, 12.0, 300.0, 200.0, 1.0, -3.0))
        (target, effector), status = outputs()
        np.testing.assert_array_equal(target[:3], [0.0, 0.0, 0.0])  # not seen
        np.testing.assert_array_equal(target[4:7], [100.0, 50.0, 1.0])
        np.testing.assert_array_equal(effector[[2, 6]], [0.0, 0.0])
        assert status["implausible_samples"] == 3 and status["frames_accepted"] == 1
        # Unauthenticated: no key, or another key (even with the top sequence): rejected
        # before anything is used, and the bar stays where it was.
        good = (100.0, 100.0, 1.0, 2.0) * 2
        send(2**32 - 1, good, good, key=None)
        send(2**32 - 1, good, good, key=bytes(32))
        (target, _), status = outputs()
        assert status["rejected_unauthenticated"] == 2 and status["frame_sequence"] == 1
        np.testing.assert_array_equal(target[:3], [0.0, 0.0, 0.0])
        send(2, good, good)
        (target, _), status = outputs()
        assert status["frame_sequence"] == 2 and target[0] == 100.0
        assert status["implausible_samples"] == 3


def test_the_cli_hands_track_to_the_stereo_tracker(capsys):
    from stereo_vs.cli import main

    assert main(["track", "--help"]) == 0
    assert "stereo-vs track" in capsys.readouterr().out
    assert main(["track", "--left", "0"]) == 2  # the tracker's own usage error


# --- deploy + emulate, two processes -----------------------------------------------------


def _tracking_checks(code, metrics, stats, summary):
    assert code == 0, stats["events"]
    assert stats["truth"] and metrics["nan_detected"] is False
    assert stats["cycles_off_robot_time"] == 0  # lockstep: every cycle on the robot's time
    # The whole run went through the bridge: one command per cycle, statuses back, frames.
    cycles = int(round(DURATION_S / CYCLE_S))
    assert stats["cycles"]["cycles"] == cycles
    assert stats["robot"]["statuses_accepted"] >= 0.9 * cycles
    assert stats["tracker"]["frames_accepted"] >= 0.9 * DURATION_S / 0.030
    assert stats["robot"]["non_finite_torque_inputs"] == 0
    assert summary["power"] == "stopped"  # deploy's STOP reached the robot
    assert stats["events"][-1]["event"] == "stop_sent"
    assert metrics["steady_task_error_rms_mm"] is not None


@pytest.mark.slow
def test_tracking_through_deploy_and_emulate_matches_the_simulation(lockstep_baseline,
                                                                    simulated_error_mm):
    code, metrics, stats, summary = lockstep_baseline
    _tracking_checks(code, metrics, stats, summary)
    assert sum(summary["rejected"].values()) == summary["rejected"]["duplicate_sequence"]
    assert sum(stats["tracker"]["rejected"].values()) == 0
    # The 1.5x; measured about 1.0x in lockstep (the bridge's one cycle of latency
    # costs little). Real time: benchmarks/deploy_accuracy.py.
    assert metrics["steady_task_error_rms_mm"] <= 1.5 * simulated_error_mm


def _forgeries(robot_bind):
    """Datagrams of the right session, kinds and sizes, without the key, built to do harm:
    absurd pixels and the top sequence (the issue's J3-into-its-limit and lock-out frames),
    a status with absurd joints, and a command with a large torque."""
    absurd = (1e4, -1e4, 1.0, 0.0) * 2
    frames = [P.TrackerFrame(SESSION, 2**32 - 1 - k, absurd, absurd, boot_id=2**53 - 1)
              for k in range(3)]
    statuses = [P.Status(SESSION, 2**32 - 1, 2**32 - 1, 0.0, (3.0,) * 6, (0.0,) * 6,
                         (0.0,) * 6, P.StatusFlag.POWER_ON, boot_id=2**53 - 1)]
    commands = [P.Command(SESSION, 2**32 - 1, P.Mode.TORQUE, (300.0, 0, 0, 0, 0, 0),
                          boot_id=2**53 - 1)]
    return ([P.encode_tracker(f) for f in frames]
            + [P.encode_tracker(f, key=bytes(32)) for f in frames],  # a wrong key
            [P.encode_status(s) for s in statuses], [P.encode_command(c) for c in commands])


@pytest.mark.slow
def test_forged_frames_statuses_and_commands_are_rejected_and_change_nothing(
        pair_factory, lockstep_baseline):
    pair = pair_factory(lockstep=True, emulator_args=TRACKING_EMULATOR_ARGS,
                        deploy_args=TRACKING_DEPLOY_ARGS)
    ready = pair.deploy.wait_for("ready", SLOW_S)
    assert ready["authenticated"] is True
    robot_bind = tuple(ready["robot_bind"])
    frames, statuses, commands = _forgeries(robot_bind)
    sent = {"frames": 0, "statuses": 0, "commands": 0}
    with UdpEndpoint() as intruder:
        pair.deploy.wait_for("start", SLOW_S)
        # Through the run (lockstep runs at about real time here, so ~2 s of it).
        for _ in range(20):
            for data in frames:
                intruder.send(data, ("127.0.0.1", pair.tracker_port))
                sent["frames"] += 1
            for data in statuses:
                intruder.send(data, robot_bind)
                sent["statuses"] += 1
            for data in commands:
                intruder.send(data, pair.robot)
                sent["commands"] += 1
            time.sleep(0.1)
        code, metrics, stats, summary = pair.run()
    _tracking_checks(code, metrics, stats, summary)
    # Every forgery was rejected as unauthenticated, and counted, on each side.
    assert stats["tracker"]["rejected"]["unauthenticated"] == sent["frames"]
    assert stats["robot"]["rejected"]["unauthenticated"] == sent["statuses"]
    assert summary["rejected"]["unauthenticated"] == sent["commands"]
    assert stats["tracker"]["implausible_samples"] == 0  # the absurd pixels never got in
    # ... and changed nothing: the same run as without them (lockstep is deterministic up
    # to the datagram timing; the bound is the noise between two clean lockstep runs).
    _, base_metrics, base_stats, _ = lockstep_baseline
    error, base = metrics["steady_task_error_rms_mm"], base_metrics["steady_task_error_rms_mm"]
    assert abs(error - base) <= 0.05 * base, (error, base)
    assert stats["tracker"]["frames_accepted"] == pytest.approx(
        base_stats["tracker"]["frames_accepted"], abs=3)


@pytest.mark.slow
def test_sigterm_stops_within_a_cycle_and_a_second_controller_is_refused(pair_factory):
    pair = pair_factory(lockstep=True, deploy_duration=30.0,
                        emulator_args=TRACKING_EMULATOR_ARGS, deploy_args=TRACKING_DEPLOY_ARGS)
    pair.deploy.wait_for("start", SLOW_S)
    # A second controller with the key, on the same robot: refused, and both sides say so.
    second = pair.start([
        "deploy", SCENARIO, *pair.sets, "--robot", f"udp://127.0.0.1:{pair.robot[1]}",
        "--tracker", "udp://127.0.0.1:0", "--session", str(SESSION), "--duration", "1",
        "--wait", "120", "--out", str(pair.out.parent / "second"), "--key", str(pair.key_file)])
    assert second.wait_for("robot_refused", SLOW_S)
    assert second.exit_code(EVENT_S) == 5
    assert "refused" in second.popen.stderr.read()
    refused = pair.emulator.wait_for("controller_refused", EVENT_S)
    assert refused["serving"] != refused["peer"]
    time.sleep(1.0)
    pair.deploy.popen.send_signal(signal.SIGTERM)
    code, metrics, stats = pair.finish()
    assert code == 128 + signal.SIGTERM
    events = [e["event"] for e in stats["events"]]
    assert events[-2:] == ["signal", "stop_sent"], stats["events"]
    caught = stats["events"][-2]
    assert caught["signal"] == "SIGTERM" and stats["exit_code"] == code
    # The robot got the STOP within one cycle of the cycle that did not run (robot clock).
    stop = pair.emulator.wait_for("stop", EVENT_S)
    assert caught["t"] - CYCLE_S <= stop["t"] <= caught["t"] + CYCLE_S + 1e-9, (stop, caught)
    assert not pair.emulator.named("brakes")  # no watchdog: STOP came first
    # Complete outputs of the part that ran (lockstep runs slower than real time on a busy
    # machine: how far it got varies; the outputs cover all of it).
    assert metrics["nan_detected"] is False and "steady_task_error_rms_mm" in metrics
    ran_s = stats["cycles"]["cycles"] * CYCLE_S
    with np.load(pair.out / "log.npz") as log:
        assert log["t"][-1] >= 0.1 and abs(log["t"][-1] - ran_s) <= 0.1
        assert np.all(np.isfinite(log["q"]))
    summary = pair.emulator.wait_for("summary", EVENT_S)
    assert summary["power"] == "stopped" and sum(summary["refused"].values()) >= 1


@pytest.mark.slow
def test_a_controller_exception_mid_run_holds_stops_and_writes_outputs(pair_factory):
    fault_at_s = 1.0
    pair = pair_factory(lockstep=True, deploy_duration=3.0,
                        emulator_args=TRACKING_EMULATOR_ARGS,
                        deploy_args=(*TRACKING_DEPLOY_ARGS, "--inject-fault-at-s",
                                     str(fault_at_s)))
    code, metrics, stats, summary = pair.run()
    assert code == 4, stats["events"]
    events = [e["event"] for e in stats["events"]]
    assert events[-2:] == ["controller_failed", "stop_sent"], stats["events"]
    failed = stats["events"][-2]
    assert failed["error"] == "ValueError" and "virtual cameras" in failed["message"]
    assert failed["command_mode"] == "HOLD" and stats["events"][-1]["hold_cycles"] >= 1
    start = pair.deploy.named("start")[0]
    assert failed["t"] == pytest.approx(start["t"] + fault_at_s, abs=1e-9)
    # The robot: TORQUE until the fault, then HOLD (its own position hold), then STOP.
    hold = pair.emulator.named("hold")
    stop = pair.emulator.wait_for("stop", EVENT_S)
    assert hold and failed["t"] - CYCLE_S <= hold[-1]["t"] <= failed["t"] + 2 * CYCLE_S
    assert hold[-1]["t"] < stop["t"] and not pair.emulator.named("brakes")
    assert summary["power"] == "stopped"
    # The outputs of the part that ran.
    assert metrics["nan_detected"] is False and stats["exit_code"] == 4
    with np.load(pair.out / "log.npz") as log:
        assert log["t"][-1] >= fault_at_s - 0.1 and np.all(np.isfinite(log["q"]))
    with np.load(pair.truth) as truth:  # held still from the HOLD on
        held = truth["t"] > hold[-1]["t"] + 1e-9
        assert held.sum() >= 2 and np.ptp(truth["q"][held], axis=0).max() == 0.0


@pytest.mark.slow
def test_killing_the_controller_brakes_the_emulator_within_its_watchdog(pair_factory):
    pair = pair_factory(lockstep=False, deploy_duration=60.0, emulator_duration=60.0,
                        emulator_args=WATCHDOG_LOCKSTEP_EMULATOR,
                        deploy_args=WATCHDOG_LOCKSTEP_DEPLOY)
    pair.deploy.wait_for("start", SLOW_S)
    pair.emulator.wait_for("power_on", EVENT_S)
    time.sleep(1.0)
    assert not pair.emulator.named("brakes"), pair.emulator.named("brakes")
    pair.deploy.popen.send_signal(signal.SIGKILL)
    brakes = pair.emulator.wait_for("brakes", EVENT_S)
    assert brakes["reason"] == "watchdog"
    # In the robot's clock: the watchdog time plus at most one cycle after the last command.
    assert EMULATOR_WATCHDOG_S < brakes["t"] - brakes["last_command_t"] <= (
        EMULATOR_WATCHDOG_S + CYCLE_S + 1e-9)
    time.sleep(4.0)  # >= 8 lockstep cycles of 500 ms (3 truth samples)
    pair.emulator.popen.send_signal(signal.SIGTERM)  # ends the run, writes the truth
    summary = pair.emulator.wait_for("summary", EVENT_S)
    assert summary["power"] == "braked"
    pair.emulator.wait_for("truth_written", EVENT_S)
    assert pair.emulator.exit_code(EVENT_S) == 0
    with np.load(pair.truth) as truth:
        after = truth["t"] > brakes["t"] + 1e-9
        assert after.sum() >= 2
        assert np.ptp(truth["q"][after], axis=0).max() == 0.0  # the brakes hold the arm still
        assert np.all(truth["flags"][after].astype(int) & int(P.StatusFlag.FAULT_WATCHDOG))


@pytest.mark.slow
def test_killing_the_emulator_makes_deploy_hold_within_its_watchdog_cycles(pair_factory):
    pair = pair_factory(lockstep=False, deploy_duration=60.0,
                        emulator_args=WATCHDOG_LOCKSTEP_EMULATOR,
                        deploy_args=(*WATCHDOG_LOCKSTEP_DEPLOY, "--give-up", "0.02"))
    pair.deploy.wait_for("start", SLOW_S)
    time.sleep(1.0)
    assert not pair.deploy.named("robot_unavailable")
    pair.emulator.popen.send_signal(signal.SIGKILL)
    event = pair.deploy.wait_for("robot_unavailable", EVENT_S)
    # The first cycle whose newest status is older than the watchdog sends HOLD.
    assert event["age_cycles"] == DEPLOY_WATCHDOG_CYCLES + 1 and event["command_mode"] == "HOLD"
    lost = pair.deploy.wait_for("robot_lost", EVENT_S)
    assert lost["unavailable_for_s"] >= 0.02
    code, metrics, stats = pair.finish()
    assert code == 3
    assert [e["event"] for e in stats["events"]] == ["robot_unavailable", "robot_lost",
                                                     "stop_sent"]


@pytest.mark.slow
def test_a_frozen_robot_brakes_deploy_holds_and_both_recover(pair_factory):
    # Lockstep with short waits: each frozen cycle of the robot lasts its 500 ms wait, each
    # of deploy's cycles without a status its own 500 ms wait, so both count the freeze in
    # cycles (a cycle or two apart at most: the two waits are not synchronised).
    freeze_at, freeze_for = 1.0, 16 * CYCLE_S  # > the robot's 50 ms watchdog
    pair = pair_factory(emulator_args=("--freeze-at", str(freeze_at), "--freeze-for",
                                       str(freeze_for), *WATCHDOG_LOCKSTEP_EMULATOR),
                        deploy_args=WATCHDOG_LOCKSTEP_DEPLOY, deploy_duration=2.0)
    try:
        code, metrics, stats = pair.finish()
    finally:
        summary = pair.emulator.wait_for("summary", EVENT_S)
    assert code == 0, stats["events"]
    freeze = pair.emulator.wait_for("freeze_start", EVENT_S)
    brakes = pair.emulator.wait_for("brakes", EVENT_S)
    assert brakes["reason"] == "watchdog"  # it read nothing while frozen
    assert freeze["t"] < brakes["t"] <= freeze["t"] + EMULATOR_WATCHDOG_S + CYCLE_S + 1e-9
    # Deploy: unavailable (stale status) after its watchdog cycles, back after the freeze
    # once its HOLD stream has powered the robot on again.
    events = [e["event"] for e in stats["events"]]
    assert events[:2] == ["robot_unavailable", "robot_available"], stats["events"]
    lost, back = stats["events"][:2]
    assert lost["age_cycles"] == DEPLOY_WATCHDOG_CYCLES + 1 and lost["command_mode"] == "HOLD"
    slack = 3 * CYCLE_S  # the two clocks in lockstep across a freeze
    assert freeze["t"] <= lost["t"] <= freeze["t"] + (DEPLOY_WATCHDOG_CYCLES + 1) * CYCLE_S + (
        slack)
    assert back["t"] >= freeze["t"] + freeze_for - slack
    power_on = [e for e in pair.emulator.named("power_on") if e["t"] > brakes["t"]]
    assert power_on and power_on[0]["t"] <= back["t"] + slack
    assert summary["power"] == "stopped" and metrics["nan_detected"] is False


@pytest.mark.slow
def test_corrupted_stale_and_foreign_datagrams_are_rejected_and_counted(pair_factory):
    # Lockstep with short waits: a corrupted (so never answered) datagram costs one wait.
    pair = pair_factory(emulator_args=("--corrupt", "5", "--duplicate", "5", "--reorder", "5",
                                       *CORRUPTION_LOCKSTEP_EMULATOR),
                        deploy_args=CORRUPTION_LOCKSTEP_DEPLOY, deploy_duration=3.0)
    foreign_sent = 0
    with UdpEndpoint() as intruder:
        pair.deploy.wait_for("start", SLOW_S)
        # Well-formed datagrams of the right session from an address nobody agreed on,
        # without the key.
        for k in range(20):
            intruder.send(P.encode_command(P.Command(SESSION, 10**6 + k, P.Mode.TORQUE,
                                                     (300.0,) + (0.0,) * 5)), pair.robot)
            frame = P.TrackerFrame(SESSION, 10**6 + k, (1.0, 2.0, 1.0, 0.0) * 2,
                                   (3.0, 4.0, 1.0, 0.0) * 2)
            intruder.send(P.encode_tracker(frame), ("127.0.0.1", pair.tracker_port))
            foreign_sent += 1
            time.sleep(0.02)
        code, metrics, stats = pair.finish()
    summary = pair.emulator.wait_for("summary", EVENT_S)
    assert code == 0, stats["events"]
    assert metrics["nan_detected"] is False
    assert stats["robot"]["non_finite_torque_inputs"] == 0
    garbled = ("bad_checksum", "bad_magic", "bad_version", "wrong_size", "bad_field",
               "wrong_session", "unauthenticated")
    injected = summary["injected"]
    emulator = summary["rejected"]
    # The emulator: every corrupted command and every intruder datagram (its own
    # duplication acts on incoming datagrams, the intruder's too: up to twice each).
    corrupted = injected["command"]["corrupted"]
    garbled_emulator = sum(emulator[k] for k in garbled)
    assert corrupted > 0
    assert corrupted + foreign_sent - 2 <= garbled_emulator <= 2 * (corrupted + foreign_sent)
    assert emulator["foreign_address"] == 0  # no one with the key sent from elsewhere
    assert emulator["duplicate_sequence"] >= 1 and emulator["stale_sequence"] >= 1
    # Deploy's bridge: the corrupted, duplicated and reordered statuses.
    robot = stats["robot"]["rejected"]
    corrupted = injected["status"]["corrupted"]
    assert corrupted > 0 and corrupted - 2 <= sum(robot[k] for k in garbled) <= 2 * corrupted
    assert robot["duplicate_sequence"] >= 1 and robot["stale_sequence"] >= 1
    assert robot["foreign_address"] == 0
    # Deploy's tracker receiver: the intruder's frames, and the corrupted ones.
    tracker = stats["tracker"]["rejected"]
    corrupted = injected["tracker"]["corrupted"]
    assert corrupted > 0
    assert (corrupted + foreign_sent - 2 <= sum(tracker[k] for k in garbled)
            <= 2 * corrupted + foreign_sent)
    assert tracker["unauthenticated"] >= foreign_sent
    # Nothing else was acted on: every command the robot accepted is one deploy sent.
    assert summary["commands_accepted"] <= stats["robot"]["commands_sent"]


def test_deploy_and_emulate_refuse_to_run_without_a_key_or_insecure(capsys):
    from stereo_vs.cli import main

    for argv in (["emulate", SCENARIO, "--robot-port", "0", "--tracker", "udp://127.0.0.1:9"],
                 ["deploy", SCENARIO, "--robot", "udp://127.0.0.1:9",
                  "--tracker", "udp://127.0.0.1:0"]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--key FILE is required" in err[0] and "--insecure" in err[0]
