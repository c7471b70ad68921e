"""Simulated pinhole stereo cameras (paper Section II-B): world points -> stereo pixels.

The cameras project with the *true* rig (intrinsics, distortion and the left-to-right
extrinsics); the controller triangulates with its own estimate (see ``triangulator.py``).
Paper symbols -> code: ``O_Cl``/``O_Cr`` -> ``Cl``/``Cr``; the rig's ``R_r^l, t_r^l`` ->
``rig.R_CrCl, rig.p_CrCl`` (``p_Cr = R_CrCl p_Cl + p_CrCl``).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform

from stereo_vs import measurement
from stereo_vs.systems.camera_source import StereoCameraSource
from stereo_vs.vision import projection


def capture_rng(seed: int, capture_index: int) -> np.random.Generator:
    """The generator of one capture: a pure function of the seed and the capture index."""
    return np.random.default_rng([int(seed), int(capture_index)])


class PinholeStereoCameras(StereoCameraSource):
    """Two pinhole cameras sampled every ``period_s`` with noise, dropouts and latency.

    .. pydrake_system::

        name: PinholeStereoCameras
        input_ports:
        - p_W_target
        - p_W_end_effector
        - X_WCl
        output_ports:
        - target_stereo_pixels
        - end_effector_stereo_pixels

    (one ``p_W_{marker}`` input and one ``{marker}_stereo_pixels`` output per marker.)

    Inputs: ``p_W_{marker}`` (3) [m], the marker in the world W; ``X_WCl`` (abstract
    ``RigidTransform``), the left camera's pose in W (camera convention: x right, y down,
    z forward). Outputs: ``{marker}_stereo_pixels`` (8), the :mod:`stereo_vs.measurement`
    layout (pixels [px], valid, capture time [s]).

    Timing: a periodic discrete update at ``t = k period_s`` captures: it projects each
    marker with the true rig, adds zero-mean Gaussian noise (std ``pixel_noise_std_px``, per
    pixel coordinate), drops each (marker, camera) image point with probability
    ``dropout_probability`` and flags points outside the field of view or behind a camera
    (as decided by ``projection.project_points``) invalid. The capture time is ``k period_s``.
    With ``latency_s == 0`` the capture is written straight to the published state; with
    ``0 < latency_s < period_s`` it goes to a pending state and a second periodic event at
    offset ``latency_s`` publishes it, so the outputs change exactly ``latency_s`` after the
    exposure and still carry the exposure time. The outputs are state output ports.

    Randomness: capture ``k`` draws from ``np.random.default_rng([seed, k])`` with ``k``
    held in the discrete state, so a run is reproducible from the seed and the Context.

    Bad input: a non-finite ``p_W`` gives valid = 0 and zero pixels for that marker.
    """

    def __init__(
        self,
        rig_true: projection.StereoRig,
        markers=measurement.MARKERS,
        period_s: float = 0.030,
        latency_s: float = 0.0,
        pixel_noise_std_px: float = 0.0,
        dropout_probability: float = 0.0,
        seed: int = 0,
    ):
        if pixel_noise_std_px < 0.0:
            raise ValueError(f"pixel_noise_std_px must be >= 0, got {pixel_noise_std_px}")
        if not 0.0 <= dropout_probability <= 1.0:
            raise ValueError(f"dropout_probability must be in [0, 1], got {dropout_probability}")
        # The published measurements (one state group per marker) and their timing.
        super().__init__(markers, period_s, latency_s)
        self._rig = rig_true
        self._noise_std_px = float(pixel_noise_std_px)
        self._dropout_probability = float(dropout_probability)
        self._seed = int(seed)

        self._p_W_ports = [self.DeclareVectorInputPort(f"p_W_{m}", 3) for m in self._markers]
        self._X_WCl_port = self.DeclareAbstractInputPort(
            "X_WCl", AbstractValue.Make(RigidTransform())
        )
        # The capture counter (the RNG's stream index), then the exposure events.
        self._capture_index = self.DeclareDiscreteState(1)
        self._declare_exposure_events()

    def _capture(self, context) -> list[np.ndarray]:
        """One exposure of every marker: a list of measurement vectors."""
        t = context.get_time()
        k = int(context.get_discrete_state(self._capture_index).GetAtIndex(0))
        rng = capture_rng(self._seed, k)
        X_ClW = self._X_WCl_port.Eval(context).inverse()
        R_ClW = X_ClW.rotation().matrix()
        p_ClW = X_ClW.translation()
        # Every draw is made whatever the validity, so the stream of one marker does not
        # depend on whether another one was visible.
        noise = rng.standard_normal((len(self._markers), 2, 2)) * self._noise_std_px
        kept = rng.random((len(self._markers), 2)) >= self._dropout_probability
        out = []
        for i, port in enumerate(self._p_W_ports):
            p_W = np.asarray(port.Eval(context), dtype=float).reshape(1, 3)
            pixels = np.zeros((2, 2))
            valid = np.zeros(2, dtype=bool)
            if np.all(np.isfinite(p_W)):
                p_Cl = projection.transform_points(R_ClW, p_ClW, p_W)
                p_Cr = projection.transform_points(self._rig.R_CrCl, self._rig.p_CrCl, p_Cl)
                for j, (intrinsics, p_C) in enumerate(
                    ((self._rig.left, p_Cl[0]), (self._rig.right, p_Cr[0]))
                ):
                    px, ok = projection.project_points(intrinsics, p_C)  # one point: floats
                    valid[j] = bool(ok) and kept[i, j]
                    if valid[j]:
                        pixels[j] = px + noise[i, j]
            out.append(measurement.pack(pixels[0], valid[0], t, pixels[1], valid[1], t))
        return out

    def _expose(self, context, discrete_state) -> list[np.ndarray]:
        """One capture of every marker; advances the capture counter."""
        out = self._capture(context)
        k = context.get_discrete_state(self._capture_index).GetAtIndex(0)
        discrete_state.get_mutable_vector(self._capture_index).SetAtIndex(0, k + 1.0)
        return out
