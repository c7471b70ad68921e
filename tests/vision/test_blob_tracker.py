"""detect_blob on synthetic images with anti-aliased discs at known sub-pixel centres.

The discs are drawn by OpenCV at 16x resolution (``cv2.circle``) and reduced with
``cv2.resize(INTER_AREA)``: every output pixel gets the exact average of its 16x16 subpixels,
i.e. its coverage by the disc (box-filter anti-aliasing). A big-image pixel index ``C``
covers ``[C, C + 1)`` in corner coordinates, so the disc centre in the module's convention
(pixel centres at ``i + 0.5``) is ``u = (C + 0.5) / 16``.
"""

import cv2
import numpy as np
import pytest

from stereo_vs.vision.blob_tracker import PIXEL_CENTRE_PX, Reason, detect_blob, hsv_range

SS = 16  # supersampling factor
H, W = 240, 320
GREEN = (25, 205, 25)  # the target cube's rendered colour, RGB
RED = (255, 0, 0)
GREEN_HSV = ([40, 80, 40], [85, 255, 255])  # the scenario defaults
RED_HSV = ([0, 120, 60], [10, 255, 255])
GATES = dict(min_area_px=6, max_area_px=20000, min_fill_ratio=0.4)


def cluttered_background(rng: np.random.Generator) -> np.ndarray:
    """Grey noise with blue, yellow and grey boxes and discs (none in the marker ranges)."""
    big = rng.integers(60, 200, size=(H, W, 1), dtype=np.uint8).repeat(3, axis=2)
    for colour in ((40, 60, 200), (240, 200, 30), (128, 128, 128), (200, 120, 40)):
        x, y = rng.integers(0, W - 40), rng.integers(0, H - 40)
        cv2.rectangle(big, (int(x), int(y)), (int(x) + 35, int(y) + 25), colour, -1)
        cx, cy = rng.integers(20, W - 20), rng.integers(20, H - 20)
        cv2.circle(big, (int(cx), int(cy)), 12, colour, -1)
    return big


def draw_discs(background: np.ndarray, discs, clear_margin_px: float = 3.0) -> np.ndarray:
    """Anti-aliased discs; ``discs`` = [(u, v, radius_px, rgb)], u, v in module pixels.

    The clutter within ``clear_margin_px`` of a disc is repainted grey (coverage weighting is
    exact on achromatic surroundings; see test_coloured_neighbour_biases_a_little).
    """
    background = background.copy()
    grey = background.min(axis=2)
    rows, cols = np.indices(grey.shape)
    for u, v, radius, _ in discs:
        clear = np.hypot(cols + PIXEL_CENTRE_PX - u, rows + PIXEL_CENTRE_PX - v)
        clear = clear < radius + clear_margin_px
        background[clear] = grey[clear, None]
    big = cv2.resize(background, (W * SS, H * SS), interpolation=cv2.INTER_NEAREST)
    for u, v, radius, colour in discs:
        centre = (round(u * SS - PIXEL_CENTRE_PX), round(v * SS - PIXEL_CENTRE_PX))
        cv2.circle(big, centre, round(radius * SS), colour, -1, lineType=cv2.LINE_8)
    return cv2.resize(big, (W, H), interpolation=cv2.INTER_AREA)


def true_centre(u, v):
    """The centre actually drawn (u, v snapped to the 1/16 px grid of the big image)."""
    return np.array([(round(c * SS - PIXEL_CENTRE_PX) + PIXEL_CENTRE_PX) / SS for c in (u, v)])


def test_hsv_thresholds_are_validated():
    with pytest.raises(ValueError, match="three integers"):
        hsv_range([0, 0], [1, 1, 1])
    with pytest.raises(ValueError, match="out of range"):
        hsv_range([0, 0, 0], [180, 255, 255])
    with pytest.raises(ValueError, match="hsv_low <= hsv_high"):
        hsv_range([0, 200, 0], [10, 100, 255])
    assert hsv_range([170, 0, 0], [10, 255, 255]).wraps


def test_bad_images_raise():
    with pytest.raises(ValueError, match="uint8"):
        detect_blob(np.zeros((10, 10, 3)), *GREEN_HSV)
    with pytest.raises(ValueError, match="uint8"):
        detect_blob(np.zeros((10, 10, 4), np.uint8), *GREEN_HSV)  # RGBA without channels=
    with pytest.raises(ValueError, match="channels"):
        detect_blob(np.zeros((10, 10, 3), np.uint8), *GREEN_HSV, channels="HSV")


