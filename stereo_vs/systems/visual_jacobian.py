"""The visual Jacobian as a system (paper Section II-D, eqs. 9-13).

Paper symbols -> ports: ``R_Cl^b`` -> ``R_ClB``; ``J(q)`` -> ``Jq_BE`` (translational
Jacobian of the end-effector point E in the base B for the servoed joints);
``J_img = J_alpha R_V^Cl R_Cl^b`` (eq. 12) -> ``J_img``; ``J_s = J_img J(q)`` (eq. 13) ->
``J_s``. Matrices travel row-major (``numpy.reshape`` order).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from stereo_vs.vision import virtual_camera as vc


class VisualJacobian(LeafSystem):
    """Evaluates J_img, J_s and d/dt J_s at the measured X_V.

    .. pydrake_system::

        name: VisualJacobian
        input_ports:
        - X_V
        - Xdot_V
        - R_ClB
        - Jq_BE
        - Jqdot_BE
        output_ports:
        - J_img
        - J_s
        - Jdot_s

    Inputs: ``X_V`` (3) [m], ``Xdot_V`` (3) [m/s]; ``R_ClB`` (9, row-major) the estimate of
    the base-to-left-camera rotation; ``Jq_BE`` (3 n, row-major) [m/rad] and ``Jqdot_BE``
    (3 n) [m/(rad s)], the end-effector point's translational Jacobian for the n servoed
    joints and its time derivative. Outputs (row-major): ``J_img`` (9) [px/m], ``J_s`` (3 n)
    [px/rad], ``Jdot_s`` (3 n) [px/(rad s)]
    ``= diag(fb) [Jdot_v(X_V, Xdot_V) R_VCl R_ClB Jq + J_v R_VCl R_ClB Jqdot]``.

    ``R_ClB`` is a piecewise-constant estimate, so its rate is taken as zero in ``Jdot_s``;
    at the instant the estimator updates it, ``J_s`` jumps and ``Jdot_s`` does not see it.
    Stateless, direct feedthrough; each output declares only the inputs it reads.
    """

    def __init__(self, camera: vc.VirtualCamera, n_joints: int = 3):
        super().__init__()
        if int(n_joints) != n_joints or n_joints < 1:
            raise ValueError(f"n_joints must be a positive integer, got {n_joints}")
        self._camera = camera
        self._n = int(n_joints)
        self._X_V = self.DeclareVectorInputPort("X_V", 3)
        self._Xdot_V = self.DeclareVectorInputPort("Xdot_V", 3)
        self._R_ClB = self.DeclareVectorInputPort("R_ClB", 9)
        self._Jq = self.DeclareVectorInputPort("Jq_BE", 3 * self._n)
        self._Jqdot = self.DeclareVectorInputPort("Jqdot_BE", 3 * self._n)
        x, xdot, r, jq, jqdot = (
            self.input_port_ticket(port.get_index())
            for port in (self._X_V, self._Xdot_V, self._R_ClB, self._Jq, self._Jqdot)
        )
        self.DeclareVectorOutputPort("J_img", 9, self._calc_J_img, prerequisites_of_calc={x, r})
        self.DeclareVectorOutputPort(
            "J_s", 3 * self._n, self._calc_J_s, prerequisites_of_calc={x, r, jq}
        )
        self.DeclareVectorOutputPort(
            "Jdot_s", 3 * self._n, self._calc_Jdot_s, prerequisites_of_calc={x, xdot, r, jq, jqdot}
        )

    def _R_ClB_value(self, context) -> np.ndarray:
        return self._R_ClB.Eval(context).reshape(3, 3)

    def _J(self, port, context) -> np.ndarray:
        return port.Eval(context).reshape(3, self._n)

    def _calc_J_img(self, context, output):
        J_img = vc.J_img(self._camera, self._X_V.Eval(context), self._R_ClB_value(context))
        output.SetFromVector(J_img.reshape(9))  # eq. 12

    def _calc_J_s(self, context, output):
        J_s = vc.J_s(
            self._camera,
            self._X_V.Eval(context),
            self._R_ClB_value(context),
            self._J(self._Jq, context),
        )
        output.SetFromVector(J_s.reshape(3 * self._n))  # eq. 13

    def _calc_Jdot_s(self, context, output):
        Jdot_s = vc.visual_jacobian_rate(
            self._camera,
            self._X_V.Eval(context),
            self._Xdot_V.Eval(context),
            self._R_ClB_value(context),
            self._J(self._Jq, context),
            self._J(self._Jqdot, context),
        )
        output.SetFromVector(Jdot_s.reshape(3 * self._n))
