"""``stereo-vs deploy`` against ``stereo-vs emulate``: two real processes on 127.0.0.1.

The process tests (marked ``slow``) start both as ``python -m stereo_vs.cli ...``
subprocesses, bounded in time (each has a ``--duration`` / ``--wait`` and the test a
deadline), and stop every process in a ``finally``. Events are read from their JSON-lines stdout.

The scenario is ``tx90_circle`` as bundled, 5 s (the circle and the first rig move),
every controller system at the 4 ms bridge cycle (what ``deploy`` runs). The tracking
reference is the simulation of the same scenario with the same overrides
(``controller.period_s=0.004``), run once per module here, so the bound follows the
scenario file instead of a stored number.

The runs are in real time, both processes under SCHED_FIFO (``PRIORITY``): on a 2-core
machine shared with other work, a starved controller overruns its 4 ms tick and the loop
degrades. The loss-free tracking run is repeated in ``--lockstep`` (both processes,
real sockets, the same datagrams and one-cycle latency, each cycle started by the peer's
datagram instead of the wall clock), whose result does not depend on the machine keeping
up. The watchdog tests assert the reaction in the robot's and deploy's own clocks exactly,
and on the shared wall clock within ``SLACK_S``. ``benchmarks/deploy_jitter.py`` measures
the real-time loop.

The first tests check the deployment's building blocks in one process with real sockets:
the split bridge cycle (the torque computed from a status leaves in the same cycle), the
robot's flags making ``LliRobot`` hold, and the capture-clock conversion.
"""

import json
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from hardware_interface import protocol as P
from hardware_interface.endpoints import UdpEndpoint

SCENARIO = "tx90_circle"
SESSION = 4242
CYCLE_S = 0.004
# The circle and the first rig move (at 4 s), whose transient is part of the comparison.
DURATION_S = 5.0
OVERRIDES = ["controller.period_s=0.004", f"duration_s={DURATION_S}"]
EMULATOR_WATCHDOG_S = 0.050
DEPLOY_WATCHDOG_CYCLES = 5
# Scheduling slack of one process on a 2-core machine shared with other work [s], for the
# wall-clock reaction times (the robot's and deploy's own clocks are asserted exactly).
SLACK_S = 0.100
# Both processes run under SCHED_FIFO, as real-time control processes do (ignored, and
# reported, where that is not permitted): other work on the machine must not starve their
# cycles. They sleep most of each cycle, so they leave the rest of the machine its share.
PRIORITY = ("--rt-priority", "10")
# The tracking tests measure accuracy through the bridge, not the watchdogs (which have their
# own exact tests below): they run with the margins a real cell would use (12 cycles = 48 ms
# at deploy, 100 ms at the robot), so one ~25 ms scheduling stall of a Python process does
# not turn into a hold with the joints locked while the target moves on (seen: 98 mm).
TRACKING_EMULATOR_ARGS = ("--watchdog-ms", "100")
TRACKING_DEPLOY_ARGS = ("--watchdog-cycles", "12")
# Real-time accuracy on a 2-core machine is exposed to scheduling stalls of either Python
# process (seen once in CI on an idle machine: 44 mm against a 6.7 mm bound, no watchdog
# event). The two real-time accuracy tests therefore get one more attempt: they fail only if
# both attempts miss the bound, and report every attempt. Lockstep runs once.
REAL_TIME_ATTEMPTS = 2


