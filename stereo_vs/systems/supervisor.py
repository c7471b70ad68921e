"""The supervisor: picks the operating mode from the estimators' and torque stage's status."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from stereo_vs.control import modes
from stereo_vs.control.modes import Mode

# Layout of the memory state.
_TIME_ENTERED = 0  # time the current mode was entered [s]
_RESTART_REFERENCE = 1  # orientation restart count acknowledged so far
_RIG_LATCH_TIME = 2  # time the rig-moved latch was set (negative: not latched) [s]
_NONFINITE_REFERENCE = 3  # non-finite torque count seen so far
_FAULT_UNTIL = 4  # the fault is held until this time [s]
_TARGET_FOUND_SINCE = 5  # when the target estimate stopped being lost (inf: lost) [s]
_MEMORY_SIZE = 6


class Supervisor(LeafSystem):
    """Mode selection (see :mod:`stereo_vs.control.modes` for the rules and priority).

    .. pydrake_system::

        name: Supervisor
        input_ports:
        - target_estimate_status
        - end_effector_estimate_status
        - orientation_status
        - torque_status
        output_ports:
        - mode

    Inputs: ``target_estimate_status``, ``end_effector_estimate_status`` (``estimate_status_size``
    each, starting [valid, time_since_measurement_s]); ``orientation_status`` (5: valid,
    residual_rms_m, points_in_window, restart_count, reason_code); ``torque_status`` (8, from
    :class:`~stereo_vs.systems.torque_output.TorqueOutput`; its last entry is the non-finite
    count).

    Output: ``mode`` (1, state output, updated every ``period_s``).

    Rules, evaluated every tick, highest priority first:
      1. HOLD_FAULT while the torque stage counted a new non-finite torque within the last
         ``fault_hold_s`` (or torque_status is not finite);
      2. HOLD_MARKER_LOST when the end-effector estimate is not valid or its last measurement
         is older than ``marker_lost_after_s``;
      3. HOLD_RIG_MOVED after the orientation's restart count grew, until it is valid again
         (at least ``rig_moved_min_hold_s`` after the restart), if ``hold_on_rig_moved``;
         before the first fit the prior R_ClB is used and the arm servoes;
      4. HOLD_TARGET_LOST when the target estimate is not valid or older than
         ``target_lost_after_s``, and until it has been found again for
         ``target_settle_s`` (``modes.settled_update``);
      5. TRACKING otherwise.
    Non-finite status entries count as "not valid". An estimator whose own ``valid`` flag drops
    after a staleness time shorter than the ``*_lost_after_s`` here makes that shorter time the
    effective one.

    State: the mode (starts as ``initial_mode``: nothing has been measured yet) and a memory
    vector [time entered, acknowledged restart count, rig latch time, acknowledged non-finite
    count, fault-until time, target found-since time].

    Args:
        target_lost_after_s, marker_lost_after_s: allowed measurement ages [s].
        period_s: update period [s].
        rig_moved_min_hold_s: shortest HOLD_RIG_MOVED after a restart [s].
        fault_hold_s: how long a fault is held after the last non-finite torque [s].
        estimate_status_size: size of the two estimate-status ports (>= 2; default 8, the
            layout of ``VisualStateEstimator``'s ``estimate_status``).
        initial_mode: the mode before the first update.
        target_settle_s: how long the target must be found again before the hold ends [s]
            (0: at once).
        rig_moved_max_hold_s: longest HOLD_RIG_MOVED [s] (``modes.rig_moved_update``);
            afterwards the arm servoes with the last estimate until the refit is valid.
        hold_on_rig_moved: False keeps servoing through a rig move with the last orientation
            estimate until the new one is fitted (the paper's Section III-F simulation, which
            relies on the controller's robustness to J_s errors); True holds (Fig. 6 h).
    """

    def __init__(self, target_lost_after_s, marker_lost_after_s, period_s=1e-3,
                 rig_moved_min_hold_s=0.03, fault_hold_s=0.1, estimate_status_size=8,
                 initial_mode=Mode.HOLD_TARGET_LOST, hold_on_rig_moved=True,
                 rig_moved_max_hold_s=np.inf, target_settle_s=0.0):
        super().__init__()
        if estimate_status_size < 2:
            raise ValueError("estimate_status_size must be at least 2")
        self._target_lost_after_s = float(target_lost_after_s)
        self._marker_lost_after_s = float(marker_lost_after_s)
        self._period_s = float(period_s)
        self._rig_moved_min_hold_s = float(rig_moved_min_hold_s)
        self._fault_hold_s = float(fault_hold_s)
        self._hold_on_rig_moved = bool(hold_on_rig_moved)
        self._rig_moved_max_hold_s = float(rig_moved_max_hold_s)
        self._target_settle_s = float(target_settle_s)
        self._target = self.DeclareVectorInputPort("target_estimate_status", estimate_status_size)
        self._marker = self.DeclareVectorInputPort(
            "end_effector_estimate_status", estimate_status_size
        )
        self._orientation = self.DeclareVectorInputPort("orientation_status", 5)
        self._torque = self.DeclareVectorInputPort("torque_status", 8)
        self._mode_index = self.DeclareDiscreteState(BasicVector([float(Mode(initial_mode))]))
        memory = np.zeros(_MEMORY_SIZE)
        memory[_RIG_LATCH_TIME] = -1.0
        memory[_FAULT_UNTIL] = -np.inf
        memory[_TARGET_FOUND_SINCE] = np.inf
        self._memory_index = self.DeclareDiscreteState(BasicVector(memory))
        self.DeclarePeriodicDiscreteUpdateEvent(self._period_s, 0.0, self._update)
        self.DeclareStateOutputPort("mode", self._mode_index)

    @property
    def period_s(self) -> float:
        """The update period [s]."""
        return self._period_s

    def _update(self, context, discrete_state):
        now = context.get_time()
        memory = context.get_discrete_state(self._memory_index).get_value().copy()
        old_mode = context.get_discrete_state(self._mode_index).get_value()[0]
        fault, memory[_NONFINITE_REFERENCE], memory[_FAULT_UNTIL] = modes.fault_update(
            self._torque.Eval(context), memory[_NONFINITE_REFERENCE], memory[_FAULT_UNTIL],
            now, self._fault_hold_s,
        )
        rig_moved, memory[_RESTART_REFERENCE], memory[_RIG_LATCH_TIME] = modes.rig_moved_update(
            self._orientation.Eval(context), memory[_RESTART_REFERENCE],
            memory[_RIG_LATCH_TIME], now, self._rig_moved_min_hold_s, self._rig_moved_max_hold_s,
        )
        target_settled, memory[_TARGET_FOUND_SINCE] = modes.settled_update(
            modes.estimate_lost(self._target.Eval(context), self._target_lost_after_s),
            memory[_TARGET_FOUND_SINCE], now, self._target_settle_s,
        )
        mode = modes.select_mode(
            fault=fault,
            marker_lost=modes.estimate_lost(self._marker.Eval(context), self._marker_lost_after_s),
            rig_moved=rig_moved and self._hold_on_rig_moved,
            target_lost=not target_settled,
        )
        if float(mode) != old_mode:
            memory[_TIME_ENTERED] = now
        discrete_state.get_mutable_vector(self._mode_index).SetFromVector([float(mode)])
        discrete_state.get_mutable_vector(self._memory_index).SetFromVector(memory)
