"""The person's hand over the end-effector marker: a scheduled occlusion for the pinhole cameras."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from stereo_vs import trajectories


class MarkerOcclusion(LeafSystem):
    """Passes a marker's world position through, or NaN while it is hidden.

    .. pydrake_system::

        name: MarkerOcclusion
        input_ports:
        - p_W
        output_ports:
        - p_W_visible

    ``p_W`` [m]; ``p_W_visible`` is the same point, or NaN for ``start <= t < end`` of any
    interval in ``intervals`` [s]. The pinhole cameras turn a NaN point into an invalid
    measurement in both images, as for the hidden target (``TargetMotion``). Stateless.
    """

    def __init__(self, intervals):
        super().__init__()
        self._intervals = [tuple(float(x) for x in interval) for interval in intervals]
        self._p_W = self.DeclareVectorInputPort("p_W", 3)
        self.DeclareVectorOutputPort("p_W_visible", 3, self._calc_visible,
                                     prerequisites_of_calc={self.time_ticket(),
                                                            self._p_W.ticket()})

    def _calc_visible(self, context, output: BasicVector):
        if trajectories.hidden(context.get_time(), self._intervals):
            output.SetFromVector(np.full(3, np.nan))
        else:
            output.SetFromVector(self._p_W.Eval(context))