@pytest.mark.parametrize("radius", [3.0, 5.0, 8.0, 14.0])
def test_centroid_error_below_a_fiftieth_of_a_pixel_on_clutter(radius):
    rng = np.random.default_rng(int(radius * 10))
    errors = []
    for _ in range(12):
        u, v = rng.uniform(40, W - 40), rng.uniform(40, H - 40)
        # A smaller green distractor elsewhere: the largest blob must win.
        du, dv = (u + 60) % (W - 40) + 20, (v + 50) % (H - 40) + 20
        image = draw_discs(cluttered_background(rng),
                           [(u, v, radius, GREEN), (du, dv, 0.6 * radius, GREEN)])
        d = detect_blob(image, *GREEN_HSV, **GATES)
        assert d.reason == Reason.OK and d.valid and not d.in_window
        errors.append(np.linalg.norm(d.pixel - true_centre(u, v)))
        assert 0.7 * np.pi * radius**2 < d.area_px < np.pi * (radius + 1.0) ** 2
    assert max(errors) < 0.02, errors  # asked for < 0.1 px; measured max 0.007 px


def test_coloured_neighbour_biases_a_little():
    """A yellow box touching the disc: its blend with the disc is not achromatic, so the
    coverage weights are off on that side; the error stays below 0.15 px."""
    rng = np.random.default_rng(12)
    errors = []
    for _ in range(8):
        u, v = rng.uniform(60, W - 60), rng.uniform(60, H - 60)
        background = cluttered_background(rng)
        image = draw_discs(background, [(u, v, 5.0, GREEN)], clear_margin_px=0.0)
        x = int(round(u + 5.0))  # the box's left side at the disc's right edge
        cv2.rectangle(image, (x, int(v) - 10), (x + 20, int(v) + 10), (240, 200, 30), -1)
        d = detect_blob(image, *GREEN_HSV, **GATES)
        assert d.valid
        errors.append(np.linalg.norm(d.pixel - true_centre(u, v)))
    assert max(errors) < 0.15, errors  # measured max 0.07 px


def test_edges_blended_towards_the_background_hue_still_weigh():
    """Red on light blue (the renderer's sky): the blended edge pixels' hues run 170-179,
    outside the red range [0, 10], yet within EDGE_HUE_MARGIN: they keep their coverage."""
    rng = np.random.default_rng(13)
    sky = np.empty((H, W, 3), np.uint8)
    sky[:] = (204, 229, 255)
    errors = []
    for _ in range(8):
        u, v = rng.uniform(30, W - 30), rng.uniform(30, H - 30)
        d = detect_blob(draw_discs(sky, [(u, v, 4.0, RED)]), *RED_HSV, **GATES)
        assert d.valid
        errors.append(np.linalg.norm(d.pixel - true_centre(u, v)))
    assert max(errors) < 0.03, errors


def test_window_and_full_frame_agree_and_the_window_is_used():
    rng = np.random.default_rng(3)
    for _ in range(10):
        u, v = rng.uniform(30, W - 30), rng.uniform(30, H - 30)
        image = draw_discs(cluttered_background(rng), [(u, v, 6.0, RED)])
        full = detect_blob(image, *RED_HSV, **GATES)
        predicted = true_centre(u, v) + rng.uniform(-15, 15, 2)
        windowed = detect_blob(image, *RED_HSV, predicted_px=predicted, window_px=80, **GATES)
        assert full.valid and windowed.valid and windowed.in_window
        np.testing.assert_allclose(windowed.pixel, full.pixel, atol=1e-9)
        assert windowed.area_px == full.area_px


def test_window_that_misses_falls_back_to_the_full_frame():
    rng = np.random.default_rng(4)
    image = draw_discs(cluttered_background(rng), [(250.3, 60.7, 6.0, GREEN)])
    d = detect_blob(image, *GREEN_HSV, predicted_px=(40.0, 200.0), window_px=40, **GATES)
    assert d.valid and not d.in_window
    assert np.linalg.norm(d.pixel - true_centre(250.3, 60.7)) < 0.1


def test_blob_cut_by_the_window_edge_is_measured_on_the_full_frame():
    rng = np.random.default_rng(5)
    image = draw_discs(cluttered_background(rng), [(160.2, 120.4, 12.0, GREEN)])
    full = detect_blob(image, *GREEN_HSV, **GATES)
    # The window's right edge cuts the disc: the window result would be biased.
    d = detect_blob(image, *GREEN_HSV, predicted_px=(140.0, 120.0), window_px=40, **GATES)
    assert d.valid and not d.in_window
    np.testing.assert_allclose(d.pixel, full.pixel, atol=1e-9)


