"""``stereo-vs deploy``: the ``controller`` Diagram in real time against the robot bridge.

The deployment Diagram wires ``LliRobot`` and ``TrackerReceiver`` to the ``controller``
exactly as ``stereo_vs.simulation`` wires the station (the same port names,
``simulation.WIRED_PORTS``). Every system of it runs at the bridge cycle ``cycle_s``
(``controller.period_s`` is set to it unless ``--set controller.period_s=...`` says
otherwise). Measured on the 2-core development machine under SCHED_FIFO
(``benchmarks/deploy_jitter.py``, provisional): at 4 ms (the public CS8C clients' cycle)
the whole Diagram step costs 1.6 ms median, 4.0 ms p99, the period's p99 is 4.3 ms (jitter
p99 0.47 ms) with 1.2 % missed deadlines; a 1 ms controller costs 1.1 ms median per 1 ms
tick, misses every deadline and the loop diverges, so 4 ms is the default. A 1 ms bridge
with the controller every fourth cycle (``--cycle-ms 1 --set controller.period_s=0.004``)
also runs (period p99 2.5 ms, the ticks that run the controller overrun).

Real time: cycle ``k`` starts when the robot's status of that cycle arrives, as the public
LLI clients run, within ``[-STATUS_EARLY, +STATUS_LATE]`` cycles of when it is due on
``CLOCK_MONOTONIC`` (:class:`hardware_interface.clock.Pacer`, its phase set by the arrival
of a robot status, and the Simulator's time set to that status's robot time ``t0``, so the
controller's clock is the robot's; a lost status makes a cycle start at the late bound, a
late cycle starts at once): ``Simulator.AdvanceTo(t0 + k * cycle_s + 2 split)`` processes,
back to back, the receive of the statuses and the tracker poll at ``k cycle_s - split``,
the controller tick at ``k cycle_s`` and the send of the command at ``k cycle_s + split``
(:func:`build_deployment`; times from ``t0``), and returns. So the torque computed from a
status leaves in the same cycle and reaches the robot before its next cycle: one cycle from
measurement to applied torque, as with the public LLI clients (the simulation has none:
its controller reads the plant's state at its tick).

Lockstep (``--lockstep MS``, with ``emulate --lockstep``): each cycle starts when the
robot's next status arrives (at most ``MS`` later) instead of when the wall clock says, and
capture times are taken in the robot's clock, deploy's own; the closed loop is the same as
in real time, without depending on the machine keeping up (the loopback tracking test uses
it). It assumes no datagram is lost: a lost command makes deploy run one cycle more than
the robot, after which deploy's clock is a cycle off the robot's (counted in
``cycle_stats.json`` as ``cycles_off_robot_time``, which in real time counts the cycles
whose newest status is not the robot's current one).

Safety: ``LliRobot`` sends HOLD whenever the robot is unavailable (stale status, or the
robot reports no power / brakes / stopped). Deploy reports every change of availability
on stdout (``robot_unavailable`` with the age of the newest status in cycles and the mode of
the command sent, ``robot_available``) and ends with ``robot_lost`` (exit code 3) after the
robot has been unavailable for ``give_up_s``, or with ``robot_fault`` (exit code 3) at a
joint-limit fault, which holding does not clear. At the end it sends STOP.

Outputs in ``--out DIR``: ``metrics.json`` (``stereo_vs.metrics``; the task error uses the
emulator's truth log, ``--truth FILE``, interpolated on the shared monotonic clock; without
it the task-error metrics are null), ``cycle_stats.json`` (period p50/p99/max, jitter,
missed deadlines, per-cycle compute of the whole Diagram step median/p99, the bridge's and
the receiver's counters, the events) and ``log.npz``.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from hardware_interface import clock
from hardware_interface.emulator import add_process_arguments, apply_priority, parse_udp_url

#: Log keys of the station-side truth, filled from the emulator's truth log.
TRUTH_KEYS = ("p_W_target", "p_W_end_effector", "X_WCl", "R_ClB_true")
_TRUTH_SIZES = {"p_W_target": 3, "p_W_end_effector": 3, "X_WCl": 12, "R_ClB_true": 9}

#: Real time: a cycle starts when the robot's status of that cycle arrives, at the earliest
#: ``STATUS_EARLY`` cycles before and at the latest ``STATUS_LATE`` cycles after the instant
#: it is expected on deploy's schedule (a lost or late status: the cycle runs without it);
#: 1 ms and 1.5 ms at 4 ms.
STATUS_EARLY = 0.25
STATUS_LATE = 0.375

#: Robot-side log keys and ports.
ROBOT_LOGS = {"q": "tx90.position_measured", "v": "tx90.velocity_measured",
              "tau_measured": "tx90.torque_measured", "robot_status": "robot_status"}


@dataclasses.dataclass
class Deployment:
    """The built deployment Diagram and handles to its parts."""

    diagram: object
    lli: object
    receiver: object
    controller: object
    loggers: dict

    def close(self) -> None:
        self.lli.close()
        self.receiver.close()


def split_s(cycle_s: float) -> float:
    """Simulated time between receiving, the controller's tick and sending [s]: 1/40 cycle.

    The three run back to back in one wall-clock cycle; the offsets only order them."""
    return cycle_s / 40.0


def build_deployment(scenario, robot_address, tracker_bind, session_id: int,
                     cycle_s: float = 0.004, watchdog_cycles: int = 5,
                     tracker_source=None, *, capture_clock: str = "monotonic",
                     allow_remote: bool = False) -> Deployment:
    """LliRobot + TrackerReceiver + controller, wired by name, with loggers.

    The receiver converts capture times from the shared monotonic clock (PROTOCOL.md
    section 3), or passes them through with ``capture_clock="simulator"`` (lockstep). Per
    cycle ``k``: the receiver polls and ``LliRobot`` receives at
    ``k cycle_s - split``, the controller ticks at ``k cycle_s``, ``LliRobot`` sends at
    ``k cycle_s + split`` (:func:`split_s`): the torque computed from a status leaves in the
    same cycle.
    """
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput

    from hardware_interface.lli_robot import LliRobot
    from hardware_interface.tracker_receiver import TrackerReceiver
    from stereo_vs.controller import make_controller
    from stereo_vs.simulation import CONTROLLER_LOGS, WIRED_PORTS

    controller = make_controller(scenario)
    split = split_s(cycle_s)
    lli = LliRobot(robot_address, session_id, cycle_s=cycle_s, watchdog_cycles=watchdog_cycles,
                   split_s=split, allow_remote=allow_remote)
    try:
        receiver = TrackerReceiver(tracker_bind, session_id, period_s=cycle_s,
                                   tracker_address=tracker_source, capture_clock=capture_clock,
                                   offset_s=cycle_s - split, allow_remote=allow_remote)
    except (OSError, ValueError):
        lli.close()
        raise
    builder = DiagramBuilder()
    r = builder.AddNamedSystem("lli_robot", lli)
    t = builder.AddNamedSystem("tracker_receiver", receiver)
    c = builder.AddNamedSystem("controller", controller.diagram)
    for name in WIRED_PORTS:
        source = r if name.startswith("tx90.") else t
        builder.Connect(source.GetOutputPort(name), c.GetInputPort(name))
    builder.Connect(c.GetOutputPort("tx90.torque_commanded"),
                    r.GetInputPort("tx90.torque_commanded"))
    period = scenario.log_period_s
    loggers = {key: LogVectorOutput(c.GetOutputPort(port), builder, period)
               for key, port in CONTROLLER_LOGS.items()}
    for key, port in ROBOT_LOGS.items():
        loggers[key] = LogVectorOutput(r.GetOutputPort(port), builder, period)
    for name in ("tracker_status", "target_stereo_pixels", "end_effector_stereo_pixels"):
        loggers[name] = LogVectorOutput(t.GetOutputPort(name), builder, period)
    diagram = builder.Build()
    diagram.set_name(f"deploy:{scenario.name}")
    return Deployment(diagram, lli, receiver, controller, loggers)


def _emit(stream, event: str, **fields) -> None:
    stream.write(json.dumps({"event": event, **fields}, allow_nan=False) + "\n")
    stream.flush()


def load_truth(path: Path, session_id: int, timeout_s: float) -> dict | None:
    """The emulator's truth log for ``session_id``, waiting up to ``timeout_s`` for it."""
    deadline = clock.now() + timeout_s
    while True:
        if Path(path).exists():
            with np.load(path) as data:
                truth = {key: data[key] for key in data.files}
            if int(truth.get("session_id", -1)) == session_id:
                return truth
        if clock.now() >= deadline:
            return None
        time.sleep(0.05)


