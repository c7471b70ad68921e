"""The visual Jacobian as a system (paper Section II-D, eqs. 9-13).

Paper symbols -> ports: ``R_Cl^b`` -> ``R_ClB``; ``J(q)`` -> ``Jq_BP`` (translational
Jacobian of the end-effector point E in the base B for the servoed joints);
``J_img = J_alpha R_V^Cl R_Cl^b`` (eq. 12) -> ``J_img``; ``J_s = J_img J(q)`` (eq. 13) ->
``J_s``. Matrices travel row-major (``numpy.reshape`` order).
"""

from __future__ import annotations

import functools

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from stereo_vs.vision import virtual_camera as vc


class VisualJacobian(LeafSystem):
    """Evaluates J_img, J_s and d/dt J_s at the measured X_V.

    .. pydrake_system::

        name: VisualJacobian
        input_ports:
        - X_V
        - Xdot_V
        - R_ClB
        - Jq_BP
        - Jqdot_BP
        output_ports:
        - J_img
        - J_s
        - Jdot_s

    Inputs: ``X_V`` (3) [m], ``Xdot_V`` (3) [m/s]; ``R_ClB`` (9, row-major) the estimate of
    the base-to-left-camera rotation; ``Jq_BP`` (3 n, row-major) [m/rad] and ``Jqdot_BP``
    (3 n) [m/(rad s)], the end-effector point's translational Jacobian for the n servoed
    joints and its time derivative. Outputs (row-major): ``J_img`` (9) [px/m], ``J_s`` (3 n)
    [px/rad], ``Jdot_s`` (3 n) [px/(rad s)]
    ``= diag(fb) [Jdot_v(X_V, Xdot_V) R_VCl R_ClB Jq + J_v R_VCl R_ClB Jqdot]``.

    ``R_ClB`` is a piecewise-constant estimate, so its rate is taken as zero in ``Jdot_s``;
    at the instant the estimator updates it, ``J_s`` jumps and ``Jdot_s`` does not see it.
    Stateless, direct feedthrough: the three outputs come from one cached evaluation per
    change of the inputs; ``R_ClB`` is checked to be a rotation once per change (ValueError).
    With ``affine`` the ``R_ClB`` input carries the affine fit's map A_ClB instead (the
    orientation estimator's ``A_ClB`` output), checked to be a camera's map.
    """

    def __init__(self, camera: vc.VirtualCamera, n_joints: int = 3, affine: bool = False):
        super().__init__()
        if int(n_joints) != n_joints or n_joints < 1:
            raise ValueError(f"n_joints must be a positive integer, got {n_joints}")
        self._camera = camera
        self._n = int(n_joints)
        self._affine = bool(affine)
        self._X_V = self.DeclareVectorInputPort("X_V", 3)
        self._Xdot_V = self.DeclareVectorInputPort("Xdot_V", 3)
        self._R_ClB = self.DeclareVectorInputPort("R_ClB", 9)
        self._Jq = self.DeclareVectorInputPort("Jq_BP", 3 * self._n)
        self._Jqdot = self.DeclareVectorInputPort("Jqdot_BP", 3 * self._n)
        r = {self.input_port_ticket(self._R_ClB.get_index())}
        # R_VB = R_VCl R_ClB, checked to be a rotation once per change of the R_ClB input
        # (a 30 ms estimate), not on every 1 ms evaluation of the Jacobians.
        self._R_VB = self.DeclareCacheEntry(
            "R_VB", ValueProducer(allocate=AbstractValue.Make(np.eye(3)).Clone,
                                  calc=self._calc_R_VB),
            prerequisites_of_calc=r,
        )
        # The three outputs share J_alpha and R_VB: one evaluation per change of the inputs
        # (X_V, Xdot_V, Jq and Jqdot all change every tick in the controller).
        size = 3 * self._n
        self._jacobians = self.DeclareCacheEntry(
            "[J_img, J_s, Jdot_s]",
            ValueProducer(allocate=AbstractValue.Make(np.zeros(9 + 2 * size)).Clone,
                          calc=self._calc_jacobians),
            prerequisites_of_calc={self.all_input_ports_ticket(), self._R_VB.ticket()},
        )
        for name, start, length in (("J_img", 0, 9), ("J_s", 9, size), ("Jdot_s", 9 + size, size)):
            self.DeclareVectorOutputPort(
                name, length, functools.partial(self._calc_slice, slice(start, start + length)),
                prerequisites_of_calc={self._jacobians.ticket()},
            )

    def _calc_R_VB(self, context, value):
        value.set_value(vc.rotation_VB(self._camera, self._R_ClB.Eval(context).reshape(3, 3),
                                       self._affine))

    def _calc_jacobians(self, context, value):
        J_img, J_s, Jdot_s = vc.visual_jacobians(
            self._camera,
            self._X_V.Eval(context),
            self._Xdot_V.Eval(context),
            self._R_VB.Eval(context),
            self._Jq.Eval(context).reshape(3, self._n),
            self._Jqdot.Eval(context).reshape(3, self._n),
        )  # eqs. 12, 13 and d/dt eq. 13
        value.set_value(np.concatenate([J_img.reshape(9), J_s.reshape(-1), Jdot_s.reshape(-1)]))

    def _calc_slice(self, entries, context, output):
        output.SetFromVector(self._jacobians.Eval(context)[entries])
