"""Colour-blob marker detection (OpenCV + NumPy): one image -> one marker pixel.

The rendered cameras (``stereo_vs/systems/rendered_cameras.py``) and the hardware tracker
process (``hardware_interface/stereo_tracker.py``) both find the green target cube and the
red end-effector sphere with :func:`detect_blob`: an HSV threshold inside a window around the
predicted position (the whole frame when there is no prediction or the window search fails),
the largest 8-connected component, gates on its area and shape, and its sub-pixel centroid.

Pixel convention. Pixels are returned in the convention of
:func:`stereo_vs.vision.projection.project_points` and of Drake's ``CameraInfo`` /
``RgbdSensor``: ``(u, v)`` is a continuous coordinate with the origin at the top-left *corner*
of the image, so the centre of the pixel in column ``i``, row ``j`` is ``(i + 0.5, j + 0.5)``.
(Checked on RenderEngineVtk: a sphere centred on the optical axis with ``cx = 320`` renders
as a disc whose mean column index is 319.5.) OpenCV's moments and its drawing functions put
pixel centres at integers; :data:`PIXEL_CENTRE_PX` is the 0.5 px added to convert. A camera
calibrated with OpenCV reports ``cx, cy`` in OpenCV's convention: add 0.5 px to them before
comparing with these pixels (the uncalibrated controller does not need it).

Hue is circular: a range with ``hsv_low[0] > hsv_high[0]`` wraps through 0 (e.g. red as
H in [170, 179] or [0, 10]). OpenCV ranges: H 0-179, S and V 0-255.
"""

from __future__ import annotations

import dataclasses
import enum
import math

import cv2
import numpy as np

PIXEL_CENTRE_PX = 0.5  # [px] OpenCV pixel index -> project_points / Drake coordinate
HUE_MAX = 179  # OpenCV's 8-bit hue range is [0, 179]
CHANNEL_ORDERS = ("RGB", "RGBA", "BGR")
# An edge pixel blends the marker with its background, which pulls its hue towards the
# background's; edge pixels within this hue margin of the range [OpenCV hue units] count.
EDGE_HUE_MARGIN = 8
_TO_HSV = {"RGB": cv2.COLOR_RGB2HSV, "BGR": cv2.COLOR_BGR2HSV}


class Reason(enum.IntEnum):
    """Outcome of one detection (the value is what the status ports carry)."""

    OK = 0
    NOT_FOUND = 1  # no pixel inside the colour range
    TOO_SMALL = 2  # largest blob below min_area_px (e.g. mostly occluded)
    TOO_LARGE = 3  # largest blob above max_area_px (e.g. the colour fills the view)
    BAD_SHAPE = 4  # blob area / bounding-box area below min_fill_ratio (thin, ragged)
    CLIPPED = 5  # blob touches the image border: its centroid would be biased inwards


LOST_REASONS = (Reason.NOT_FOUND, Reason.TOO_SMALL)  # what an occlusion looks like


@dataclasses.dataclass(frozen=True)
class Detection:
    """One marker in one image.

    Args:
        pixel: (2,) centroid ``(u, v)`` [px] (module convention); zeros unless ``valid``.
        valid: True iff ``reason`` is OK.
        area_px: area of the largest blob [px^2] (0 when none), whatever the outcome.
        reason: :class:`Reason`.
        in_window: True when the answer comes from the prediction window (not the full frame).
    """

    pixel: np.ndarray
    valid: bool
    area_px: float
    reason: Reason
    in_window: bool = False

    @property
    def lost(self) -> bool:
        """True when the marker is not seen at all or only a sliver of it (occluded)."""
        return self.reason in LOST_REASONS


@dataclasses.dataclass(frozen=True)
class HsvRange:
    """A validated HSV box; ``low[0] > high[0]`` means the hue range wraps through 0."""

    low: np.ndarray
    high: np.ndarray

    @property
    def wraps(self) -> bool:
        return bool(self.low[0] > self.high[0])


def hsv_range(hsv_low, hsv_high) -> HsvRange:
    """Validates OpenCV HSV thresholds (H 0-179, S and V 0-255, S and V low <= high)."""
    bounds = []
    for name, values in (("hsv_low", hsv_low), ("hsv_high", hsv_high)):
        a = np.asarray(values, dtype=float)
        if a.shape != (3,) or not np.all(np.isfinite(a)) or np.any(a != np.round(a)):
            raise ValueError(f"{name} must be three integers, got {values!r}")
        if not (0 <= a[0] <= HUE_MAX and 0 <= a[1] <= 255 and 0 <= a[2] <= 255):
            raise ValueError(f"{name} out of range (H 0-{HUE_MAX}, S, V 0-255): {values!r}")
        bounds.append(a.astype(np.uint8))
    low, high = bounds
    if np.any(low[1:] > high[1:]):
        raise ValueError(f"S and V need hsv_low <= hsv_high, got {hsv_low!r}, {hsv_high!r}")
    return HsvRange(low, high)


