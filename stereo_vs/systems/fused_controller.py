"""The ``fused`` build of the controller: one LeafSystem calling every element's step.

Same element list (:class:`~stereo_vs.systems.elements.ControllerElements`), same steps and
the same exported ports as the ``diagram`` build (``stereo_vs.controller``), so the same
torques bit for bit (``tests/systems/test_builds_identical.py``); without the 36-55 port and
cache callbacks per tick of a Diagram of shells.
"""

from __future__ import annotations

import functools

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from stereo_vs import measurement
from stereo_vs.constraints import forces_step as fs
from stereo_vs.control import classical_step as cs
from stereo_vs.control import estimator_step as es
from stereo_vs.control import reference_step as rs
from stereo_vs.control import servo_step as sv
from stereo_vs.control import supervisor_step as ss
from stereo_vs.systems.elements import ControllerElements
from stereo_vs.systems.target_offset import offset_point
from stereo_vs.vision import orientation_step as os_
from stereo_vs.vision import virtual_camera as vc
from stereo_vs.vision.triangulation_step import triangulate_marker

MARKERS = measurement.MARKERS
_ZERO3 = np.zeros(3)
_CAPTURE_TIMES = [measurement.CAPTURE_TIME, measurement.PER_CAMERA + measurement.CAPTURE_TIME]


