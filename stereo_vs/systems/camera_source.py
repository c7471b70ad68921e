"""The timing every simulated camera source shares: exposures, latency, published state."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from stereo_vs import measurement


class StereoCameraSource(LeafSystem):
    """Base of a simulated camera source: the published measurements and their timing.

    Declares, per marker, the discrete state and the state output port
    ``{marker}_stereo_pixels`` (:mod:`stereo_vs.measurement` layout). A subclass declares its
    inputs and extra state, then calls :meth:`_declare_exposure_events`, and implements
    :meth:`_expose`. Timing as in the pinhole cameras: an exposure every ``period_s`` at
    ``t = k period_s``; with ``latency_s == 0`` it is published at once, with
    ``0 < latency_s < period_s`` it waits in a pending state and a second periodic event at
    offset ``latency_s`` publishes it (the vectors keep the exposure time).
    Subclasses: :class:`stereo_vs.systems.stereo_cameras.PinholeStereoCameras` (projection of
    the true points) and :class:`stereo_vs.systems.rendered_cameras.ColorBlobTracker` (rendered
    images + OpenCV), so every camera source times its measurements the same way.
    """

    def __init__(self, markers, period_s: float, latency_s: float):
        super().__init__()
        if not period_s > 0.0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        if not 0.0 <= latency_s < period_s:
            raise ValueError(
                f"latency_s must satisfy 0 <= latency_s < period_s = {period_s}, got {latency_s}"
            )
        self._markers = tuple(markers)
        for m in self._markers:
            measurement.port_name(m)  # Raises on an unknown marker.
        if len(set(self._markers)) != len(self._markers):
            raise ValueError(f"markers must be unique, got {self._markers}")
        self._period_s = float(period_s)
        self._latency_s = float(latency_s)
        self._published = [self.DeclareDiscreteState(measurement.SIZE) for _ in self._markers]
        for m, group in zip(self._markers, self._published, strict=True):
            self.DeclareStateOutputPort(measurement.port_name(m), group)
        self._pending = None

    def _declare_exposure_events(self) -> None:
        if self._latency_s > 0.0:
            self._pending = self.DeclareDiscreteState(measurement.SIZE * len(self._markers))
            self.DeclarePeriodicDiscreteUpdateEvent(
                period_sec=self._period_s, offset_sec=0.0, update=self._expose_to_pending
            )
            self.DeclarePeriodicDiscreteUpdateEvent(
                period_sec=self._period_s, offset_sec=self._latency_s, update=self._publish
            )
        else:
            self.DeclarePeriodicDiscreteUpdateEvent(
                period_sec=self._period_s, offset_sec=0.0, update=self._expose_to_published
            )

    @property
    def period_s(self) -> float:
        return self._period_s

    @property
    def latency_s(self) -> float:
        return self._latency_s

    @property
    def markers(self) -> tuple[str, ...]:
        return self._markers

    def _expose(self, context, discrete_state) -> list[np.ndarray]:
        """One exposure: a measurement vector per marker (may write the subclass's state)."""
        raise NotImplementedError

    def _expose_to_published(self, context, discrete_state):
        for group, value in zip(self._published, self._expose(context, discrete_state),
                                strict=True):
            discrete_state.get_mutable_vector(group).SetFromVector(value)

    def _expose_to_pending(self, context, discrete_state):
        discrete_state.get_mutable_vector(self._pending).SetFromVector(
            np.concatenate(self._expose(context, discrete_state))
        )

    def _publish(self, context, discrete_state):
        pending = context.get_discrete_state(self._pending).get_value()
        for i, group in enumerate(self._published):
            discrete_state.get_mutable_vector(group).SetFromVector(
                pending[i * measurement.SIZE : (i + 1) * measurement.SIZE]
            )