def _check_image(image, channels: str) -> np.ndarray:
    if channels not in CHANNEL_ORDERS:
        raise ValueError(f"channels must be one of {CHANNEL_ORDERS}, got {channels!r}")
    image = np.asarray(image)
    depth = 4 if channels == "RGBA" else 3
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != depth:
        raise ValueError(
            f"image must be an (H, W, {depth}) uint8 {channels} array, got "
            f"{image.shape} {image.dtype}"
        )
    if image.shape[0] < 1 or image.shape[1] < 1:
        raise ValueError(f"image is empty: {image.shape}")
    return image


def to_hsv(image, channels: str = "RGB") -> np.ndarray:
    """The (H, W, 3) uint8 HSV image (OpenCV ranges) of an image or image window."""
    if channels == "RGBA":
        image = cv2.cvtColor(image, cv2.COLOR_RGBA2RGB)
        channels = "RGB"
    return cv2.cvtColor(np.ascontiguousarray(image), _TO_HSV[channels])


def colour_mask(hsv: np.ndarray, colour: HsvRange) -> np.ndarray:
    """uint8 mask (255 inside the HSV box) of an HSV image."""
    if not colour.wraps:
        return cv2.inRange(hsv, colour.low, colour.high)
    top = np.array([HUE_MAX, colour.high[1], colour.high[2]], dtype=np.uint8)
    bottom = np.array([0, colour.low[1], colour.low[2]], dtype=np.uint8)
    return cv2.inRange(hsv, colour.low, top) | cv2.inRange(hsv, bottom, colour.high)


def _hue_near_range(hue: np.ndarray, colour: HsvRange, margin: int) -> np.ndarray:
    """Pixels whose hue is within ``margin`` of the (circular) hue range."""
    period = HUE_MAX + 1
    low, high = int(colour.low[0]), int(colour.high[0])
    width = (high - low) % period  # the range's length, wrapping or not
    return (hue.astype(np.int16) - (low - margin)) % period <= width + 2 * margin


_KERNEL_3X3 = np.ones((3, 3), np.uint8)


def coverage_weighted_centroid(hsv: np.ndarray, blob: np.ndarray, colour: HsvRange):
    """Sub-pixel centroid (pixel indices) of one blob from moments weighted by coverage.

    A thresholded mask puts each anti-aliased edge pixel fully in or out, which moves the
    centroid by up to ~0.2 px on small blobs. Here the weights are: 1 inside the blob's
    erosion (fully covered), and on the blob's edge and the one-pixel ring around it (pixels
    whose hue is within :data:`EDGE_HUE_MARGIN` of the marker's range), the pixel's chroma
    ``S V / 255`` over the interior's median chroma, clipped to [0, 1]. On an achromatic
    background the chroma of a blend is linear in the covered fraction, so the weight is that
    fraction. ``hsv`` and ``blob`` (bool) cover the same region, which must include a
    one-pixel margin around the blob.
    """
    blob_u8 = blob.astype(np.uint8)
    interior = cv2.erode(blob_u8, _KERNEL_3X3, borderType=cv2.BORDER_CONSTANT,
                         borderValue=0).astype(bool)
    zone = cv2.dilate(blob_u8, _KERNEL_3X3).astype(bool) & ~interior
    zone &= blob | _hue_near_range(hsv[:, :, 0], colour, EDGE_HUE_MARGIN)
    chroma = hsv[:, :, 1].astype(float) * hsv[:, :, 2] * (1.0 / 255.0)
    reference = np.median(chroma[interior]) if interior.any() else np.max(chroma[blob])
    weights = interior.astype(float)
    if reference > 0.0:
        weights[zone] = np.clip(chroma[zone] / reference, 0.0, 1.0)
    else:
        weights[zone & blob] = 1.0
    rows, cols = np.indices(blob.shape)
    total = weights.sum()  # > 0: the blob is non-empty and its pixels have chroma > 0
    return np.array([(weights * cols).sum() / total, (weights * rows).sum() / total])


@dataclasses.dataclass(frozen=True)
class BlobGates:
    """Area [px^2] and fill-ratio (area / bounding-box area) limits of an accepted blob."""

    min_area_px: float
    max_area_px: float
    min_fill_ratio: float

    def __post_init__(self):
        if not 0 < self.min_area_px <= self.max_area_px:
            raise ValueError(
                f"need 0 < min_area_px <= max_area_px, got {self.min_area_px}, "
                f"{self.max_area_px}"
            )
        if not 0.0 <= self.min_fill_ratio <= 1.0:
            raise ValueError(f"min_fill_ratio must be in [0, 1], got {self.min_fill_ratio}")


