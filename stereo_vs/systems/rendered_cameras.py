"""Rendered stereo cameras: two RgbdSensors (RenderEngineVtk) and an OpenCV colour-blob tracker.

A drop-in for :class:`stereo_vs.systems.stereo_cameras.PinholeStereoCameras`: the tracker's
``{marker}_stereo_pixels`` ports have the same names, size, layout
(:mod:`stereo_vs.measurement`), period and latency behaviour. Pixel noise, occlusion and
quantisation come from the rendering itself instead of a noise model.

Rendering happens only when the tracker's periodic update (every ``period_s``) evaluates its
image inputs: the RgbdSensors have no state and nothing else pulls their images, and the
tracker's outputs are state output ports, so a 1 ms controller tick never renders.

Radial distortion cannot be rendered by RenderEngineVtk. The tracker instead applies the true
``k1, k2`` to the detected centroid (the centroid of the ideal image is the ideal projection of
the blob's centre), with :func:`stereo_vs.vision.projection.project_points`; the distorted
field of view is approximated by the ideal one (a marker that distortion would push out of
the image, or pull into it, near the border is not modelled exactly).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    ClippingRange,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    LightParameter,
    MakeRenderEngineVtk,
    RenderCameraCore,
    RenderEngineVtkParams,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.sensors import CameraInfo, ImageRgba8U, RgbdSensor

from stereo_vs import measurement
from stereo_vs.systems.camera_source import StereoCameraSource
from stereo_vs.vision import blob_tracker, projection

RENDERER_NAME = "vtk"
CLIPPING_M = (0.02, 20.0)  # [m] near and far clipping planes of both cameras

# ``blob_status`` holds, per marker (in order) and per camera (left, right), these fields:
# the blob_tracker.Reason value, the blob's area [px^2] and its centroid in the rendered
# (undistorted) image [px], zeros unless the reason is OK (the next window's prediction).
BLOB_STATUS_FIELDS = ("reason", "area_px", "image_u", "image_v")


def blob_status_index(marker_index: int, camera_index: int, field: str) -> int:
    """Index of one field in the ``blob_status`` vector."""
    per_marker = len(BLOB_STATUS_FIELDS) * len(measurement.CAMERAS)
    return (marker_index * per_marker + camera_index * len(BLOB_STATUS_FIELDS)
            + BLOB_STATUS_FIELDS.index(field))


def _distort_ideal_pixel(intrinsics: projection.PinholeIntrinsics, pixel) -> tuple:
    """(distorted pixel, in image) of an ideal pinhole pixel: project its viewing ray."""
    if intrinsics.k1 == 0.0 and intrinsics.k2 == 0.0:
        return np.asarray(pixel, float), True
    ray = np.array([(pixel[0] - intrinsics.cx) / intrinsics.fx,
                    (pixel[1] - intrinsics.cy) / intrinsics.fy, 1.0])
    distorted, ok = projection.project_points(intrinsics, ray)
    return distorted, bool(ok)


class ColorBlobTracker(StereoCameraSource):
    """Finds each marker's colour blob in two RGBA images every ``period_s``.

    .. pydrake_system::

        name: ColorBlobTracker
        input_ports:
        - left_color_image
        - right_color_image
        output_ports:
        - target_stereo_pixels
        - end_effector_stereo_pixels
        - blob_status

    (one ``{marker}_stereo_pixels`` output per marker.)

    Inputs: ``{camera}_color_image`` (abstract ``ImageRgba8U``), the rendered images.
    Outputs: ``{marker}_stereo_pixels`` (8), the :mod:`stereo_vs.measurement` layout
    (pixels [px], valid, capture time [s] = the time of the update that read the images);
    ``blob_status`` (4 per marker per camera, :data:`BLOB_STATUS_FIELDS`). All are state
    output ports.

    Each capture runs :func:`stereo_vs.vision.blob_tracker.detect_blob` per marker and camera,
    with a window around the previous capture's centroid (kept in ``blob_status``), then
    applies the camera's radial distortion to the centroid (module docstring). A blob that is
    not OK, or whose distorted pixel leaves the image, is invalid (zero pixels). Latency as in
    the pinhole cameras: with ``0 < latency_s < period_s`` a capture is published
    ``latency_s`` after its exposure, carrying the exposure time.

    Args:
        intrinsics: (left, right) :class:`PinholeIntrinsics`, for the distortion and the size.
        colours: ``{marker: (hsv_low, hsv_high)}`` (OpenCV HSV ranges).
        window_px, min_area_px, max_area_px, min_fill_ratio: the detector's parameters.
    """

    def __init__(self, intrinsics, colours, markers=measurement.MARKERS, period_s: float = 0.030,
                 latency_s: float = 0.0, window_px: int = 80, min_area_px: float = 6,
                 max_area_px: float = 20000, min_fill_ratio: float = 0.4):
        super().__init__(markers, period_s, latency_s)
        missing = [m for m in self._markers if m not in colours]
        if missing:
            raise ValueError(f"no HSV range for markers {missing}")
        self._colours = {m: blob_tracker.hsv_range(*colours[m]) for m in self._markers}
        self._gates = blob_tracker.BlobGates(float(min_area_px), float(max_area_px),
                                             float(min_fill_ratio))
        if int(window_px) != window_px or window_px < 0:
            raise ValueError(f"window_px must be a non-negative integer, got {window_px}")
        self._window_px = int(window_px)
        self._intrinsics = tuple(intrinsics)
        if len(self._intrinsics) != len(measurement.CAMERAS):
            raise ValueError("intrinsics must be (left, right)")
        self._image_ports = [
            self.DeclareAbstractInputPort(f"{camera}_color_image",
                                          AbstractValue.Make(ImageRgba8U()))
            for camera in measurement.CAMERAS
        ]
        status_size = len(self._markers) * len(measurement.CAMERAS) * len(BLOB_STATUS_FIELDS)
        status0 = np.zeros(status_size)
        status0[[blob_status_index(i, j, "reason") for i in range(len(self._markers))
                 for j in range(len(measurement.CAMERAS))]] = float(blob_tracker.Reason.NOT_FOUND)
        self._status = self.DeclareDiscreteState(status0)
        self.DeclareStateOutputPort("blob_status", self._status)
        self._declare_exposure_events()

    def _expose(self, context, discrete_state) -> list[np.ndarray]:
        """Detects every marker in both images; writes blob_status; returns the vectors."""
        t = context.get_time()
        status = context.get_discrete_state(self._status).CopyToVector()
        pixels = np.zeros((len(self._markers), 2, 2))
        valid = np.zeros((len(self._markers), 2), dtype=bool)
        for j, port in enumerate(self._image_ports):
            image = port.Eval(context)
            rgba = image.data
            expected = (self._intrinsics[j].height, self._intrinsics[j].width, 4)
            if rgba.shape != expected:
                raise ValueError(f"{port.get_name()} is {rgba.shape}, expected {expected}")
            for i, marker in enumerate(self._markers):
                index = {f: blob_status_index(i, j, f) for f in BLOB_STATUS_FIELDS}
                predicted = None
                if status[index["reason"]] == blob_tracker.Reason.OK:
                    predicted = status[[index["image_u"], index["image_v"]]]
                colour = self._colours[marker]
                d = blob_tracker.detect_blob(
                    rgba, colour.low, colour.high, predicted_px=predicted,
                    window_px=self._window_px,
                    min_area_px=self._gates.min_area_px, max_area_px=self._gates.max_area_px,
                    min_fill_ratio=self._gates.min_fill_ratio, channels="RGBA",
                )
                status[index["reason"]] = float(d.reason)
                status[index["area_px"]] = d.area_px
                status[[index["image_u"], index["image_v"]]] = d.pixel
                if d.valid:
                    pixels[i, j], valid[i, j] = _distort_ideal_pixel(self._intrinsics[j],
                                                                     d.pixel)
        discrete_state.get_mutable_vector(self._status).SetFromVector(status)
        return [measurement.pack(pixels[i, 0], valid[i, 0], t, pixels[i, 1], valid[i, 1], t)
                for i in range(len(self._markers))]


def render_engine_params() -> RenderEngineVtkParams:
    """VTK with one white point light at each camera's optical centre (a ring flash).

    Drake's default light is directional along the camera's +z: an off-axis sphere is then
    lit from the side as the camera sees it, and its shaded rim biases the blob centroid
    (0.4 px measured for the marker 25 deg off-axis). A light at the optical centre shades
    every marker symmetrically about its viewing ray.
    """
    return RenderEngineVtkParams(
        lights=[LightParameter(type="point", frame="camera", position=[0.0, 0.0, 0.0])]
    )


def camera_info(intrinsics: projection.PinholeIntrinsics) -> CameraInfo:
    """Drake's CameraInfo of the ideal pinhole part (k1, k2 are not renderable)."""
    return CameraInfo(int(intrinsics.width), int(intrinsics.height), intrinsics.fx,
                      intrinsics.fy, intrinsics.cx, intrinsics.cy)


