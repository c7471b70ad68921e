"""The desired point: the target plus a standoff fixed in the robot base frame.

The paper's end-effector "follows the object in the human hand"; it cannot sit inside it. The
standoff ``offset_B`` [m] is expressed in the base frame B (e.g. 0.1 m above the target) and
mapped into the left camera with the controller's current estimate R_ClB hat:
``p_Cl_desired = p_Cl_target + R_ClB_hat offset_B``. The offset is constant in B and R_ClB hat
is piecewise constant, so the target's velocity and acceleration pass through unchanged.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem


def offset_point(p_Cl_target, R_ClB, offset_B) -> np.ndarray:
    """p_Cl_target + R_ClB offset_B [m]."""
    return np.asarray(p_Cl_target, float) + np.asarray(R_ClB, float).reshape(3, 3) @ offset_B


class TargetOffset(LeafSystem):
    """Shifts the target's estimate by a standoff fixed in B.

    .. pydrake_system::

        name: TargetOffset
        input_ports:
        - p_Cl
        - R_ClB
        output_ports:
        - p_Cl_desired

    Inputs: ``p_Cl`` (3) [m], the target's estimate in Cl; ``R_ClB`` (9, row-major), the
    orientation estimate. Output: ``p_Cl_desired`` (3) [m]. Stateless.
    """

    def __init__(self, offset_B):
        super().__init__()
        self._offset_B = np.asarray(offset_B, float).reshape(3)
        if not np.all(np.isfinite(self._offset_B)):
            raise ValueError(f"offset_B must be finite, got {offset_B}")
        self._p = self.DeclareVectorInputPort("p_Cl", 3)
        self._R = self.DeclareVectorInputPort("R_ClB", 9)
        self.DeclareVectorOutputPort(
            "p_Cl_desired", 3, self._calc,
            prerequisites_of_calc={self._p.ticket(), self._R.ticket()},
        )

    def _calc(self, context, output):
        output.SetFromVector(offset_point(self._p.Eval(context), self._R.Eval(context),
                                          self._offset_B))