def _largest_blob(hsv: np.ndarray, colour: HsvRange, gates: BlobGates,
                  image_edges: tuple[bool, ...]):
    """(reason, area, centroid in region indices, touches a window-only edge) in a region.

    ``image_edges`` says, for the region's (left, top, right, bottom) edges, whether they are
    image borders (a blob there is CLIPPED) or window borders (the caller retries full frame).
    """
    mask = colour_mask(hsv, colour)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if count <= 1:
        return Reason.NOT_FOUND, 0.0, None, False
    k = int(np.argmax(stats[1:, cv2.CC_STAT_AREA])) + 1
    area = float(stats[k, cv2.CC_STAT_AREA])
    if area < gates.min_area_px:
        return Reason.TOO_SMALL, area, None, False
    if area > gates.max_area_px:
        return Reason.TOO_LARGE, area, None, False
    x, y, w, h = (int(stats[k, i]) for i in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP,
                                             cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT))
    touches = (x == 0, y == 0, x + w == mask.shape[1], y + h == mask.shape[0])
    if any(t and edge for t, edge in zip(touches, image_edges, strict=True)):
        return Reason.CLIPPED, area, None, False
    window_edge = any(t and not edge for t, edge in zip(touches, image_edges, strict=True))
    if area / float(w * h) < gates.min_fill_ratio:
        return Reason.BAD_SHAPE, area, None, window_edge
    # The blob's bounding box with a one-pixel margin (it does not touch the region's edges).
    x0, y0, x1, y1 = max(0, x - 1), max(0, y - 1), x + w + 1, y + h + 1
    centroid = coverage_weighted_centroid(hsv[y0:y1, x0:x1], labels[y0:y1, x0:x1] == k, colour)
    return Reason.OK, area, centroid + [x0, y0], window_edge


def _window(predicted_px, window_px: int, shape) -> tuple[int, int, int, int] | None:
    """Index bounds (x0, y0, x1, y1) of the window around a prediction, or None."""
    if predicted_px is None or window_px <= 0:
        return None
    p = np.asarray(predicted_px, dtype=float).reshape(-1)
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        return None  # no usable prediction: search the full frame
    height, width = shape[:2]
    half = window_px // 2
    cu, cv_ = (int(math.floor(c - PIXEL_CENTRE_PX + 0.5)) for c in p)  # nearest pixel index
    x0, y0 = max(0, cu - half), max(0, cv_ - half)
    x1, y1 = min(width, cu - half + window_px), min(height, cv_ - half + window_px)
    if x1 - x0 < 2 or y1 - y0 < 2 or (x1 - x0 >= width and y1 - y0 >= height):
        return None  # the window is off the image, or it is the whole image
    return x0, y0, x1, y1


def detect_blob(
    image,
    hsv_low,
    hsv_high,
    predicted_px=None,
    window_px: int = 80,
    min_area_px: float = 6,
    max_area_px: float = 20000,
    min_fill_ratio: float = 0.4,
    channels: str = "RGB",
) -> Detection:
    """Finds the marker of one colour in one image.

    Args:
        image: (H, W, 3) uint8 RGB (or BGR / (H, W, 4) RGBA with ``channels``).
        hsv_low, hsv_high: the colour's HSV box (OpenCV ranges; hue may wrap, see module doc).
        predicted_px: where the marker is expected ``(u, v)`` [px], or None. A non-finite or
            off-image prediction is ignored (full-frame search).
        window_px: side of the square search window around the prediction [px]; 0 = always
            full frame. When the window search does not give OK (or its blob reaches the
            window's border), the full frame is searched.
        min_area_px, max_area_px: accepted blob areas [px^2].
        min_fill_ratio: minimum blob area / bounding-box area (a disc is pi/4 = 0.785, a
            half-disc too; a ring or a line far less).
        channels: "RGB", "RGBA" or "BGR".

    Returns:
        a :class:`Detection`: the largest connected blob's centroid if it passes, in order, the
        area gates, the border check (CLIPPED) and the shape gate. Never NaN.
    """
    image = _check_image(image, channels)
    colour = hsv_range(hsv_low, hsv_high)
    gates = BlobGates(float(min_area_px), float(max_area_px), float(min_fill_ratio))
    window = _window(predicted_px, int(window_px), image.shape)
    if window is not None:
        x0, y0, x1, y1 = window
        edges = (x0 == 0, y0 == 0, x1 == image.shape[1], y1 == image.shape[0])
        hsv = to_hsv(image[y0:y1, x0:x1], channels)
        reason, area, centroid, window_edge = _largest_blob(hsv, colour, gates, edges)
        if reason == Reason.OK and not window_edge:
            pixel = centroid + np.array([x0, y0]) + PIXEL_CENTRE_PX
            return Detection(pixel, True, area, reason, in_window=True)
    hsv = to_hsv(image, channels)
    reason, area, centroid, _ = _largest_blob(hsv, colour, gates, (True, True, True, True))
    if reason != Reason.OK:
        return Detection(np.zeros(2), False, area, reason)
    return Detection(centroid + PIXEL_CENTRE_PX, True, area, reason)