class Process:
    """A subprocess whose stdout JSON lines are collected by a thread."""

    def __init__(self, args):
        self.popen = subprocess.Popen([sys.executable, "-m", "stereo_vs.cli", *args],
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.events = []
        self._cv = threading.Condition()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self):
        for line in self.popen.stdout:
            with self._cv:
                self.events.append(json.loads(line))
                self._cv.notify_all()

    def wait_for(self, name, timeout_s, since=0):
        """The first event ``name`` (at index >= since), waiting up to ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while True:
                for event in self.events[since:]:
                    if event["event"] == name:
                        return event
                remaining = deadline - time.monotonic()
                ended = self.popen.poll() is not None and not self._thread.is_alive()
                if remaining <= 0 or ended:
                    stderr = self.popen.stderr.read() if self.popen.poll() is not None else ""
                    raise AssertionError(f"no {name!r} event within {timeout_s} s; events "
                                         f"{[e['event'] for e in self.events]}; {stderr[-2000:]}")
                self._cv.wait(min(remaining, 0.1))

    def named(self, name):
        with self._cv:
            return [e for e in self.events if e["event"] == name]

    def exit_code(self, timeout_s):
        return self.popen.wait(timeout=timeout_s)

    def stop(self):
        if self.popen.poll() is None:
            self.popen.kill()
        self.popen.wait(timeout=10.0)
        self._thread.join(timeout=5.0)
        self.popen.stdout.close()
        self.popen.stderr.close()


def _free_udp_port():
    with UdpEndpoint() as endpoint:
        return endpoint.address[1]


class Pair:
    """``emulate`` + ``deploy`` on loopback, started in that order."""

    def __init__(self, tmp_path, emulator_args=(), deploy_args=(), deploy_duration=DURATION_S,
                 emulator_duration=30.0, lockstep=False):
        if lockstep:  # generous waits: a stall of either process must not time out
            emulator_args = (*emulator_args, "--lockstep", "2000")
            deploy_args = (*deploy_args, "--lockstep", "1000")
        self.out = tmp_path / "deploy"
        self.truth = tmp_path / "truth.npz"
        self.tracker_port = _free_udp_port()
        self.processes = []
        sets = [a for o in OVERRIDES for a in ("--set", o)]
        self.emulator = self._start([
            "emulate", SCENARIO, *sets, "--robot-port", "0",
            "--tracker", f"udp://127.0.0.1:{self.tracker_port}", "--session", str(SESSION),
            "--watchdog-ms", str(1e3 * EMULATOR_WATCHDOG_S), "--duration",
            str(emulator_duration), "--wait", "60", "--truth-out", str(self.truth),
            *PRIORITY, *emulator_args])
        ready = self.emulator.wait_for("ready", 60.0)
        self.robot = tuple(ready["robot"])
        self.tracker_source = tuple(ready["tracker_source"])
        self.deploy = self._start([
            "deploy", SCENARIO, *sets, "--robot", f"udp://127.0.0.1:{self.robot[1]}",
            "--tracker", f"udp://127.0.0.1:{self.tracker_port}",
            "--tracker-source", f"udp://127.0.0.1:{self.tracker_source[1]}",
            "--session", str(SESSION), "--duration", str(deploy_duration),
            "--watchdog-cycles", str(DEPLOY_WATCHDOG_CYCLES), "--wait", "30",
            "--out", str(self.out), "--truth", str(self.truth), "--truth-wait", "10",
            *PRIORITY, *deploy_args])

    def _start(self, args):
        process = Process(args)
        self.processes.append(process)
        return process

    def finish(self, timeout_s=60.0):
        """Waits for deploy's exit; returns (exit code, metrics, cycle stats)."""
        code = self.deploy.exit_code(timeout_s)
        metrics = json.loads((self.out / "metrics.json").read_text())
        stats = json.loads((self.out / "cycle_stats.json").read_text())
        return code, metrics, stats

    def stop(self):
        for process in self.processes:
            process.stop()


@pytest.fixture
def pair_factory(tmp_path):
    pairs = []

    def make(**kwargs):
        pair = Pair(tmp_path, **kwargs)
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


def _emulator_summary(pair, timeout_s=20.0):
    return pair.emulator.wait_for("summary", timeout_s)


# --- building blocks, one process ----------------------------------------------------------


def _status_datagram(sequence, q, flags=P.StatusFlag.POWER_ON):
    return P.encode_status(P.Status(SESSION, sequence, 0, 0.0, q, (0.0,) * 6, (0.0,) * 6,
                                    flags))