def test_half_occluded_disc_is_still_ok_at_the_visible_half_centroid():
    """A half-disc has the disc's fill ratio (pi/4), so the shape gate keeps it: the tracker
    reports the visible half's centroid, 4 R / (3 pi) from the disc centre."""
    rng = np.random.default_rng(6)
    u, v, radius = 150.0, 110.0, 10.0
    image = draw_discs(cluttered_background(rng), [(u, v, radius, GREEN)])
    centre = true_centre(u, v)
    edge = int(round(centre[0] - PIXEL_CENTRE_PX + 0.5))  # first column at or right of u
    image[:, edge:] = (128, 128, 128)  # a grey occluder hides the right half
    d = detect_blob(image, *GREEN_HSV, **GATES)
    assert d.reason == Reason.OK
    assert d.area_px == pytest.approx(0.5 * np.pi * radius**2, rel=0.15)
    expected = centre - [4.0 * radius / (3.0 * np.pi), 0.0]
    assert np.linalg.norm(d.pixel - expected) < 0.4


def test_fully_occluded_is_not_found_and_a_sliver_is_too_small():
    rng = np.random.default_rng(7)
    background = cluttered_background(rng)
    d = detect_blob(background, *GREEN_HSV, predicted_px=(100, 100), **GATES)
    assert d.reason == Reason.NOT_FOUND and d.lost and not d.valid
    assert np.all(d.pixel == 0.0) and d.area_px == 0.0
    sliver = draw_discs(background, [(100.0, 100.0, 1.0, GREEN)])
    d = detect_blob(sliver, *GREEN_HSV, **GATES)
    assert d.reason == Reason.TOO_SMALL and d.lost and 0 < d.area_px < 6


def test_too_large_bad_shape_and_clipped_are_gated():
    rng = np.random.default_rng(8)
    background = cluttered_background(rng)
    big = draw_discs(background, [(160.0, 120.0, 60.0, GREEN)])
    d = detect_blob(big, *GREEN_HSV, min_area_px=6, max_area_px=5000, min_fill_ratio=0.4)
    assert d.reason == Reason.TOO_LARGE and not d.lost and not d.valid
    ring = background.copy()
    cv2.circle(ring, (160, 120), 30, GREEN, 2)
    d = detect_blob(ring, *GREEN_HSV, **GATES)
    assert d.reason == Reason.BAD_SHAPE and not d.valid
    line = background.copy()
    cv2.line(line, (20, 20), (220, 170), GREEN, 2)
    assert detect_blob(line, *GREEN_HSV, **GATES).reason == Reason.BAD_SHAPE
    clipped = draw_discs(background, [(3.0, 120.0, 8.0, GREEN)])
    d = detect_blob(clipped, *GREEN_HSV, **GATES)
    assert d.reason == Reason.CLIPPED and not d.valid


def test_hue_range_wraps_through_zero():
    rng = np.random.default_rng(9)
    magenta_red = (255, 0, 30)  # hue about 177 in OpenCV units
    image = draw_discs(cluttered_background(rng), [(100.5, 80.25, 7.0, magenta_red)])
    assert detect_blob(image, [0, 120, 60], [10, 255, 255], **GATES).reason == Reason.NOT_FOUND
    d = detect_blob(image, [170, 120, 60], [10, 255, 255], **GATES)
    assert d.valid and np.linalg.norm(d.pixel - true_centre(100.5, 80.25)) < 0.1


def test_channel_orders_give_the_same_answer():
    rng = np.random.default_rng(10)
    rgb = draw_discs(cluttered_background(rng), [(200.7, 90.1, 6.0, RED)])
    reference = detect_blob(rgb, *RED_HSV, **GATES)
    bgr = detect_blob(np.ascontiguousarray(rgb[:, :, ::-1]), *RED_HSV, channels="BGR", **GATES)
    rgba = np.dstack([rgb, np.full((H, W), 255, np.uint8)])
    rgba_d = detect_blob(rgba, *RED_HSV, channels="RGBA", predicted_px=(201, 91), **GATES)
    for d in (bgr, rgba_d):
        assert d.valid
        np.testing.assert_allclose(d.pixel, reference.pixel, atol=1e-9)


@pytest.mark.parametrize("prediction", [(np.nan, 50.0), (np.inf, np.inf), (-500.0, 1e6)])
def test_unusable_predictions_fall_back_to_the_full_frame_without_nan(prediction):
    rng = np.random.default_rng(11)
    image = draw_discs(cluttered_background(rng), [(60.0, 60.0, 6.0, GREEN)])
    d = detect_blob(image, *GREEN_HSV, predicted_px=prediction, **GATES)
    assert d.valid and not d.in_window and np.all(np.isfinite(d.pixel))
    occluded = cluttered_background(rng)
    d = detect_blob(occluded, *GREEN_HSV, predicted_px=prediction, **GATES)
    assert not d.valid and np.all(np.isfinite(d.pixel)) and np.isfinite(d.area_px)