class FusedController(LeafSystem):
    """Every controller element in one LeafSystem, each element's state groups in their own
    blocks of one discrete state vector.

    .. pydrake_system::

        name: FusedController
        input_ports:
        - tx90.position_measured
        - tx90.velocity_measured
        - target_stereo_pixels
        - end_effector_stereo_pixels
        output_ports:
        - tx90.torque_commanded
        - X_s
        - X_s_desired
        - S_s_delta
        - mode
        - R_ClB
        - orientation_status
        - torque_status
        - Theta_hat
        - target_estimate_status
        - end_effector_estimate_status
        - constraint_status (constraints enabled only)

    Inputs and outputs as the ``controller`` Diagram (``stereo_vs.controller``); the torque
    is a state output port of its own group, every other output a block of the state vector
    (evaluated once per change of the state, when a logger asks). Two periodic
    discrete updates on the same 1 ms grid (offset 0), both reading the pre-update Context
    like the Diagram's shells:

    - the Kabsch update (:mod:`stereo_vs.vision.orientation_step`): triangulates the
      end-effector's pixels and, when a new capture appears, takes the pair with the
      forward kinematics;
    - the tick: forward kinematics (a cache entry shared with the Kabsch update: evaluated
      once per tick), the feedthrough chain of the Diagram (target standoff, virtual cameras,
      visual Jacobian, sliding-mode reference, adaptive law, wrist hold, constraint forces)
      from the pre-update states, then every element's update: both EKFs, the supervisor,
      the reference's integrators, Theta hat, the wrist integral, the torque output.

    Diagnostics: ``X_s``, ``X_s_desired`` and ``S_s_delta`` (and ``constraint_status``) are
    what the last tick (or the initialisation event, before the first tick) computed; in the
    Diagram they are feedthrough outputs evaluated on demand, so here a logger reads them one
    tick later (the commanded torque is the same).
    """

    def __init__(self, elements: ControllerElements):
        super().__init__()
        e = self._e = elements
        h = e.period_s
        self._q = self.DeclareVectorInputPort("tx90.position_measured", 6)
        self._v = self.DeclareVectorInputPort("tx90.velocity_measured", 6)
        self._pixels = {m: self.DeclareVectorInputPort(measurement.port_name(m), measurement.SIZE)
                        for m in MARKERS}

        # Every element's state groups are blocks of one discrete state vector: one pydrake
        # call reads (or writes) all of them, where a group each cost ~2 us per group per tick.
        self._initial = []
        self._ekf = {m: self._blocks(es.initial_state(e.estimators[m])) for m in MARKERS}
        self._orient = self._blocks(os_.initial_state(e.orientation))
        self._sup = self._blocks(ss.initial_state(e.supervisor))
        self._ref = self._blocks({"x": rs.initial_state()})["x"]
        self._adapt = self._blocks(sv.adaptive_initial_state(e.adaptive))
        self._wrist = self._blocks(sv.wrist_initial_state())
        torque = sv.torque_initial_state()  # "tau" gets a group of its own (below)
        self._torque = self._blocks({"torque_status": torque["torque_status"]})
        self._classical = (self._blocks(cs.initial_state()) if e.classical is not None
                           else None)
        diagnostics = {"X_s": np.zeros(3), "X_s_desired": np.zeros(3), "S_s_delta": np.zeros(3)}
        if e.constraints is not None:
            self._bad = self._blocks({"bad": np.zeros(1)})["bad"]
            diagnostics["constraint_status"] = np.zeros(fs.STATUS_SIZE)
        self._diag = self._blocks(diagnostics)
        self._xd = self.DeclareDiscreteState(np.concatenate(self._initial))
        del self._initial
        # The command is its own group, a state output port: read every tick (by the plant
        # or the hardware) without a Python callback.
        self._tau = self.DeclareDiscreteState(torque["tau"])

        # Forward kinematics once per tick, shared by the two updates.
        self._kinematics = self.DeclareCacheEntry(
            "[p_BP, v_BP, Jq_BP, Jqdot_BP]",
            ValueProducer(allocate=AbstractValue.Make(np.zeros(e.kinematics.size)).Clone,
                          calc=self._calc_kinematics),
            prerequisites_of_calc={self.input_port_ticket(self._q.get_index()),
                                   self.input_port_ticket(self._v.get_index())},
        )
        self.DeclarePeriodicDiscreteUpdateEvent(h, 0.0, self._kabsch_update)
        self.DeclarePeriodicDiscreteUpdateEvent(h, 0.0, self._tick)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)

        self.DeclareStateOutputPort("tx90.torque_commanded", self._tau)
        outputs = [("X_s", self._diag["X_s"]), ("X_s_desired", self._diag["X_s_desired"]),
                   ("S_s_delta", self._diag["S_s_delta"]), ("mode", self._sup["mode"]),
                   ("R_ClB", self._orient["R_ClB"]),
                   ("orientation_status", self._orient["orientation_status"]),
                   ("torque_status", self._torque["torque_status"]),
                   ("Theta_hat", self._adapt["Theta_hat"])]
        # The EKFs' status (estimator_step.STATUS_FIELDS).
        outputs += [(f"{m}_estimate_status", self._ekf[m]["estimate_status"]) for m in MARKERS]
        if e.constraints is not None:
            outputs.append(("constraint_status", self._diag["constraint_status"]))
        for name, block in outputs:
            self.DeclareVectorOutputPort(
                name, block.stop - block.start, functools.partial(self._calc_block, block),
                prerequisites_of_calc={self.discrete_state_ticket(self._xd)})
        self._R_VB_key, self._R_VB = None, None

    @property
    def elements(self) -> ControllerElements:
        return self._e

    # ---- helpers ---------------------------------------------------------------------------
    def _calc_kinematics(self, context, value):
        value.set_value(self._e.kinematics.evaluate(self._q.Eval(context), self._v.Eval(context)))

    def _R_VB_of(self, R_ClB) -> np.ndarray:
        """R_VB = R_VCl R_ClB (checked to be a rotation; with the affine fit R_ClB is its map
        A_ClB, checked to be a camera's) once per change of the estimate."""
        key = R_ClB.tobytes()
        if key != self._R_VB_key:
            self._R_VB = vc.rotation_VB(self._e.camera, R_ClB.reshape(3, 3),
                                        self._e.orientation.fit == "affine")
            self._R_VB_key = key
        return self._R_VB

    def _blocks(self, initial: dict) -> dict[str, slice]:
        """Appends an element's state groups to the state vector; their blocks in it."""
        start = sum(value.size for value in self._initial)
        blocks = {}
        for name, value in initial.items():
            value = np.asarray(value, dtype=float).reshape(-1)
            blocks[name] = slice(start, start + value.size)
            start += value.size
            self._initial.append(value)
        return blocks

    @staticmethod
    def _views(x, blocks) -> dict:
        """Views of the blocks ``blocks`` of the state vector ``x`` (writes go to ``x``)."""
        return {name: x[block] for name, block in blocks.items()}

    def _calc_block(self, block, context, output):
        output.SetFromVector(context.get_discrete_state(self._xd).get_value()[block])

    def _chain(self, now, A_ClB, ekf, mode, x_ref, v, kin):
        """The Diagram's feedthrough chain from the pre-update state: the reference inputs and
        the reference (eqs. 2-13, 19-25)."""
        e = self._e
        visual = {}
        for m in MARKERS:
            p_Cl = ekf[m]["p_Cl"]
            if m == "target" and e.desired_offset_B is not None:
                p_Cl = offset_point(p_Cl, A_ClB, e.desired_offset_B)
            X_V = vc.reorient(e.camera.R_VCl, p_Cl)  # eq. 2
            Xdot_V = vc.reorient(e.camera.R_VCl, ekf[m]["v_Cl"])
            if m == "target" and e.acceleration_feedforward:
                Xddot_V = vc.reorient(e.camera.R_VCl, ekf[m]["a_Cl"])
                visual[m] = (X_V, Xdot_V, *vc.visual_motion(e.camera, X_V, Xdot_V, Xddot_V))
            else:  # the same numbers as visual_motion's, without the unused acceleration
                visual[m] = (X_V, Xdot_V, vc.virtual_project(e.camera, X_V),  # eq. 8
                             vc.J_alpha(e.camera, X_V) @ Xdot_V, _ZERO3)  # eq. 9
        X_V, Xdot_V, X_s, Xdot_s, _ = visual["end_effector"]
        _, _, X_sd, Xdot_sd, Xddot_sd = visual["target"]
        n = e.kinematics.servoed.size
        _, J_s, Jdot_s = vc.visual_jacobians(
            e.camera, X_V, Xdot_V, self._R_VB_of(A_ClB), kin[6:6 + 3 * n].reshape(3, n),
            kin[6 + 3 * n:].reshape(3, n))  # eqs. 12, 13 and d/dt eq. 13
        u = rs.ReferenceInputs(X_s, Xdot_s, X_sd, Xdot_sd,
                               Xddot_sd if e.acceleration_feedforward else _ZERO3,
                               J_s.reshape(-1), Jdot_s.reshape(-1), v[:3], mode)
        return u, rs.evaluate(e.reference, x_ref, u, now)

    def _classical_reference(self, now, q, u, R_ClB, A_ClB, ekf, kin, state):
        """The classical method's reference (controller.method), from the pre-update state
        like the Diagram's ``classical_reference``."""
        e = self._e
        p_target = ekf["target"]["p_Cl"]
        if e.desired_offset_B is not None:
            p_target = offset_point(p_target, A_ClB, e.desired_offset_B)
        n = 3 * e.kinematics.servoed.size
        c_in = cs.ClassicalInputs(
            q[:3], u.qdot, kin[6:6 + n], kin[6 + n:], R_ClB, p_target, ekf["target"]["v_Cl"],
            ekf["target"]["a_Cl"], ekf["end_effector"]["p_Cl"], ekf["end_effector"]["v_Cl"],
            u.X_s, u.Xdot_s, u.X_s_desired, u.Xdot_s_desired, u.Xddot_s_desired, u.J_s,
            u.Jdot_s, u.mode)
        return cs.evaluate(e.classical, state, c_in, now)

    # ---- events ----------------------------------------------------------------------------
    def _initialize(self, context, discrete_state):
        x = context.get_discrete_state(self._xd).get_value()
        ekf = {m: self._views(x, self._ekf[m]) for m in MARKERS}
        q, v = self._q.Eval(context), self._v.Eval(context)
        u, r = self._chain(context.get_time(), x[self._orient["A_ClB"]], ekf,
                           x[self._sup["mode"]], x[self._ref], v,
                           self._kinematics.Eval(context))
        new = discrete_state.get_mutable_value(self._xd)
        new[self._ref] = rs.initialized(r, context.get_time())
        # The diagnostics before the first tick: what the Diagram's ports would show.
        self._write_diagnostics(new, u, r, q, v)

    def _write_diagnostics(self, new, u, r, q, v, constraint_status=None):
        """The diagnostic blocks of ``new`` (the state vector after the update)."""
        diag = self._views(new, self._diag)
        diag["X_s"][:], diag["X_s_desired"][:], diag["S_s_delta"][:] = (
            u.X_s, u.X_s_desired, r.S_s_delta)
        if self._e.constraints is not None:
            if constraint_status is None:
                _, constraint_status = self._e.constraints(q, v)
            diag["constraint_status"][:-1] = constraint_status
            diag["constraint_status"][-1] = new[self._bad][0]

    def _kabsch_update(self, context, discrete_state):
        e = self._e
        if not e.orientation_online:  # controller.orientation: prior
            return
        raw = self._pixels["end_effector"].Eval(context)
        book = {"book": context.get_discrete_state(self._xd).get_value()[self._orient["book"]]}
        new = None
        if e.orientation.history_size > 0:  # p_B at every tick, for pairing at capture time
            new = discrete_state.get_mutable_value(self._xd)
            os_.record_kinematics(e.orientation, self._views(new, self._orient),
                                  context.get_time(), self._kinematics.Eval(context)[:3])
        # Triangulate only a new capture (its status carries the later capture time).
        if not os_.is_new_pair(book, (1.0, 0.0, max(raw[_CAPTURE_TIMES]))):
            return
        tri = triangulate_marker(e.rig, raw, e.max_reprojection_error_px)
        if not os_.is_new_pair(book, tri[3:]):
            return
        kin = self._kinematics.Eval(context)
        if new is None:
            new = discrete_state.get_mutable_value(self._xd)
        os_.step(e.orientation, self._views(new, self._orient), kin[:3], tri[:3], tri[3:])

    def _tick(self, context, discrete_state):
        e = self._e
        now = context.get_time()
        q, v = self._q.Eval(context), self._v.Eval(context)
        kin = self._kinematics.Eval(context)
        # Every element's state: views of the update's copy, which holds the pre-update
        # values until the element's own step writes it. The Kabsch update writes its groups
        # into the same copy, perhaps before this one: its outputs are read from the Context.
        x = context.get_discrete_state(self._xd).get_value()
        new = discrete_state.get_mutable_value(self._xd)
        R_ClB = x[self._orient["R_ClB"]]
        A_ClB = x[self._orient["A_ClB"]]  # the fit's map (R_ClB for a rotation)
        orientation_status = x[self._orient["orientation_status"]]
        ekf = {m: self._views(new, self._ekf[m]) for m in MARKERS}
        sup = self._views(new, self._sup)
        adaptive = self._views(new, self._adapt)
        wrist = self._views(new, self._wrist)
        torque = self._views(new, self._torque)
        torque["tau"] = discrete_state.get_mutable_value(self._tau)
        x_ref = new[self._ref]
        # What other elements read of these, copied before their owners step.
        mode = sup["mode"].copy()
        statuses = [ekf[m]["estimate_status"].copy() for m in MARKERS]
        torque_status = torque["torque_status"].copy()

        # The feedthrough chain (as in the Diagram), then each element's update.
        u, r = self._chain(now, A_ClB, ekf, mode, x_ref, v, kin)
        if e.classical is None:
            a_in = sv.AdaptiveInputs(q[:3], v[:3], r.qr_dot, r.qr_ddot, r.S_q, mode)
        else:  # computed torque through eq. (26) (classical_step)
            classical = self._views(new, self._classical)
            c_out = self._classical_reference(now, q, u, R_ClB, A_ClB, ekf, kin, classical)
            a_in = sv.AdaptiveInputs(q[:3], v[:3], c_out.qr_dot, c_out.qr_ddot, c_out.S_q,
                                     mode)
        a_out = sv.adaptive_evaluate(e.adaptive, adaptive, a_in, now)
        w_out = sv.wrist_evaluate(e.wrist, wrist, q, v)
        tau_constraint = constraint_status = None
        if e.constraints is not None:
            tau_constraint, constraint_status = e.constraints(q, v)
        for m in MARKERS:
            encoders = None
            if e.estimators[m].use_encoders:
                encoders = es.checked_encoders(kin[:3], kin[3:6], A_ClB)
            es.step(e.estimators[m], ekf[m], self._pixels[m].Eval(context), encoders, now)
        ss.step(e.supervisor, sup, statuses[0], statuses[1], orientation_status, torque_status,
                now)
        x_ref[:] = rs.advance(e.reference, r)
        sv.adaptive_update(e.adaptive, adaptive, a_in, a_out, now)
        if e.classical is not None:
            cs.update(e.classical, classical, c_out, now)
        sv.wrist_update(e.wrist, wrist, w_out)
        sv.torque_update(e.torque_limit, torque, a_out.tau, w_out.tau, tau_constraint)
        if e.constraints is not None and constraint_status[fs.STATUS["ok"]] == 0.0:
            new[self._bad] += 1.0
        self._write_diagnostics(new, u, r, q, v, constraint_status)