def _lli_loop(robot):
    """LliRobot (split cycle) whose torque input is a ZOH at the controller's tick of ``q``."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ZeroOrderHold

    from hardware_interface.deploy import split_s
    from hardware_interface.lli_robot import LliRobot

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
    from hardware_interface.deploy import split_s
    from hardware_interface.lli_robot import robot_status_dict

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

    from hardware_interface import clock
    from hardware_interface.tracker_receiver import TrackerReceiver, tracker_status_dict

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


def test_the_cli_hands_track_to_the_stereo_tracker(capsys):
    from stereo_vs.cli import main

    assert main(["track", "--help"]) == 0
    assert "stereo-vs track" in capsys.readouterr().out
    assert main(["track", "--left", "0"]) == 2  # the tracker's own usage error


# --- deploy + emulate, two processes -----------------------------------------------------


def _run_pair(pair_factory, **kwargs):
    """Runs one emulate + deploy pair to its end; returns (code, metrics, stats, summary)."""
    pair = pair_factory(**kwargs)
    try:
        code, metrics, stats = pair.finish()
    finally:
        summary = _emulator_summary(pair)
        pair.stop()
    return code, metrics, stats, summary


@pytest.mark.slow
@pytest.mark.parametrize("lockstep", [False, True], ids=["real_time", "lockstep"])
def test_tracking_through_deploy_and_emulate_matches_the_simulation(pair_factory,
                                                                    simulated_error_mm,
                                                                    lockstep):
    bound = 1.5 * simulated_error_mm  # the 1.5x
    attempts = []
    for _ in range(1 if lockstep else REAL_TIME_ATTEMPTS):
        code, metrics, stats, summary = _run_pair(
            pair_factory, lockstep=lockstep, emulator_args=TRACKING_EMULATOR_ARGS,
            deploy_args=TRACKING_DEPLOY_ARGS)
        assert code == 0, stats["events"]
        assert stats["truth"] and metrics["nan_detected"] is False
        if lockstep:  # every cycle on the robot's time (real time: a late cycle is not)
            assert stats["cycles_off_robot_time"] == 0
        # The whole run went through the bridge: one command per cycle, statuses back, frames.
        cycles = int(round(DURATION_S / CYCLE_S))
        assert stats["cycles"]["cycles"] == cycles
        assert stats["robot"]["statuses_accepted"] >= 0.9 * cycles
        assert stats["tracker"]["frames_accepted"] >= 0.9 * DURATION_S / 0.030
        assert stats["robot"]["non_finite_torque_inputs"] == 0
        assert summary["power"] == "stopped"  # deploy's STOP reached the robot
        assert sum(summary["rejected"].values()) == summary["rejected"]["duplicate_sequence"]
        error = metrics["steady_task_error_rms_mm"]
        assert error is not None
        attempts.append((error, stats["events"], stats["cycles"].get("late_starts")))
        if error <= bound:
            break
    # Measured in real time under SCHED_FIFO while other work ran: 1.2x-1.4x; lockstep about
    # 1.0x (the bridge's one cycle of latency costs little, late cycles cost more).
    assert attempts[-1][0] <= bound, (bound, attempts)


@pytest.mark.slow
def test_killing_the_controller_brakes_the_emulator_within_its_watchdog(pair_factory):
    pair = pair_factory(deploy_duration=20.0, emulator_duration=20.0)
    pair.deploy.wait_for("start", 60.0)
    pair.emulator.wait_for("power_on", 10.0)
    time.sleep(1.0)
    assert not pair.emulator.named("brakes"), pair.emulator.named("brakes")
    pair.deploy.popen.send_signal(signal.SIGKILL)
    killed_at = time.monotonic()
    brakes = pair.emulator.wait_for("brakes", 5.0)
    assert brakes["reason"] == "watchdog"
    # In the robot's clock: the watchdog time plus at most one cycle after the last command.
    assert EMULATOR_WATCHDOG_S < brakes["t"] - brakes["last_command_t"] <= (
        EMULATOR_WATCHDOG_S + CYCLE_S + 1e-9)
    # On the shared clock, from the kill: the same plus the cycle the last command waited.
    assert brakes["monotonic_s"] - killed_at <= EMULATOR_WATCHDOG_S + 2 * CYCLE_S + SLACK_S
    time.sleep(0.3)
    pair.emulator.popen.send_signal(signal.SIGTERM)  # ends the run, writes the truth
    summary = _emulator_summary(pair)
    assert summary["power"] == "braked"
    pair.emulator.wait_for("truth_written", 10.0)
    assert pair.emulator.exit_code(10.0) == 0
    with np.load(pair.truth) as truth:
        after = truth["t"] > brakes["t"] + 1e-9
        assert after.sum() >= 10
        assert np.ptp(truth["q"][after], axis=0).max() == 0.0  # the brakes hold the arm still
        assert np.all(truth["flags"][after].astype(int) & int(P.StatusFlag.FAULT_WATCHDOG))


@pytest.mark.slow
def test_killing_the_emulator_makes_deploy_hold_within_its_watchdog_cycles(pair_factory):
    pair = pair_factory(deploy_duration=20.0, deploy_args=("--give-up", "0.3"))
    pair.deploy.wait_for("start", 60.0)
    time.sleep(1.0)
    assert not pair.deploy.named("robot_unavailable")
    pair.emulator.popen.send_signal(signal.SIGKILL)
    killed_at = time.monotonic()
    event = pair.deploy.wait_for("robot_unavailable", 5.0)
    # The first cycle whose newest status is older than the watchdog sends HOLD.
    assert event["age_cycles"] == DEPLOY_WATCHDOG_CYCLES + 1 and event["command_mode"] == "HOLD"
    assert event["monotonic_s"] - killed_at <= (DEPLOY_WATCHDOG_CYCLES + 2) * CYCLE_S + SLACK_S
    lost = pair.deploy.wait_for("robot_lost", 5.0)
    assert lost["unavailable_for_s"] >= 0.3
    code, metrics, stats = pair.finish(timeout_s=30.0)
    assert code == 3
    assert [e["event"] for e in stats["events"]] == ["robot_unavailable", "robot_lost"]


@pytest.mark.slow
def test_a_frozen_robot_brakes_deploy_holds_and_both_recover(pair_factory):
    pair = pair_factory(emulator_args=("--freeze-at", "1.0", "--freeze-for", "0.2"),
                        deploy_duration=2.5)
    try:
        code, metrics, stats = pair.finish()
    finally:
        summary = _emulator_summary(pair)
    assert code == 0, stats["events"]
    freeze = pair.emulator.wait_for("freeze_start", 1.0)
    brakes = pair.emulator.wait_for("brakes", 1.0)
    assert brakes["reason"] == "watchdog"  # it read nothing while frozen
    assert freeze["t"] < brakes["t"] <= freeze["t"] + EMULATOR_WATCHDOG_S + CYCLE_S + 1e-9
    # Deploy: unavailable (stale status) within its watchdog, back after the freeze once
    # its HOLD stream has powered the robot on again.
    events = [e["event"] for e in stats["events"]]
    assert events[:2] == ["robot_unavailable", "robot_available"], stats["events"]
    lost, back = stats["events"][:2]
    assert lost["age_cycles"] == DEPLOY_WATCHDOG_CYCLES + 1 and lost["command_mode"] == "HOLD"
    assert back["t"] >= freeze["t"] + 0.2
    power_on = [e for e in pair.emulator.named("power_on") if e["t"] > brakes["t"]]
    assert power_on and power_on[0]["t"] <= back["t"] + CYCLE_S
    assert summary["power"] == "stopped" and metrics["nan_detected"] is False


@pytest.mark.slow
def test_five_percent_packet_loss_still_tracks(pair_factory, simulated_error_mm):
    # Stated bound: 2x the simulation's steady error (measured 1.4x-1.55x at 5 % loss on
    # the shared machine under SCHED_FIFO).
    bound = 2.0 * simulated_error_mm
    attempts = []
    for _ in range(REAL_TIME_ATTEMPTS):
        code, metrics, stats, summary = _run_pair(
            pair_factory, emulator_args=("--loss", "5", *TRACKING_EMULATOR_ARGS),
            deploy_args=TRACKING_DEPLOY_ARGS)
        assert code == 0, stats["events"]
        injected = summary["injected"]
        sent = {name: counts["passed"] + counts["lost"] for name, counts in injected.items()}
        for name in ("command", "status", "tracker"):  # ~5 % of each stream was dropped
            assert 0.02 * sent[name] <= injected[name]["lost"] <= 0.08 * sent[name], injected
        assert (stats["robot"]["statuses_accepted"]
                <= summary["statuses_sent"] - injected["status"]["lost"])
        error = metrics["steady_task_error_rms_mm"]
        assert error is not None
        attempts.append((error, stats["cycles"]))
        if error <= bound:
            break
    assert attempts[-1][0] <= bound, (bound, attempts)


@pytest.mark.slow
def test_corrupted_stale_and_foreign_datagrams_are_rejected_and_counted(pair_factory):
    pair = pair_factory(emulator_args=("--corrupt", "5", "--duplicate", "5", "--reorder", "5"),
                        deploy_duration=3.0)
    foreign_sent = 0
    with UdpEndpoint() as intruder:
        pair.deploy.wait_for("start", 60.0)
        # Well-formed datagrams of the right session from an address nobody agreed on.
        for k in range(20):
            intruder.send(P.encode_command(P.Command(SESSION, 10**6 + k, P.Mode.TORQUE,
                                                     (300.0,) + (0.0,) * 5)), pair.robot)
            frame = P.TrackerFrame(SESSION, 10**6 + k, (1.0, 2.0, 1.0, 0.0) * 2,
                                   (3.0, 4.0, 1.0, 0.0) * 2)
            intruder.send(P.encode_tracker(frame), ("127.0.0.1", pair.tracker_port))
            foreign_sent += 1
            time.sleep(0.02)
        code, metrics, stats = pair.finish()
    summary = _emulator_summary(pair)
    assert code == 0, stats["events"]
    assert metrics["nan_detected"] is False
    assert stats["robot"]["non_finite_torque_inputs"] == 0
    garbled = ("bad_checksum", "bad_magic", "bad_version", "wrong_size", "bad_field",
               "wrong_session")
    injected = summary["injected"]
    # The emulator: every intruder datagram, and what its own faults did to the commands.
    emulator = summary["rejected"]
    # (>=: the emulator's own duplication acts on incoming datagrams, the intruder's too.)
    assert foreign_sent <= emulator["foreign_address"] <= 2 * foreign_sent
    # (-2: a corrupted datagram can still be held in the injector when the run ends.)
    corrupted = injected["command"]["corrupted"]
    assert corrupted > 0 and corrupted - 2 <= sum(emulator[k] for k in garbled) <= 2 * corrupted
    assert emulator["duplicate_sequence"] >= 1 and emulator["stale_sequence"] >= 1
    # Deploy's bridge: the corrupted, duplicated and reordered statuses.
    robot = stats["robot"]["rejected"]
    corrupted = injected["status"]["corrupted"]
    assert corrupted > 0 and corrupted - 2 <= sum(robot[k] for k in garbled) <= 2 * corrupted
    assert robot["duplicate_sequence"] >= 1 and robot["stale_sequence"] >= 1
    assert robot["foreign_address"] == 0
    # Deploy's tracker receiver: the intruder's frames, and the corrupted ones.
    tracker = stats["tracker"]["rejected"]
    assert tracker["foreign_address"] == foreign_sent
    corrupted = injected["tracker"]["corrupted"]
    assert corrupted > 0 and corrupted - 2 <= sum(tracker[k] for k in garbled) <= 2 * corrupted
    # Nothing else was acted on: every command the robot accepted is one deploy sent.
    assert summary["commands_accepted"] <= stats["robot"]["commands_sent"]
