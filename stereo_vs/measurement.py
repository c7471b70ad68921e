"""Layout of the stereo pixel measurement vector shared by every camera source.

Each marker (``target``, ``end_effector``) has one vector port ``{marker}_stereo_pixels`` of
size :data:`SIZE`::

    [u_left, v_left, valid_left, capture_time_left,
     u_right, v_right, valid_right, capture_time_right]

Pixels [px], valid in {0, 1}, capture time [s]. Invalid entries carry zero pixels, never NaN.
"""

from __future__ import annotations

import numpy as np

MARKERS = ("target", "end_effector")
CAMERAS = ("left", "right")
PER_CAMERA = 4
SIZE = PER_CAMERA * len(CAMERAS)

# Offsets inside one camera's block.
U, V, VALID, CAPTURE_TIME = range(PER_CAMERA)


def port_name(marker: str) -> str:
    """The port that carries ``marker``'s stereo measurement."""
    if marker not in MARKERS:
        raise ValueError(f"unknown marker {marker!r}; expected one of {MARKERS}")
    return f"{marker}_stereo_pixels"


def pack(pixels_left, valid_left, time_left, pixels_right, valid_right, time_right) -> np.ndarray:
    """Builds one measurement vector; invalid or non-finite pixels are zeroed and flagged."""
    out = np.zeros(SIZE)
    for k, (px, ok, t) in enumerate(
        ((pixels_left, valid_left, time_left), (pixels_right, valid_right, time_right))
    ):
        px = np.asarray(px, dtype=float).reshape(2)
        ok = bool(ok) and bool(np.all(np.isfinite(px)))
        base = k * PER_CAMERA
        if ok:
            out[base + U : base + V + 1] = px
        out[base + VALID] = 1.0 if ok else 0.0
        out[base + CAPTURE_TIME] = float(t)
    return out


def unpack(vector) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Returns (pixels (2, 2) rows left/right, valid (2,) bool, capture_time (2,))."""
    v = np.asarray(vector, dtype=float).reshape(len(CAMERAS), PER_CAMERA)
    valid = (v[:, VALID] > 0.5) & np.all(np.isfinite(v[:, U : V + 1]), axis=1)
    return v[:, U : V + 1].copy(), valid, v[:, CAPTURE_TIME].copy()
