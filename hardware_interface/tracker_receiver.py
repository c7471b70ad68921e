"""The network tracker as a Drake camera source: UDP tracker frames -> stereo pixel ports.

``TrackerReceiver`` polls its socket every ``period_s`` without blocking; the newest valid
tracker frame (``hardware_interface/PROTOCOL.md`` section 3) wins and is held (ZOH) on the
``{marker}_stereo_pixels`` ports in the layout of :mod:`stereo_vs.measurement`, exactly as
the simulated camera systems output it. Foreign, corrupt, duplicate and reordered frames are
rejected and counted on ``tracker_status``. Until the first frame both markers read
invalid (all zeros).

Capture times (``PROTOCOL.md`` section 3): with ``capture_clock="monotonic"`` (what
``deploy`` uses) the tracker stamps them on the host's shared ``CLOCK_MONOTONIC`` and the
receiver converts each one into its Simulator's clock when it polls:
``t_capture = t_poll - (monotonic_poll - monotonic_capture)`` (the frame's age on the
shared clock, never negative; :func:`hardware_interface.clock.sim_time_of_monotonic`). With
``capture_clock="simulator"`` they are passed through unchanged (a tracker that already
stamps in the controller's clock). The age of the newest frame at acceptance is reported as
``capture_age_s``.

State: the held measurements and the counters live in the Context's discrete state; the
UDP socket is the one external resource held by the object (see ``lli_robot.py``).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from hardware_interface import clock, protocol
from hardware_interface.endpoints import (
    REJECTED_FIELDS,
    Address,
    EndpointOwner,
    UdpEndpoint,
    fields_as_dict,
    normalise_address,
    screen_pending_into,
)
from stereo_vs import measurement

# Layout of the ``tracker_status`` output.
TRACKER_STATUS_FIELDS = (
    "frames_accepted",
    "frame_sequence",  # sequence of the newest accepted frame (0: none yet)
    "age_periods",  # polling periods since it was accepted (counts from the start if none)
    "capture_age_s",  # monotonic clock: newest capture's age when accepted [s] (0: simulator)
) + REJECTED_FIELDS
CAPTURE_CLOCKS = ("simulator", "monotonic")
TRACKER_STATUS = {name: i for i, name in enumerate(TRACKER_STATUS_FIELDS)}


def tracker_status_dict(vector) -> dict[str, float]:
    """The ``tracker_status`` port value as ``{field: value}``."""
    return fields_as_dict(TRACKER_STATUS_FIELDS, vector)


class TrackerReceiver(EndpointOwner, LeafSystem):
    """Stereo pixel measurements received from the network tracker.

    .. pydrake_system::

        name: TrackerReceiver
        output_ports:
        - target_stereo_pixels
        - end_effector_stereo_pixels
        - tracker_status

    Ports: ``{marker}_stereo_pixels`` (8) [px, px, 0/1, s] per camera, left then right;
    ``tracker_status`` laid out by :data:`TRACKER_STATUS_FIELDS`. State output ports (ZOH).

    Args:
        bind: local ``(host, port)`` the tracker sends to (port 0: pick one, see
            :attr:`address`).
        session_id: the only session accepted (u32).
        period_s: polling period [s].
        tracker_address: the only sender accepted, or None for any sender.
        capture_clock: ``simulator`` (pass capture times through) or ``monotonic``
            (convert from the shared monotonic clock, module docstring).
        offset_s: time of the first poll [s] (``deploy`` polls just before each controller
            tick, like ``LliRobot``'s ``split_s``).
        allow_remote: required to bind to anything but 127.0.0.0/8.
    """

    def __init__(self, bind: Address, session_id: int, period_s: float = 0.001,
                 tracker_address: Address | None = None, *, capture_clock: str = "simulator",
                 offset_s: float = 0.0, allow_remote: bool = False):
        super().__init__()
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s must be positive, got {period_s}")
        if capture_clock not in CAPTURE_CLOCKS:
            raise ValueError(f"capture_clock must be one of {CAPTURE_CLOCKS}, got "
                             f"{capture_clock!r}")
        self._monotonic = capture_clock == "monotonic"
        self._session_id = protocol.check_u32("session_id", session_id)
        self._tracker_address = (
            None if tracker_address is None else normalise_address(tracker_address)
        )
        self._markers = {}
        for marker in measurement.MARKERS:
            self._markers[marker] = self.DeclareDiscreteState(measurement.SIZE)
            self.DeclareStateOutputPort(measurement.port_name(marker), self._markers[marker])
        self._status = self.DeclareDiscreteState(len(TRACKER_STATUS_FIELDS))
        self.DeclareStateOutputPort("tracker_status", self._status)
        if not (math.isfinite(offset_s) and 0.0 <= offset_s < period_s):
            raise ValueError(f"offset_s must be in [0, period_s), got {offset_s}")
        self.DeclarePeriodicDiscreteUpdateEvent(float(period_s), float(offset_s), self._poll)
        # The external resource; opened last so that a bad argument leaves no socket behind.
        self._endpoint = UdpEndpoint(bind, allow_remote=allow_remote)

    def _poll(self, context, discrete_state):
        status = context.get_discrete_state(self._status).value().copy()
        S = TRACKER_STATUS
        screening = screen_pending_into(
            status, TRACKER_STATUS_FIELDS, self._endpoint, protocol.decode_tracker,
            session_id=self._session_id, sequence_field="frame_sequence",
            expected_sender=self._tracker_address,
        )
        frame = screening.newest
        if frame is None:
            status[S["age_periods"]] += 1
        else:
            monotonic_now, t_now = clock.now(), context.get_time()
            ages = []
            for marker, index in self._markers.items():
                vector = np.array(frame.stereo_pixels(marker))
                if self._monotonic:
                    for k in range(len(measurement.CAMERAS)):
                        i = k * measurement.PER_CAMERA + measurement.CAPTURE_TIME
                        ages.append(monotonic_now - vector[i])
                        vector[i] = clock.sim_time_of_monotonic(vector[i], t_now, monotonic_now)
                discrete_state.set_value(index, vector)
            status[S["capture_age_s"]] = max(0.0, min(ages)) if ages else 0.0
            status[S["frames_accepted"]] += screening.accepted
            status[S["frame_sequence"]] = frame.sequence
            status[S["age_periods"]] = 0
        discrete_state.set_value(self._status, status)
