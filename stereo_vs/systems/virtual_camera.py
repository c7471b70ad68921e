"""The virtual composite camera as a system (paper Section II-C/D, eqs. 2-10).

Paper symbols -> ports: ``X_Cl`` -> ``p_Cl``; ``X_V = R_V^Cl X_Cl`` (eq. 2) -> ``X_V``;
the 3D visual position ``X_s = [x_v1, x_v2, y_v2]`` (eq. 8) -> ``X_s``; the optical flow
``Xdot_s = J_alpha Xdot_V`` (eq. 9) -> ``Xdot_s``.
"""

from __future__ import annotations

import functools

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from stereo_vs.vision import virtual_camera as vc

OUTPUTS = ("X_V", "Xdot_V", "X_s", "Xdot_s", "Xddot_s")


class VirtualCompositeCamera(LeafSystem):
    """Maps a point (and its rates) in the left camera frame to the 3D visual space.

    .. pydrake_system::

        name: VirtualCompositeCamera
        input_ports:
        - p_Cl
        - v_Cl
        - a_Cl
        output_ports:
        - X_V
        - Xdot_V
        - X_s
        - Xdot_s
        - Xddot_s

    Inputs: ``p_Cl`` (3) [m], ``v_Cl`` (3) [m/s], ``a_Cl`` (3) [m/s^2]: position, velocity
    and acceleration of the point measured in Cl (the EKF's estimate; fix the rates to zero
    where unknown). Outputs: ``X_V`` (3) [m] and ``Xdot_V`` (3) [m/s] (eq. 2, ``R_VCl``
    fixed), ``X_s`` (3) [px] (eq. 8), ``Xdot_s`` (3) [px/s] ``= J_alpha Xdot_V`` (eq. 9),
    ``Xddot_s`` (3) [px/s^2] ``= diag(fb) (J_v Xddot_V + Jdot_v(X_V, Xdot_V) Xdot_V)``.

    Stateless, direct feedthrough: one cached evaluation per change of any input feeds all
    five outputs (an unchanged input between ticks costs nothing). The
    camera's safety against the workspace is the caller's to check
    (``virtual_camera.require_safe_design``); at a depth singularity the math raises.
    """

    def __init__(self, camera: vc.VirtualCamera):
        super().__init__()
        self._camera = camera
        self._R_VCl = np.asarray(camera.R_VCl, dtype=float).reshape(3, 3)
        self._p_Cl = self.DeclareVectorInputPort("p_Cl", 3)
        self._v_Cl = self.DeclareVectorInputPort("v_Cl", 3)
        self._a_Cl = self.DeclareVectorInputPort("a_Cl", 3)
        # All five outputs come from one evaluation per change of the inputs (in the
        # controller all three change every 1 ms tick, so finer prerequisites buy nothing).
        self._visual = self.DeclareCacheEntry(
            "[X_V, Xdot_V, X_s, Xdot_s, Xddot_s]",
            ValueProducer(
                allocate=AbstractValue.Make(np.zeros(3 * len(OUTPUTS))).Clone,
                calc=self._calc_visual,
            ),
            prerequisites_of_calc={
                self.input_port_ticket(port.get_index())
                for port in (self._p_Cl, self._v_Cl, self._a_Cl)
            },
        )
        for k, name in enumerate(OUTPUTS):
            self.DeclareVectorOutputPort(
                name,
                3,
                functools.partial(self._calc_output, 3 * k),
                prerequisites_of_calc={self._visual.ticket()},
            )

    def _calc_visual(self, context, value):
        X_V = vc.reorient(self._R_VCl, self._p_Cl.Eval(context))  # eq. 2
        Xdot_V = vc.reorient(self._R_VCl, self._v_Cl.Eval(context))  # d/dt eq. 2
        Xddot_V = vc.reorient(self._R_VCl, self._a_Cl.Eval(context))
        X_s, Xdot_s, Xddot_s = vc.visual_motion(self._camera, X_V, Xdot_V, Xddot_V)  # eqs. 8-9
        value.set_value(np.concatenate([X_V, Xdot_V, X_s, Xdot_s, Xddot_s]))

    def _calc_output(self, start, context, output):
        output.SetFromVector(self._visual.Eval(context)[start : start + 3])