def merge_truth(log: dict, monotonic_of_t: np.ndarray, truth: dict | None) -> None:
    """Adds the truth keys to ``log``, interpolated at each sample's monotonic time.

    Samples outside the truth log's time span (and every sample without truth) are NaN, so
    ``compute_metrics`` leaves the task error undefined there rather than guessing.
    """
    n = np.asarray(log["t"]).size
    for key in TRUTH_KEYS:
        size = _TRUTH_SIZES[key]
        values = np.full((n, size), np.nan)
        if truth is not None and truth["t"].size >= 2:
            source = np.asarray(truth[key], float).reshape(-1, size)
            for j in range(size):
                values[:, j] = np.interp(monotonic_of_t, truth["monotonic_s"], source[:, j],
                                         left=np.nan, right=np.nan)
        log[key] = values


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``deploy`` options (``stereo_vs.cli``)."""
    parser.add_argument("--robot", required=True, metavar="udp://HOST:PORT",
                        help="the robot bridge (or the emulator)")
    parser.add_argument("--tracker", required=True, metavar="udp://HOST:PORT",
                        help="local address the tracker frames arrive at")
    parser.add_argument("--tracker-source", metavar="udp://HOST:PORT",
                        help="accept tracker frames only from there (default: any sender)")
    parser.add_argument("--session", type=int, default=1, metavar="N")
    parser.add_argument("--cycle-ms", type=float, default=4.0)
    parser.add_argument("--watchdog-cycles", type=int, default=5)
    parser.add_argument("--duration", type=float, metavar="S",
                        help="run time [s] (default: the scenario's duration_s)")
    parser.add_argument("--wait", type=float, default=10.0, metavar="S",
                        help="how long to wait for the robot to power on")
    parser.add_argument("--give-up", type=float, default=0.5, metavar="S",
                        help="end (exit 3) after the robot was unavailable this long")
    parser.add_argument("--out", type=Path, metavar="DIR",
                        help="output folder (default: out/deploy-<scenario name>)")
    parser.add_argument("--truth", type=Path, metavar="FILE",
                        help="the emulator's --truth-out file, for the task error")
    parser.add_argument("--truth-wait", type=float, default=5.0, metavar="S")
    parser.add_argument("--lockstep", type=float, metavar="MS",
                        help="not real time: each cycle starts on the robot's next status (at "
                        "most MS later; with emulate --lockstep and a longer MS there)")
    add_process_arguments(parser)


def _counters(status: dict) -> dict:
    return {k[len("rejected_"):]: int(v) for k, v in status.items() if k.startswith("rejected_")}


def run(args, scenario, out=sys.stdout) -> int:
    """``stereo-vs deploy``: returns 0 (done), 1 (robot never came up), 3 (robot lost or
    joint-limit fault)."""
    from pydrake.systems.analysis import Simulator

    from hardware_interface.lli_robot import ROBOT_STATUS, robot_status_dict
    from hardware_interface.protocol import Mode, StatusFlag
    from hardware_interface.tracker_receiver import tracker_status_dict
    from stereo_vs.metrics import compute_metrics
    from stereo_vs.simulation import collect_log
    from stereo_vs.station import base_pose

    apply_priority(args, out)
    cycle_s = 1e-3 * args.cycle_ms
    duration = scenario.duration_s if args.duration is None else float(args.duration)
    source = None if args.tracker_source is None else parse_udp_url(args.tracker_source)
    deployment = build_deployment(
        scenario, parse_udp_url(args.robot), parse_udp_url(args.tracker), args.session,
        cycle_s, args.watchdog_cycles, source,
        capture_clock="monotonic" if args.lockstep is None else "simulator",
        allow_remote=args.allow_remote)
    try:
        lli, diagram = deployment.lli, deployment.diagram
        simulator = Simulator(diagram)
        context = simulator.get_mutable_context()
        lli_context = lli.GetMyContextFromRoot(context)
        status_port = lli.GetOutputPort("robot_status")
        _emit(out, "ready", robot=list(parse_udp_url(args.robot)), robot_bind=list(lli.address),
              tracker_bind=list(deployment.receiver.address), cycle_s=cycle_s,
              controller_period_s=scenario.controller.period_s,
              watchdog_cycles=lli.watchdog_cycles, session=args.session)
        # Everything built so far is long-lived: keep it out of the collector's scans, whose
        # full passes over the whole heap otherwise stall a cycle by tens of ms.
        gc.collect()
        gc.freeze()
        if not lli.wait_for_robot(lli_context, timeout_s=args.wait):
            _emit(out, "robot_not_available", waited_s=args.wait)
            return 1
        # Start the cycles just after a status arrives, at the robot's time: the robot sends
        # at the start of its cycle, so the command computed from it arrives before the
        # robot's next cycle (one cycle from measurement to applied torque, as with the
        # public LLI clients), and the controller's periodic events (the orientation
        # estimator's, tied to the camera period) fall where they do in simulation. Both
        # ends pace on CLOCK_MONOTONIC with the same period, so the phase holds.
        t0 = lli.sync_to_robot(lli_context, timeout_s=args.wait)
        if t0 is None:
            _emit(out, "robot_not_available", waited_s=args.wait)
            return 1
        split = split_s(cycle_s)
        if args.lockstep is not None:
            # The HOLD that sync_to_robot answered with makes a lockstep robot run its next
            # cycle: the loop starts with that cycle's status, received in cycle 0.
            t0 += cycle_s
        pacer = clock.Pacer(cycle_s)
        start = pacer.start()  # the status of cycle k is due at start + k cycle_s
        # From just before t0, so that cycle 0 has its receive (at t0 - split) too.
        context.SetTime(t0 - 2.0 * split)
        simulator.Initialize()
        _emit(out, "start", monotonic_s=start, t=t0)
        events, code, slips = [], 0, 0
        available, unavailable_since = True, None
        n_cycles = int(round(duration / cycle_s))
        for k in range(n_cycles):
            if args.lockstep is not None:  # the robot's next status, or the timeout
                lli.status_readable(1e-3 * args.lockstep)
                pacer.begin(k)
            elif k == 0:  # its status was the one sync_to_robot took
                pacer.begin(k, due=start)
            else:  # on the status's arrival, as the public LLI clients run (S2)
                due = pacer.due(k)
                clock.sleep_until(due - STATUS_EARLY * cycle_s)
                lli.status_readable(due + STATUS_LATE * cycle_s - clock.now())
                pacer.begin(k, due=due)
            simulator.AdvanceTo(t0 + k * cycle_s + 2.0 * split)
            pacer.done()
            status = status_port.Eval(lli_context)
            if abs(status[ROBOT_STATUS["robot_time"]] - (t0 + k * cycle_s)) > 0.5 * cycle_s:
                slips += 1  # the robot's time is not this cycle's (lockstep: a lost datagram)
            now_available = status[ROBOT_STATUS["available"]] > 0.5
            if now_available != available:
                available = now_available
                fields = robot_status_dict(status)
                event = {
                    "event": "robot_available" if available else "robot_unavailable",
                    "cycle": k, "t": t0 + k * cycle_s, "monotonic_s": clock.now(),
                    "age_cycles": int(fields["age_cycles"]), "flags": int(fields["flags"]),
                    "command_mode": Mode(int(fields["command_mode"])).name,
                    "command_sequence": int(fields["command_sequence"]),
                }
                events.append(event)
                _emit(out, **event)
                unavailable_since = None if available else k * cycle_s
            lost = (unavailable_since is not None
                    and k * cycle_s - unavailable_since >= args.give_up)
            joint_limit = int(status[ROBOT_STATUS["flags"]]) & StatusFlag.FAULT_JOINT_LIMIT
            if lost or joint_limit:
                # A joint-limit fault does not clear by holding: the arm must be moved out of
                # the limit by other means, so the session ends.
                event = {"event": "robot_lost" if lost else "robot_fault", "cycle": k,
                         "t": t0 + k * cycle_s, "flags": int(status[ROBOT_STATUS["flags"]]),
                         "unavailable_for_s": (0.0 if unavailable_since is None
                                               else k * cycle_s - unavailable_since)}
                events.append(event)
                _emit(out, **event)
                code = 3
                break
        for _ in range(3):  # STOP, repeated in case one is lost (duplicates are dropped)
            lli.send_stop(lli_context)
            time.sleep(cycle_s)
        wall = pacer.records()[1][-1] - start if pacer.records()[1].size else 0.0
        stats = pacer.statistics()
        robot = robot_status_dict(status_port.Eval(lli_context))
        tracker = tracker_status_dict(
            deployment.receiver.GetOutputPort("tracker_status").Eval(
                deployment.receiver.GetMyContextFromRoot(context)))

        # collect_log reads the loggers and the station's base pose (for the scenario's
        # standoff in world axes); the deployment has no station, only the same base pose.
        log = collect_log(SimpleNamespace(loggers=deployment.loggers,
                                          station=SimpleNamespace(X_WB=base_pose(scenario))),
                          context, scenario)
        starts, _ = pacer.records()
        cycle_times = t0 + cycle_s * np.arange(starts.size)
        monotonic_of_t = np.interp(log["t"], cycle_times, starts) if starts.size else log["t"]
        truth = None
        if args.truth is not None:
            # The emulator writes its truth after the STOP; a lost robot may never write it.
            truth = load_truth(args.truth, args.session, args.truth_wait if code == 0 else 0.0)
            if truth is None:
                _emit(out, "truth_missing", path=str(args.truth))
        merge_truth(log, monotonic_of_t, truth)
        log["monotonic_s"] = monotonic_of_t
        metrics = compute_metrics(log, scenario, float(wall), float(context.get_time() - t0))

        summary = {
            "cycle_s": cycle_s, "controller_period_s": scenario.controller.period_s,
            "cycles": stats, "robot": {
                "statuses_accepted": int(robot["statuses_accepted"]),
                "commands_sent": int(robot["command_sequence"]),
                "unsent_commands": int(robot["unsent_commands"]),
                "saturated_torque_inputs": int(robot["saturated_torque_inputs"]),
                "non_finite_torque_inputs": int(robot["non_finite_torque_inputs"]),
                "rejected": _counters(robot)},
            "tracker": {"frames_accepted": int(tracker["frames_accepted"]),
                        "rejected": _counters(tracker)},
            "truth": truth is not None, "events": events, "exit_code": code,
            "cycles_off_robot_time": slips,
        }
        directory = args.out if args.out is not None else Path("out") / f"deploy-{scenario.name}"
        directory.mkdir(parents=True, exist_ok=True)
        (directory / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False)
                                                + "\n")
        (directory / "cycle_stats.json").write_text(json.dumps(summary, indent=2) + "\n")
        np.savez_compressed(directory / "log.npz", **log)
        _emit(out, "summary", **{k: summary[k] for k in ("cycles", "robot", "tracker")},
              steady_task_error_rms_mm=metrics["steady_task_error_rms_mm"])
        print(summary_line(stats), file=sys.stderr)
        return code
    finally:
        deployment.close()


def summary_line(stats: dict) -> str:
    """One human line of cycle statistics."""
    p, c = stats["period"], stats["compute"]

    def f(x):
        return "n/a" if x is None else f"{x:.2f}"

    return (f"deploy: {stats['cycles']} cycles of {stats['nominal_period_ms']:.1f} ms: period "
            f"p50 {f(p['p50_ms'])} / p99 {f(p['p99_ms'])} / max {f(p['max_ms'])} ms, missed "
            f"deadlines {stats['missed_deadlines']}, compute per cycle median "
            f"{f(c['median_ms'])} / p99 {f(c['p99_ms'])} ms")