def make_rgbd_sensor(parent_id, X_PC: RigidTransform,
                     intrinsics: projection.PinholeIntrinsics) -> RgbdSensor:
    """An RgbdSensor whose camera frame C (x right, y down, z forward) is at X_PC."""
    core = RenderCameraCore(RENDERER_NAME, camera_info(intrinsics), ClippingRange(*CLIPPING_M),
                            RigidTransform())
    depth = DepthRenderCamera(core, DepthRange(CLIPPING_M[0] * 1.01, CLIPPING_M[1] * 0.99))
    return RgbdSensor(parent_id, X_PC, ColorRenderCamera(core, False), depth)


def add_rendered_cameras(builder, scene_graph, rig_frame_id, rig: projection.StereoRig, config,
                         markers=measurement.MARKERS, name: str = "cameras") -> ColorBlobTracker:
    """Adds the renderer, the two RgbdSensors on the rig frame and the tracker; returns it.

    Args:
        builder: the DiagramBuilder that holds ``scene_graph``.
        scene_graph: gets a RenderEngineVtk named :data:`RENDERER_NAME` unless it has one.
        rig_frame_id: the SceneGraph frame at the left camera Cl (``RigMotion.frame_id()``).
        rig: the TRUE rig (intrinsics and ``R_CrCl, p_CrCl``); the right camera sits at
            ``X_ClCr = (R_CrCl^T, -R_CrCl^T p_CrCl)``.
        config: a :class:`stereo_vs.scenario.CamerasConfig` (``period_s``, ``latency_s`` and
            the ``rendered`` detector settings; the noise and dropout fields do not apply).
        markers: the markers to track.
        name: the tracker's name in the Diagram; the sensors are ``{name}_left_rgbd`` and
            ``{name}_right_rgbd``.

    The tracker's ``{marker}_stereo_pixels`` outputs replace the pinhole cameras' ones.
    """
    if not scene_graph.HasRenderer(RENDERER_NAME):
        scene_graph.AddRenderer(RENDERER_NAME, MakeRenderEngineVtk(render_engine_params()))
    R_ClCr = rig.R_CrCl.T
    X_ClCr = RigidTransform(RotationMatrix(R_ClCr), -R_ClCr @ rig.p_CrCl)
    r = config.rendered
    tracker = builder.AddNamedSystem(name, ColorBlobTracker(
        (rig.left, rig.right),
        {m: (getattr(r, f"{m}_hsv_low"), getattr(r, f"{m}_hsv_high")) for m in markers},
        markers=markers, period_s=config.period_s, latency_s=config.latency_s,
        window_px=r.window_px, min_area_px=r.min_area_px, max_area_px=r.max_area_px,
        min_fill_ratio=r.min_fill_ratio,
    ))
    for camera, X_ClC, intrinsics in (("left", RigidTransform(), rig.left),
                                      ("right", X_ClCr, rig.right)):
        sensor = builder.AddNamedSystem(f"{name}_{camera}_rgbd",
                                        make_rgbd_sensor(rig_frame_id, X_ClC, intrinsics))
        builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
        builder.Connect(sensor.color_image_output_port(),
                        tracker.GetInputPort(f"{camera}_color_image"))
    return tracker
