"""The scenario: one dataclass tree that fully determines a run (seed included).

Loaded from YAML with :func:`pydrake.common.yaml.yaml_load_typed`, so an unknown key is an
error. Loading is layered: the schema's defaults, then the file, then ``--set dotted.key=value``
overrides (each one sets exactly the one field it names, its value parsed as one YAML value),
then :func:`validate`. Everything is checked before anything is built: a scenario that loads
builds.

Every leaf field declares its unit and its allowed values next to it (``dataclasses.field``
metadata, written with :func:`num`, :func:`vec`, :func:`pairs`, :func:`flag`, :func:`choice`,
:func:`text`, :func:`items`); :func:`schema_fields` lists them and :func:`validate` checks
them, then the checks that span fields (:func:`check_cross_fields`). Ranges are written
``[lo, hi]`` (closed) / ``(lo, hi)`` (open), unions with `` or ``; every float must also be
finite. Angles in YAML are in degrees and say so in their names (``*_deg``).

A bad scenario is one :class:`ScenarioError` whose message is one line: the dotted key, the
value, and what is allowed, e.g. ``controller.period_s = -0.001: must be a number in
[0.0001, 0.1] s``.
"""


import dataclasses
import functools
import importlib
import math
import types
import typing
from dataclasses import field
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from stereo_vs.control.classical_step import METHODS as CONTROLLER_METHODS

# The bundled scenarios: the repository's diagrams/, which ships as the data-only package
# stereo_vs.diagrams (pyproject.toml; a source checkout maps the name in stereo_vs/__init__.py).
# A data-only package has no __init__.py, so its folder is read from __path__ rather than
# importlib.resources.files (which gives a MultiplexedPath, not a Path, for such a package).
SCENARIO_DIR = Path(next(iter(importlib.import_module("stereo_vs.diagrams").__path__)))

CAMERA_KINDS = ("pinhole", "rendered")
CONTROLLER_BUILDS = ("diagram", "fused")
ORIENTATION_JUMP_TESTS = ("increment", "absolute")
ORIENTATION_FITS = ("rotation", "affine")
ORIENTATION_MODES = ("prior", "online")
EKF_ENCODER_PREDICTIONS = ("verified", "driven", "residual")
TARGET_KINDS = ("static", "circle", "waypoints", "random_path", "sliders")
OBSTACLE_SHAPES = ("box", "sphere", "cylinder")
OBSTACLE_SIZE_VALUES = {"box": 3, "sphere": 1, "cylinder": 2}
MAX_DURATION_S = 3600.0  # the longest run a scenario may ask for [s]
# The largest rendered image (VTK renders every pixel every frame) [px].
MAX_RENDERED_PIXELS = 2448 * 2048
FINITE = "(-inf, inf)"


class ScenarioError(ValueError):
    """A scenario that cannot be built: unknown name, bad key, out-of-range value."""


# ---------------------------------------------------------------------------------------------
# Allowed values: "[0, 1)", "(0, inf)", "0 or [1e-05, 0.01]".


@functools.cache
def _intervals(allowed: str) -> tuple[tuple[float, float, bool, bool], ...]:
    """``"[0, 1) or 5"`` -> ((0, 1, True, False), (5, 5, True, True))."""
    out = []
    for part in allowed.split(" or "):
        part = part.strip()
        if part[0] in "[(":
            lo, hi = (float(x) for x in part[1:-1].split(","))
            out.append((lo, hi, part[0] == "[", part[-1] == "]"))
        else:
            out.append((float(part), float(part), True, True))
    return tuple(out)


def in_range(x: float, allowed: str) -> bool:
    """True when ``x`` is finite and inside ``allowed`` (the syntax of the module docstring)."""
    if not math.isfinite(x):
        return False
    return any((lo < x or (closed_lo and x == lo)) and (x < hi or (closed_hi and x == hi))
               for lo, hi, closed_lo, closed_hi in _intervals(allowed))


# ---------------------------------------------------------------------------------------------
# Field declarations: the default, the unit and the allowed values, side by side.


def num(default, unit: str, allowed: str):
    """A float or int field in ``allowed`` (always finite) [``unit``]."""
    return field(default=default, metadata={"kind": "number", "unit": unit, "range": allowed})


def vec(default, unit: str, allowed: str, any_length: bool = False):
    """A list of numbers, each in ``allowed``: as many as the default has (any number with
    ``any_length`` or an empty default)."""
    values = list(default)
    n = None if any_length or not values else len(values)
    return field(default_factory=lambda: list(values),
                 metadata={"kind": "vector", "unit": unit, "range": allowed, "length": n})


def pairs(unit: str, allowed: str):
    """A list of ``[start, end]`` intervals, ``start < end``, both in ``allowed``."""
    return field(default_factory=list,
                 metadata={"kind": "pairs", "unit": unit, "range": allowed})


def flag(default: bool):
    return field(default=default, metadata={"kind": "flag", "unit": "", "range": "true or false"})


def choice(default: str, choices: tuple[str, ...]):
    return field(default=default, metadata={"kind": "choice", "unit": "", "choices": choices})


def text(default: str, max_length: int = 2000):
    """Free text (never used as a path)."""
    return field(default=default, metadata={"kind": "text", "unit": "", "length": max_length})


def items(default_factory, min_items: int = 0, max_items: int = 100):
    """A list of sections (rig poses, obstacles, waypoints)."""
    return field(default_factory=default_factory,
                 metadata={"kind": "items", "unit": "", "min": min_items, "max": max_items})


def describe(f: dataclasses.Field) -> str:
    """What ``f`` allows, as the end of the sentence "must be ..."."""
    m = f.metadata
    unit = f" {m['unit']}" if m.get("unit") else ""
    kind = m.get("kind")
    if kind == "number":
        what = "an integer" if f.type is int else "a number"
        if m["range"] == FINITE:
            return f"a finite {what.split()[-1]}{unit}"
        return f"{what} in {m['range']}{unit}"
    if kind == "vector":
        count = "a list of" if m["length"] is None else f"a list of {m['length']}"
        return f"{count} numbers, each in {m['range']}{unit}"
    if kind == "pairs":
        return f"a list of [start, end] pairs with start < end, each in {m['range']}{unit}"
    if kind == "flag":
        return "true or false"
    if kind == "choice":
        return f"one of {', '.join(m['choices'])}"
    if kind == "text":
        return f"a string of at most {m['length']} characters"
    if kind == "items":
        name = typing.get_args(f.type)[0].__name__
        return f"a list of {m['min']} to {m['max']} {name} mappings"
    return "a section (a mapping of its fields)"


# ---------------------------------------------------------------------------------------------
# The schema.


@dataclasses.dataclass
class IntrinsicsConfig:
    """A pinhole camera's intrinsics [px] and radial distortion (OpenCV k1, k2)."""

    fx: float = num(600.0, "px", "[1, 100000]")
    fy: float = num(600.0, "px", "[1, 100000]")
    cx: float = num(320.0, "px", "[-100000, 100000]")
    cy: float = num(240.0, "px", "[-100000, 100000]")
    width: int = num(640, "px", "[1, 20000]")
    height: int = num(480, "px", "[1, 20000]")
    k1: float = num(0.0, "", "[-10, 10]")
    k2: float = num(0.0, "", "[-10, 10]")


@dataclasses.dataclass
class RigPoseConfig:
    """The left camera's pose in the world from ``time_s`` on.

    The camera sits at ``position`` [m] and looks at ``look_at`` [m] (optical axis +z, image
    x right, y down), rolled by ``roll_deg`` about the optical axis. Between two keyframes the
    pose moves linearly (position) and by slerp (orientation) over ``transition_s``.
    """

    time_s: float = num(0.0, "s", "[0, inf)")
    position: list[float] = vec((1.6, -1.9, 1.1), "m", "[-100, 100]")
    look_at: list[float] = vec((0.0, -0.6, 0.6), "m", "[-100, 100]")
    roll_deg: float = num(0.0, "deg", "[-360, 360]")
    transition_s: float = num(0.0, "s", "[0, 3600]")


@dataclasses.dataclass
class RenderedCamerasConfig:
    """RgbdSensor cameras (RenderEngineVtk) and the OpenCV colour-blob tracker."""

    # HSV thresholds (OpenCV ranges: H 0-179, S and V 0-255) per marker.
    target_hsv_low: list[int] = vec((40, 80, 40), "", "[0, 255]")
    target_hsv_high: list[int] = vec((85, 255, 255), "", "[0, 255]")
    end_effector_hsv_low: list[int] = vec((0, 120, 60), "", "[0, 255]")
    end_effector_hsv_high: list[int] = vec((10, 255, 255), "", "[0, 255]")
    # Search window around the predicted position; 0 = full frame.
    window_px: int = num(80, "px", "[0, 20000]")
    min_area_px: int = num(6, "px", "[1, 400000000]")
    max_area_px: int = num(20000, "px", "[1, 400000000]")
    min_fill_ratio: float = num(0.4, "", "[0, 1]")  # blob area / bounding-box area (shape gate)


@dataclasses.dataclass
class CamerasConfig:
    """The TRUE stereo rig and its simulation (what the world does, not what the robot knows)."""

    kind: str = choice("pinhole", CAMERA_KINDS)
    period_s: float = num(0.030, "s", "[0.001, 1]")
    latency_s: float = num(0.0, "s", "[0, 1)")  # and below period_s - controller.period_s
    pixel_noise_std_px: float = num(0.3, "px", "[0, 100]")
    dropout_probability: float = num(0.0, "", "[0, 1)")
    left: IntrinsicsConfig = field(default_factory=IntrinsicsConfig)
    right: IntrinsicsConfig = field(default_factory=IntrinsicsConfig)
    # The right camera in the left camera's frame: p_Cr = R_CrCl p_Cl + p_CrCl. A baseline of
    # 0.3 m along the left camera's +x means p_ClCr = (0.3, 0, 0), i.e. p_CrCl = (-0.3, 0, 0).
    baseline_m: float = num(0.3, "m", "[0.001, 10]")
    vergence_deg: float = num(0.0, "deg", "[-45, 45]")  # each camera toed in by this angle
    rig_poses: list[RigPoseConfig] = items(lambda: [RigPoseConfig()], min_items=1)
    # Times [s] at which the end-effector marker is hidden from both cameras: pairs [start,
    # end] (a hand over the marker; pinhole cameras only).
    end_effector_occlusions: list[list[float]] = pairs("s", "[0, inf)")
    rendered: RenderedCamerasConfig = field(default_factory=RenderedCamerasConfig)


@dataclasses.dataclass
class CircleConfig:
    """Section III-F: X_d = center + radius (sin wt, cos wt, 0) [m, world]."""

    center: list[float] = vec((0.0, -0.8, 0.5), "m", "[-100, 100]")
    radius: float = num(0.2, "m", "[0, 10]")
    omega: float = num(10.0, "rad/s", "[-100, 100]")
    # omega ramps smoothly from 0 over this time (0: the paper's step).
    ramp_s: float = num(1.0, "s", "[0, 3600]")


@dataclasses.dataclass
class WaypointConfig:
    time_s: float = num(0.0, "s", "[0, inf)")
    position: list[float] = vec((0.0, -0.8, 0.5), "m", "[-100, 100]")


@dataclasses.dataclass
class RandomPathConfig:
    """A smooth seeded random path: a sum of sinusoids per axis around ``center``."""

    center: list[float] = vec((0.0, -0.8, 0.5), "m", "[-100, 100]")
    amplitude: list[float] = vec((0.15, 0.1, 0.1), "m", "[0, 10]")
    max_frequency_hz: float = num(0.3, "Hz", "[0.001, 10]")
    components: int = num(3, "", "[1, 100]")


@dataclasses.dataclass
class TargetConfig:
    kind: str = choice("circle", TARGET_KINDS)
    start_time_s: float = num(0.0, "s", "[0, inf)")  # the target sits at its t=0 position
    static_position: list[float] = vec((0.0, -0.8, 0.5), "m", "[-100, 100]")
    circle: CircleConfig = field(default_factory=CircleConfig)
    waypoints: list[WaypointConfig] = items(list)
    random_path: RandomPathConfig = field(default_factory=RandomPathConfig)
    cube_size_m: float = num(0.05, "m", "[0.001, 1]")
    # Times [s] at which the target is hidden from both cameras: pairs [start, end].
    occlusions: list[list[float]] = pairs("s", "[0, inf)")


@dataclasses.dataclass
class RobotConfig:
    """The TRUE robot in the simulator."""

    base_position: list[float] = vec((0.0, 0.0, 0.0), "m", "[-100, 100]")  # X_WB translation
    base_yaw_deg: float = num(0.0, "deg", "[-360, 360]")
    # Inside the TX90's joint limits (stereo_vs.robot.tx90.POSITION_LOWER / _UPPER).
    q_initial_deg: list[float] = vec((-90.0, 30.0, 90.0, 0.0, -30.0, 0.0), "deg", "[-270, 270]")
    # Plant step [s]; 0 = continuous; at most controller.period_s.
    time_step: float = num(1e-3, "s", "0 or [1e-05, 0.01]")
    coulomb_friction: bool = flag(True)
    torque_limits_lifted: bool = flag(False)  # True: no actuator limit (the paper's circle)
    # A payload on the TRUE robot only (the controller's model never sees it): a rigid mass
    # (0 = none) whose centre of mass is at payload_com_m (in the flange frame tool0: z along
    # the tool axis), gripped at payload_attach_time_s (0 = from the start).
    payload_kg: float = num(0.0, "kg", "[0, 50]")
    payload_com_m: list[float] = vec((0.0, 0.0, 0.1), "m", "[-1, 1]")
    payload_attach_time_s: float = num(0.0, "s", "[0, inf)")


@dataclasses.dataclass
class TableConfig:
    """The table the robot stands on: a box whose top face is at ``top_z`` [m, world]."""

    enabled: bool = flag(True)
    center_xy: list[float] = vec((0.0, -0.5), "m", "[-100, 100]")
    size_xy: list[float] = vec((1.4, 1.8), "m", "[0.01, 100]")
    thickness: float = num(0.05, "m", "[0.001, 10]")
    top_z: float = num(0.0, "m", "[-100, 100]")


@dataclasses.dataclass
class ObstacleConfig:
    """A static obstacle in the world (known to the controller, as in the paper's HRI setup).

    ``size``: box [x, y, z] edge lengths; sphere [radius]; cylinder [radius, length] (axis z).
    """

    name: str = text("obstacle", max_length=100)
    shape: str = choice("box", OBSTACLE_SHAPES)
    size: list[float] = vec((0.1, 0.1, 0.5), "m", "[0.001, 10]", any_length=True)  # 3, 1 or 2
    position: list[float] = vec((0.3, -0.8, 0.45), "m", "[-100, 100]")  # [m, world]


@dataclasses.dataclass
class ForceConfig:
    """One repulsive potential (docs/method.md): zero outside ``influence``, continuous at its
    edge, growing as the distance shrinks, damped inside, bounded by ``max_force``.

    ``influence`` is a distance [m] (or an angle [deg] for the joint-space barriers);
    ``gain`` [N or N m]; ``alpha`` shapes the exponential growth; ``damping`` [N s/m or
    N m s/rad] acts only inside the band.
    """

    enabled: bool = flag(True)
    influence: float = num(0.1, "m or deg", "[0.001, 180]")
    gain: float = num(50.0, "N or N m", "[0, 100000]")
    alpha: float = num(20.0, "", "[0, 1000]")
    damping: float = num(20.0, "N s/m or N m s/rad", "[0, 100000]")
    max_force: float = num(200.0, "N or N m", "[0, 100000]")


def _force(**values):
    return field(default_factory=lambda: ForceConfig(**values))


@dataclasses.dataclass
class ConstraintsConfig:
    """Section IV environment constraints, evaluated on the controller's own model.

    Defaults of the elbow, self-collision, obstacle and table forces (tuned on the hri_*
    constraint scenarios, ``benchmarks/hri_constraints.py``): ``TorqueOutput`` clips the
    servo to the torque limit before adding the constraint torques, so a force holds against
    a saturated servo only where its joint torque exceeds twice the limit. Hence the bounds:
    300 N m on the elbow (J3 limit 76 N m) and 1500 N for the distance forces (about 0.9 m
    lever on J2, limit 325 N m). The previous defaults (elbow 150 N m, table 400 N, obstacles
    300 N) let the arm through q3 = 0, onto the table and into a ball in those scenarios.
    """

    enabled: bool = flag(False)
    elbow: ForceConfig = _force(influence=30.0, gain=30.0, alpha=8.0, damping=100.0,
                                max_force=300.0)
    shoulder: ForceConfig = _force(influence=0.12, gain=100.0, alpha=15.0, damping=40.0,
                                   max_force=200.0)
    manipulability: ForceConfig = _force(enabled=False, influence=0.05, gain=50.0, alpha=10.0,
                                         damping=20.0, max_force=100.0)
    self_collision: ForceConfig = _force(influence=0.1, gain=200.0, alpha=30.0, damping=300.0,
                                         max_force=1500.0)
    obstacles: ForceConfig = _force(influence=0.15, gain=200.0, alpha=20.0, damping=300.0,
                                    max_force=1500.0)
    table: ForceConfig = _force(influence=0.1, gain=200.0, alpha=30.0, damping=300.0,
                                max_force=1500.0)
    joint_limits: ForceConfig = _force(influence=10.0, gain=40.0, alpha=8.0, damping=20.0,
                                       max_force=100.0)


@dataclasses.dataclass
class VirtualCameraConfig:
    """The user-defined virtual composite camera (eqs. 3-8, theta = 0).

    ``auto = True`` proposes lambda, o, f*beta and the principal point from ``workspace_box``
    (in O_V); otherwise the explicit values are used. Either way the design is checked against
    the box when the scenario is validated and an unsafe one is refused.
    """

    auto: bool = flag(True)
    workspace_min_V: list[float] = vec((-0.6, -0.6, 1.0), "m", "[-100, 100]")
    workspace_max_V: list[float] = vec((0.6, 0.6, 3.2), "m", "[-100, 100]")
    R_VCl_rpy_deg: list[float] = vec((0.0, 0.0, 0.0), "deg", "[-360, 360]")
    lam: float = num(2.0, "m", "[0.01, 1000]")
    o11: float = num(0.0, "m", "[-1000, 1000]")
    o21: float = num(0.0, "m", "[-1000, 1000]")
    o22: float = num(2.0, "m", "[-1000, 1000]")
    fb: float = num(600.0, "px/m", "[1, 1000000]")
    cx: float = num(320.0, "px", "[-1000000, 1000000]")
    cy: float = num(240.0, "px", "[-1000000, 1000000]")


@dataclasses.dataclass
class KnowledgeConfig:
    """What the controller believes, as explicit errors against the truth."""

    focal_error_fraction: float = num(0.05, "", "[-0.5, 0.5]")  # estimated fx = true (1 + e)
    principal_point_offset_px: list[float] = vec((5.0, 5.0), "px", "[-1000, 1000]")
    baseline_error_fraction: float = num(0.0, "", "[-0.5, 0.5]")
    # The prior R_ClB = the true one rotated by this angle about prior_rotation_axis.
    prior_rotation_error_deg: float = num(10.0, "deg", "[-180, 180]")
    prior_rotation_axis: list[float] = vec((1.0, 1.0, 0.0), "", "[-1000, 1000]")  # not zero
    mass_scale: float = num(1.3, "", "[0.1, 10]")  # nominal model masses = true * this


@dataclasses.dataclass
class GainsConfig:
    """Eqs. 20-27 gains (diagonal matrices given by their diagonals)."""

    Kp: list[float] = vec((12.0, 12.0, 12.0), "1/s", "[0, 10000]")
    K1: list[float] = vec((4.0, 4.0, 4.0), "", "[0, 10000]")
    K2: list[float] = vec((2.0, 2.0, 2.0), "px/s^2", "[0, 10000]")
    kappa: float = num(20.0, "1/s", "[0.01, 10000]")
    mu: float = num(0.05, "s/px", "[0.0001, 1000]")  # tanh(mu S) replaces sign(S)
    Kd: list[float] = vec((400.0, 400.0, 120.0), "N m s/rad", "[0, 100000]")
    Gamma: float = num(0.02, "", "[0, 1000]")  # adaptation gain (scalar times identity)
    # > 0: Gamma follows from this adaptation time constant instead (docs/tuning.md,
    # "Adaptation gain"): Gamma = 1 / (T_a lambda_max(Y_g^T Kd^-1 Y_g)) at the start posture;
    # 0: Gamma as given.
    adaptation_time_constant_s: float = num(0.0, "s", "[0, 3600]")
    adapt: bool = flag(True)
    # Feed the target's estimated visual acceleration forward into Xs_r'' (docs/method.md);
    # False uses zero, trading lag for less EKF acceleration noise in the torque.
    desired_acceleration_feedforward: bool = flag(True)
    # Bumpless resume (docs/method.md): S_s_d = S_s(t0) (1 + kappa tau) exp(-kappa tau)
    # instead of eq. (21)'s S_s(t0) exp(-kappa tau), so q_r'' has no step -kappa S_s(t0) at a
    # restart (stereo_vs.control.sliding_mode.smooth_decaying_surface).
    smooth_restart: bool = flag(False)
    # Bumpless resume: the torque blends from the hold torque to the tracking torque over this
    # time after every switch to TRACKING [s] (0: switch at once).
    resume_blend_s: float = num(0.0, "s", "[0, 60]")
    # Reference limits (docs/tuning.md "Reference limits"; 0: none, the faithful law): the
    # joint velocity error S_q = q' - q_r' and q_r'' are clipped per joint, and the integrals
    # of eq. (20) hold while a limit binds (anti-windup at saturation).
    reference_speed_error_limit_rad_s: float = num(0.0, "rad/s", "[0, 1000]")
    reference_acceleration_limit_rad_s2: float = num(0.0, "rad/s^2", "[0, 100000]")
    hold_damping: list[float] = vec((60.0, 60.0, 20.0), "N m s/rad", "[0, 100000]")
    # Stiffness about the posture each hold began in (0: gravity compensation and damping
    # only, which lets the arm sink by the gravity estimate's error).
    hold_stiffness: list[float] = vec((0.0, 0.0, 0.0), "N m/rad", "[0, 1000000]")
    wrist_Kp: list[float] = vec((300.0, 200.0, 60.0), "N m/rad", "[0, 100000]")
    wrist_Ki: list[float] = vec((50.0, 50.0, 10.0), "N m/(rad s)", "[0, 100000]")
    wrist_Kd: list[float] = vec((20.0, 10.0, 3.0), "N m s/rad", "[0, 100000]")


@dataclasses.dataclass
class EstimationConfig:
    ekf_q_jerk: float = num(50.0, "m^2/s^5", "[1e-06, 100000000]")  # white-jerk spectral density
    ekf_pixel_std_px: float = num(0.5, "px", "[0.001, 100]")
    # The EKF's pixel std follows the cameras' noise figure: it uses
    # max(ekf_pixel_std_px, this x cameras.pixel_noise_std_px) (0: ekf_pixel_std_px alone, as
    # before). 5/3 keeps the shipped 0.5 px at the shipped 0.3 px noise (docs/tuning.md).
    ekf_pixel_std_per_noise_px: float = num(5.0 / 3.0, "", "[0, 100]")
    ekf_gate_probability: float = num(0.999, "", "[0.5, 0.999999]")
    # An EKF re-initialised after its gate refused 5 frames in a row (a rig move) keeps its
    # velocity and acceleration estimates (False: restarts at rest; docs/tuning.md,
    # "paper_circle").
    ekf_reinit_keeps_rates: bool = flag(False)
    # A frame the gate refuses is tried once more with this model error added to the pixel
    # noise (in quadrature): a coarse calibration's rays miss each other by a few pixels on a
    # toed-in rig, a rig move's frames by hundreds (docs/tuning.md; 0: no retry).
    ekf_model_error_px: float = num(2.0, "px", "[0, 100]")
    # The end-effector EKF predicts from the encoders; its position offset random walk
    # stands for the error of R_ClB hat times the arm's speed (EncoderModel).
    ekf_encoder_position_random_walk: float = num(1e-4, "m^2/s", "[1e-09, 1]")
    # How far back the EKFs keep (t, x, P) to apply a frame at its capture time; a frame
    # older than this is dropped (estimate_status dropped_count). 0: derived from the
    # cameras, cameras.latency_s + cameras.period_s + 2 controller ticks (controller.py).
    ekf_history_s: float = num(0.0, "s", "[0, 10]")
    # How the end-effector EKF uses the encoders (stereo_vs/control/estimator_step.py,
    # encoder_residual): "driven", they drive its state (p += R_ClB hat dp_B, v = R_ClB hat
    # v_B); "residual", they are a known input and the filter estimates from the frames the
    # motion R_ClB hat times the encoders does not explain; "verified", driven with
    # controller.orientation online (R_ClB hat checked by the Kabsch fit), residual with the
    # prior kept (unverified), for every method alike (docs/tuning.md, "Why the prior R_ClB
    # costs what it costs").
    ekf_encoder_prediction: str = choice("verified", EKF_ENCODER_PREDICTIONS)
    orientation_window: int = num(60, "pairs", "[3, 100000]")  # pairs in the Kabsch window
    orientation_min_spread_m: float = num(0.05, "m", "[0, 10]")
    orientation_residual_jump_m: float = num(0.03, "m", "[0.0001, 10]")
    orientation_jumps_to_restart: int = num(3, "", "[1, 100000]")
    # Pair each capture with the forward kinematics at its capture time, from a history of
    # this long (0: the tick the frame is processed on, the faithful reading).
    orientation_history_s: float = num(0.2, "s", "[0, 10]")
    # The rig-move test (stereo_vs/vision/orientation_step.py): "increment", a pair is
    # suspect when its residual changed by more than orientation_residual_jump_m since the
    # last accepted pair (a calibration error's residual changes smoothly along the path);
    # "absolute", when its residual is above it (the faithful test).
    orientation_jump_test: str = choice("increment", ORIENTATION_JUMP_TESTS)
    # "increment" also suspects a pair whose residual is above this many times the window's
    # residual level (a slow rig move, over many frames).
    orientation_jump_level_ratio: float = num(4.0, "", "(0, 1000]")
    # The window's fit (stereo_vs/vision/affine_fit.py): "affine", p_Cl ~ A p_B + t, whose A
    # the visual Jacobian, the end-effector EKF and the target standoff use in place of R_ClB
    # (it absorbs focal, principal-point and baseline errors; R_ClB is its rotation part);
    # "rotation", the Kabsch rotation (eq. 15, the faithful fit).
    orientation_fit: str = choice("affine", ORIENTATION_FITS)
    # "affine": along a direction the window's pairs spread less than this, A keeps the
    # Kabsch rotation (a planar path does not determine the map off its plane).
    orientation_affine_ridge_m: float = num(0.01, "m", "[0, 10]")


@dataclasses.dataclass
class SupervisorConfig:
    target_lost_after_s: float = num(0.15, "s", "[0.001, 60]")
    marker_lost_after_s: float = num(0.3, "s", "[0.001, 60]")
    # After a loss the target must be measured again for this long before tracking resumes
    # (its estimator restarts at zero velocity; 0: resume on the first frame).
    target_settle_s: float = num(0.0, "s", "[0, 60]")
    # True: hold while a moved rig's orientation is re-estimated (Fig. 6 h); False: keep
    # servoing with the last estimate (the paper's III-F simulation).
    hold_on_rig_moved: bool = flag(True)
    # The longest such hold (0: no limit); then servo with the last estimate until the
    # refit is valid (an arm held still gives the restarted Kabsch window no spread).
    rig_moved_max_hold_s: float = num(0.0, "s", "[0, 3600]")
    # Before the first valid R_ClB fit: IDENTIFYING, a small joint-space excursion of the
    # servoed joints about the start posture with the visual term off, until the Kabsch
    # window holds identify_min_points pairs and fits (stereo_vs/control/identification.py);
    # False: servo with the prior R_ClB from the start (diverges for a prior far off).
    identify_before_first_fit: bool = flag(True)
    identify_min_points: int = num(20, "pairs", "[1, 100000]")
    # No identification after this time (0: no limit): then servo with the prior, as without
    # it (an excursion too small for orientation_min_spread_m cannot hold the arm).
    identify_max_s: float = num(3.0, "s", "[0, 3600]")
    identify_amplitude_deg: list[float] = vec((8.0, 6.0, 10.0), "deg", "[0, 45]")  # per joint
    identify_frequency_hz: list[float] = vec((0.8, 1.0, 1.2), "Hz", "[0, 10]")
    identify_stiffness: list[float] = vec((3000.0, 3000.0, 1000.0), "N m/rad", "[0, 100000]")
    identify_damping: list[float] = vec((300.0, 300.0, 60.0), "N m s/rad", "[0, 10000]")
    # Each joint moves away from its nearer position limit (False: every joint upwards, as
    # before), and stays this far inside its far limit.
    identify_away_from_limits: bool = flag(True)
    identify_limit_clearance_deg: float = num(15.0, "deg", "[0, 90]")
    # The amplitudes are scaled (one factor) so that the marker's path over the Kabsch window
    # spans this many times orientation_min_spread_m (0: the amplitudes as given).
    identify_spread_margin: float = num(1.5, "", "[0, 100]")


@dataclasses.dataclass
class ClassicalConfig:
    """The classical methods (``controller.method`` other than ``paper``; the laws in
    stereo_vs/control/classical.py, docs/tuning.md "Classical methods").

    Every method's visual law gives a velocity / acceleration reference; one computed-torque
    inner loop on the nominal model (the +30 % mass model's Theta_hat(0), no adaptation)
    tracks it: a = qddot_r + Kv (qdot_r - qdot) + Kp (q_r - q). The gains were tuned once,
    on the nominal tx90_circle (seed 1, online orientation), and are the same for every
    scenario and condition.
    """

    Kp: list[float] = vec((400.0, 400.0, 400.0), "1/s^2", "[0, 100000]")  # inner loop
    Kv: list[float] = vec((40.0, 40.0, 40.0), "1/s", "[0, 10000]")  # inner loop
    # Each law's convergence rate lambda: v = v_target + lambda e in its own space.
    lambda_stacked_ibvs: float = num(20.0, "1/s", "(0, 1000]")
    lambda_pbvs: float = num(20.0, "1/s", "(0, 1000]")
    lambda_broyden: float = num(20.0, "1/s", "(0, 1000]")
    lambda_paper_kinematic: float = num(20.0, "1/s", "(0, 1000]")
    # q_r stays within this of q (no wind-up while the torque saturates).
    reference_error_limit_rad: float = num(0.2, "rad", "(0, 3.2]")
    # Damped least squares in the laws' pseudo-inverse (0: Moore-Penrose).
    pinv_damping: float = num(0.0, "", "[0, 1000]")
    # Broyden: the update weight alpha, the smallest joint step between updates, the largest
    # secant residual |dy - J dq| / |J dq| accepted, the probing moves' peak speed and
    # duration per joint.
    broyden_alpha: float = num(0.2, "", "(0, 1]")
    broyden_min_step_rad: float = num(0.03, "rad", "(0, 1]")
    broyden_max_residual_fraction: float = num(0.5, "", "(0, 100]")
    probe_speed_rad_s: float = num(0.4, "rad/s", "(0, 3]")
    probe_duration_s: float = num(0.1, "s", "(0, 2]")


@dataclasses.dataclass
class ControllerConfig:
    # How the element list becomes a System (stereo_vs/controller.py, docs/architecture.md):
    # "fused", one LeafSystem calling every element's step (the default: the same torques bit
    # for bit, cheaper per tick), or "diagram", one LeafSystem per element.
    build: str = choice("fused", CONTROLLER_BUILDS)
    # The visual servoing law: "paper", the adaptive sliding mode on the 3D visual space
    # (eqs. 19-27); or a classical law through the shared computed-torque inner loop
    # (``classical``): "stacked_ibvs", "pbvs", "broyden", or "paper_kinematic" (the 3D
    # visual space with the classical law).
    method: str = choice("paper", CONTROLLER_METHODS)
    # R_ClB hat: "online", the Kabsch estimator (eq. 15); "prior", the prior kept for the
    # whole run (no re-estimation, hence no rig-moved holds either).
    orientation: str = choice("online", ORIENTATION_MODES)
    classical: ClassicalConfig = field(default_factory=ClassicalConfig)
    # At most cameras.period_s; the plant step is at most this.
    period_s: float = num(1e-3, "s", "[0.0001, 0.1]")
    # Joints 4-6 held here (inside the TX90's joint limits).
    q_wrist_deg: list[float] = vec((0.0, -30.0, 0.0), "deg", "[-270, 270]")
    # The end-effector follows the target at this standoff, fixed in the robot base frame
    # (zero: onto the target, the paper's III-F simulation; HRI: above the held cube).
    desired_offset_B: list[float] = vec((0.0, 0.0, 0.0), "m", "[-10, 10]")
    knowledge: KnowledgeConfig = field(default_factory=KnowledgeConfig)
    virtual_camera: VirtualCameraConfig = field(default_factory=VirtualCameraConfig)
    gains: GainsConfig = field(default_factory=GainsConfig)
    estimation: EstimationConfig = field(default_factory=EstimationConfig)
    supervisor: SupervisorConfig = field(default_factory=SupervisorConfig)
    constraints: ConstraintsConfig = field(default_factory=ConstraintsConfig)


@dataclasses.dataclass
class EvaluationConfig:
    """How metrics.json is computed (see docs/metrics.md)."""

    # The steady-state window: the last window_s of the run.
    window_s: float = num(2.0, "s", f"[0.01, {MAX_DURATION_S:g}]")
    # Times of the run's perturbations (recovery metrics per segment); empty: derived by
    # perturbation_times() from the scenario itself (rig moves, a payload gripped mid-run).
    perturbation_times_s: list[float] = vec((), "s", "[0, inf)")
    # Converged: steady RMS task error below this.
    converged_task_error_mm: float = num(10.0, "mm", "[0.001, 1000000]")
    # The recovery test ("stays within twice the steady level") reads the task error's moving
    # RMS over this window, so one noise sample above 2x the RMS is not "unrecovered".
    recovery_smoothing_s: float = num(0.25, "s", f"[0, {MAX_DURATION_S:g}]")
    # Recovered / settled: the (smoothed) task error back within this absolute bound and
    # staying there to the end of the segment, for at least recovered_hold_s.
    recovered_task_error_mm: float = num(5.0, "mm", "[0.001, 1000000]")
    recovered_hold_s: float = num(0.5, "s", f"[0, {MAX_DURATION_S:g}]")


@dataclasses.dataclass
class Scenario:
    name: str = text("defaults", max_length=200)  # a label only, never a path
    description: str = text("Every field at its default: must always build and run.")
    seed: int = num(0, "", "[0, 4294967295]")
    duration_s: float = num(3.0, "s", f"[0.001, {MAX_DURATION_S:g}]")
    log_period_s: float = num(0.01, "s", "[0.0001, 10]")
    robot: RobotConfig = field(default_factory=RobotConfig)
    table: TableConfig = field(default_factory=TableConfig)
    obstacles: list[ObstacleConfig] = items(list)
    target: TargetConfig = field(default_factory=TargetConfig)
    cameras: CamerasConfig = field(default_factory=CamerasConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)


# ---------------------------------------------------------------------------------------------
# Walking the schema.


def _is_section(t) -> bool:
    return isinstance(t, type) and dataclasses.is_dataclass(t)


def _inferred_metadata(f: dataclasses.Field) -> dict:
    """What a field declared without :func:`num` & co. is checked against (finite, any
    range); marked ``inferred`` so that ``tests/test_scenario.py`` asks for a declaration."""
    t, (element, *_) = f.type, (*typing.get_args(f.type), None)
    if t is bool:
        meta = {"kind": "flag", "range": "true or false"}
    elif t in (int, float):
        meta = {"kind": "number", "range": FINITE}
    elif t is str:
        meta = {"kind": "text", "length": 2000}
    elif typing.get_origin(t) is list and _is_section(element):
        meta = {"kind": "items", "min": 0, "max": 100}
    elif typing.get_origin(t) is list and typing.get_origin(element) is list:
        meta = {"kind": "pairs", "range": FINITE}
    elif typing.get_origin(t) is list and element in (int, float):
        meta = {"kind": "vector", "range": FINITE, "length": None}
    else:
        raise TypeError(f"scenario field {f.name}: {t} is not a type the schema checks")
    return {"unit": "", "inferred": True, **meta}


@functools.cache
def _fields(schema: type) -> dict[str, dataclasses.Field]:
    """The dataclass fields of a section, types resolved, each with its declaration."""
    hints = typing.get_type_hints(schema)
    out = {}
    for f in dataclasses.fields(schema):
        f.type = hints[f.name]
        if not f.metadata and not _is_section(f.type):
            f.metadata = types.MappingProxyType(_inferred_metadata(f))
        out[f.name] = f
    return out


def schema_fields(schema: type = None, prefix: str = ""):
    """Every field of the schema as ``(dotted key, dataclasses.Field)``, sections included
    (their fields follow them); the elements of ``items`` lists are ``key[]``."""
    for name, f in _fields(schema or Scenario).items():
        key = f"{prefix}{name}"
        yield key, f
        if _is_section(f.type):
            yield from schema_fields(f.type, key + ".")
        elif f.metadata.get("kind") == "items":
            yield from schema_fields(typing.get_args(f.type)[0], key + "[].")


def _show(value) -> str:
    """The value as the user wrote it, on one line, shortened."""
    if isinstance(value, float) and not math.isfinite(value):
        shown = {math.inf: ".inf", -math.inf: "-.inf"}.get(value, ".nan")
    else:
        shown = repr(value)
    shown = " ".join(shown.split())
    return shown if len(shown) <= 80 else shown[:77] + "..."


def _fail(key: str, value, allowed: str):
    raise ScenarioError(f"{key} = {_show(value)}: must be {allowed}")


def _is_number(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)


def _number_ok(x, f: dataclasses.Field, element_type=None) -> bool:
    t = element_type or f.type
    if not _is_number(x) or (t is int and not float(x).is_integer()):
        return False
    return in_range(float(x), f.metadata["range"])


def _check_typed(obj, key: str = "") -> None:
    """Each field of the (loaded or hand-built) section ``obj`` against its declaration."""
    for name, f in _fields(type(obj)).items():
        k = f"{key}{name}"
        value = getattr(obj, name)
        kind = f.metadata.get("kind")
        if kind is None:  # a section
            if not isinstance(value, f.type):
                _fail(k, value, f"a {f.type.__name__} section")
            _check_typed(value, k + ".")
        elif kind == "number":
            if not _number_ok(value, f):
                _fail(k, value, describe(f))
        elif kind == "vector":
            n, element = f.metadata["length"], typing.get_args(f.type)[0]
            if (not isinstance(value, list) or (n is not None and len(value) != n)
                    or not all(_number_ok(v, f, element) for v in value)):
                _fail(k, value, describe(f))
        elif kind == "pairs":
            if not isinstance(value, list) or not all(
                    isinstance(p, list) and len(p) == 2 and all(_number_ok(v, f, float) for v in p)
                    and p[0] < p[1] for p in value):
                _fail(k, value, describe(f))
        elif kind == "flag":
            if not isinstance(value, bool):
                _fail(k, value, describe(f))
        elif kind == "choice":
            if value not in f.metadata["choices"]:
                _fail(k, value, describe(f))
        elif kind == "text":
            if (not isinstance(value, str) or len(value) > f.metadata["length"]
                    or any(ord(c) < 32 and c not in "\n\t" for c in value)):
                _fail(k, value, describe(f))
        elif kind == "items":
            element = typing.get_args(f.type)[0]
            m = f.metadata
            if (not isinstance(value, list) or not m["min"] <= len(value) <= m["max"]
                    or not all(isinstance(v, element) for v in value)):
                _fail(k, value, describe(f))
            for i, v in enumerate(value):
                _check_typed(v, f"{k}[{i}].")


def _check_raw(value, f: dataclasses.Field | None, t, key: str) -> None:
    """Raw YAML data against the declared type ``t`` (as yaml_load_typed converts it), so an
    unknown key or a wrong type names its dotted key. Ranges are checked after loading."""
    def bad(expected):
        _fail(key, value, expected)

    if _is_section(t):
        if not isinstance(value, dict):
            bad(f"a mapping ({t.__name__} fields: {', '.join(_fields(t))})")
        known = _fields(t)
        for name, sub in value.items():
            sub_key = f"{key}.{name}" if key else str(name)
            if name not in known:
                raise ScenarioError(f"{sub_key} is unknown to the schema; {t.__name__} has: "
                                    f"{', '.join(known)}")
            _check_raw(sub, known[name], known[name].type, sub_key)
        return
    expected = describe(f) if f is not None else t.__name__
    origin = typing.get_origin(t)
    if origin is list:
        if not isinstance(value, list):
            bad(expected)
        (element,) = typing.get_args(t)
        for i, v in enumerate(value):
            _check_raw(v, None if _is_section(element) else f, element, f"{key}[{i}]")
        return
    if t is bool:
        if not (isinstance(value, bool) or value in ("true", "false")):
            bad(expected)
    elif t in (int, float):
        try:
            if isinstance(value, bool) or isinstance(value, (list, dict)) or value is None:
                raise ValueError
            converted = t(value) if isinstance(value, str) else value
            if t is int and isinstance(converted, float) and not converted.is_integer():
                raise ValueError
        except (ValueError, OverflowError):
            bad(expected)
    elif t is str:
        if not isinstance(value, str):
            bad(expected)


# ---------------------------------------------------------------------------------------------
# Checks across fields: what the Diagrams would refuse (or silently run badly) at build time.


def _tx90_limits_deg():
    from stereo_vs.robot import tx90

    return np.degrees(tx90.POSITION_LOWER), np.degrees(tx90.POSITION_UPPER)


@functools.lru_cache(maxsize=1)
def _marker_kinematics():
    """The true TX90 plant (base at the world origin) and its marker frame, built once."""
    from stereo_vs.robot import tx90

    plant = tx90.make_tx90_plant()
    return plant, plant.CreateDefaultContext(), plant.GetFrameByName(tx90.MARKER_FRAME)


def initial_marker_position(s: "Scenario") -> np.ndarray:
    """The end-effector marker's world position [m] at ``robot.q_initial_deg``."""
    from stereo_vs.robot import tx90
    from stereo_vs.station import base_pose

    plant, context, frame = _marker_kinematics()
    plant.SetPositions(context, np.radians(s.robot.q_initial_deg))
    p_B = plant.CalcPointsPositions(context, frame, tx90.p_MarkerFrame_Marker.reshape(3, 1),
                                    plant.world_frame())[:, 0]
    return base_pose(s).multiply(p_B)


def _check_rig_sees(s: "Scenario", camera) -> None:
    """The initial marker and target in front of both true cameras and inside their images,
    then :func:`_check_workspace`."""
    from stereo_vs.station import true_rig
    from stereo_vs.systems.world_motion import TargetMotion, rig_keyframes
    from stereo_vs.trajectories import look_at_rotation, rig_pose
    from stereo_vs.vision.projection import project_points, transform_points

    for k, pose in enumerate(s.cameras.rig_poses):
        try:
            look_at_rotation(pose.position, pose.look_at, pose.roll_deg)
        except ValueError:
            _fail(f"cameras.rig_poses[{k}].look_at", pose.look_at,
                  f"away from position = {pose.position} and not straight above or below it")
    keyframes = rig_keyframes(s.cameras)
    try:
        rig = true_rig(s)
    except ValueError as e:
        raise ScenarioError(f"cameras: the rig is not valid ({e})") from e
    R_WCl, p_WCl = rig_pose(0.0, keyframes)
    target = s.target.kind
    motion = TargetMotion(None, s.target, seed=s.seed)
    p_W = {
        "target": motion.position(0.0),
        "end-effector marker": initial_marker_position(s),
    }
    for what, point in p_W.items():
        p_Cl = transform_points(R_WCl.T, -R_WCl.T @ p_WCl, point)
        p_Cr = transform_points(rig.R_CrCl, rig.p_CrCl, p_Cl)
        for side, p_C, intrinsics in (("left", p_Cl, rig.left), ("right", p_Cr, rig.right)):
            _, valid = project_points(intrinsics, p_C)
            if not valid:
                at = ", ".join(f"{v:.3g}" for v in point)
                source = ("robot.q_initial_deg" if what.startswith("end")
                          else f"target ({target})")
                pose = s.cameras.rig_poses[0]
                raise ScenarioError(
                    f"cameras.rig_poses[0] = (position {pose.position}, look_at {pose.look_at}): "
                    f"must see the initial {what} (at [{at}] m, from {source}) in front of the "
                    f"{side} camera and inside its {intrinsics.width}x{intrinsics.height} image "
                    f"(camera frame [{', '.join(f'{v:.3g}' for v in p_C)}] m)")
    _check_workspace(s, camera, keyframes, motion, p_W["end-effector marker"])


def _check_workspace(s: "Scenario", camera, keyframes, motion, p_W_marker) -> None:
    """The initial marker and the desired point (target + standoff) for the whole run inside
    the virtual camera's workspace box (outside it the visual space is not designed for, and
    beyond its zero-depth planes not defined). Sampled every 10 ms (at most 20000 samples)."""
    from stereo_vs.station import base_pose
    from stereo_vs.trajectories import rig_pose

    v = s.controller.virtual_camera
    lo, hi = np.asarray(v.workspace_min_V), np.asarray(v.workspace_max_V)
    offset_W = base_pose(s).rotation().matrix() @ np.asarray(s.controller.desired_offset_B)
    end = 0.0 if s.target.kind == "sliders" else s.duration_s
    times = np.linspace(0.0, end, int(min(20000, end / 0.01)) + 1)
    for t in times:
        R_WCl, p_WCl = rig_pose(t, keyframes)
        points = {"desired point (target + controller.desired_offset_B)":
                  motion.position(t) + offset_W}
        if t == 0.0:
            points["initial end-effector marker"] = p_W_marker
        for what, p_W in points.items():
            X_V = camera.R_VCl @ (R_WCl.T @ (p_W - p_WCl))
            if not np.all((lo <= X_V) & (X_V <= hi)):
                raise ScenarioError(
                    f"controller.virtual_camera.workspace_min_V, workspace_max_V = "
                    f"{v.workspace_min_V}, {v.workspace_max_V}: must contain the {what}; at "
                    f"t = {t:.2f} s it is at X_V = [{', '.join(f'{x:.3g}' for x in X_V)}] m")


def _check_virtual_camera(s: "Scenario"):
    """The controller's virtual camera (:func:`stereo_vs.controller.virtual_camera`)."""
    v = s.controller.virtual_camera
    lo, hi = np.asarray(v.workspace_min_V), np.asarray(v.workspace_max_V)
    if not np.all(lo < hi):
        _fail("controller.virtual_camera.workspace_max_V", v.workspace_max_V,
              f"above workspace_min_V = {v.workspace_min_V} on every axis")
    from stereo_vs.controller import virtual_camera

    try:
        return virtual_camera(s)  # raises ScenarioError for an unsafe design
    except ScenarioError:
        raise
    except ValueError as e:
        raise ScenarioError(f"controller.virtual_camera: {' '.join(str(e).split())}") from e


def check_cross_fields(s: "Scenario") -> None:
    """The checks that span fields (each field is already in its own range)."""
    c, h = s.cameras, s.controller.period_s
    if h > c.period_s:
        _fail("controller.period_s", h, f"at most cameras.period_s = {c.period_s} s")
    if not c.latency_s + h < c.period_s:
        _fail("cameras.latency_s", c.latency_s,
              f"in [0, cameras.period_s - controller.period_s) = [0, {c.period_s - h:.6g}) s")
    # The visual error's reference dynamics e' = -Kp e (eq. 20) run sampled at period_s:
    # forward-Euler stable for Kp h < 2, well damped below 0.5 (Kp h = 0.94 diverged).
    kp = max(s.controller.gains.Kp)
    if kp * h > 0.5:
        _fail("controller.gains.Kp", s.controller.gains.Kp,
              f"at most 0.5 / controller.period_s = {0.5 / h:.6g} 1/s per axis")
    if s.robot.time_step > h:
        _fail("robot.time_step", s.robot.time_step,
              f"0 (continuous) or at most controller.period_s = {h} s")
    times = [p.time_s for p in c.rig_poses]
    if times != sorted(times):
        _fail("cameras.rig_poses", times, "sorted by time_s")
    if c.kind != "pinhole" and c.end_effector_occlusions:
        _fail("cameras.end_effector_occlusions", c.end_effector_occlusions,
              "empty unless cameras.kind is pinhole")
    if c.kind == "rendered":
        r = c.rendered
        for side in ("left", "right"):
            i = getattr(c, side)
            if i.width * i.height > MAX_RENDERED_PIXELS:
                _fail(f"cameras.{side}.width", i.width,
                      f"such that width x height <= {MAX_RENDERED_PIXELS} px for rendered "
                      f"cameras (height {i.height})")
        from stereo_vs.vision.blob_tracker import hsv_range

        for marker in ("target", "end_effector"):
            low, high = getattr(r, f"{marker}_hsv_low"), getattr(r, f"{marker}_hsv_high")
            try:
                hsv_range(low, high)
            except ValueError as e:
                raise ScenarioError(f"cameras.rendered.{marker}_hsv_low/high = {low}, {high}: "
                                    f"{e}") from e
        if r.max_area_px < r.min_area_px:
            _fail("cameras.rendered.max_area_px", r.max_area_px,
                  f"at least min_area_px = {r.min_area_px}")
    lower, upper = _tx90_limits_deg()
    q = np.asarray(s.robot.q_initial_deg, float)
    if not np.all((lower < q) & (q < upper)):
        _fail("robot.q_initial_deg", s.robot.q_initial_deg,
              f"inside the TX90's joint limits {np.round(lower, 1).tolist()} .. "
              f"{np.round(upper, 1).tolist()} deg")
    q_wrist = np.asarray(s.controller.q_wrist_deg, float)
    if not np.all((lower[3:] < q_wrist) & (q_wrist < upper[3:])):
        _fail("controller.q_wrist_deg", s.controller.q_wrist_deg,
              f"inside the TX90's J4-J6 limits {lower[3:].tolist()} .. {upper[3:].tolist()} deg")
    if s.target.kind == "waypoints":
        wt = [w.time_s for w in s.target.waypoints]
        if not wt:
            _fail("target.waypoints", [], "at least one waypoint with target.kind waypoints")
        if wt != sorted(wt):
            _fail("target.waypoints", wt, "sorted by time_s")
    for k, ob in enumerate(s.obstacles):
        n = OBSTACLE_SIZE_VALUES[ob.shape]
        if len(ob.size) != n:
            _fail(f"obstacles[{k}].size", ob.size, f"{n} values for shape {ob.shape}")
    names = [ob.name for ob in s.obstacles]
    if len(set(names)) != len(names):
        _fail("obstacles", names, "uniquely named")
    if np.linalg.norm(s.controller.knowledge.prior_rotation_axis) < 1e-9:
        _fail("controller.knowledge.prior_rotation_axis",
              s.controller.knowledge.prior_rotation_axis, "a non-zero vector")
    _check_rig_sees(s, _check_virtual_camera(s))


def validate(s: Scenario) -> Scenario:
    """Every field against its declaration, then :func:`check_cross_fields`. Returns ``s``."""
    if not isinstance(s, Scenario):
        raise ScenarioError(f"a scenario must be a Scenario, got {type(s).__name__}")
    _check_typed(s)
    check_cross_fields(s)
    return s


# ---------------------------------------------------------------------------------------------
# Loading.


def _yaml_error(e: yaml.YAMLError, where: str) -> ScenarioError:
    mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
    problem = getattr(e, "problem", None) or str(e)
    at = f":{mark.line + 1}:{mark.column + 1}" if mark is not None else ""
    return ScenarioError(f"{where}{at}: YAML syntax error: {' '.join(str(problem).split())}")


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader (as yaml_load_typed's) that refuses a key given twice in one mapping (YAML
    requires unique keys; PyYAML would silently keep the last)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if isinstance(key, str) and key != "<<":
                if key in seen:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {key!r}", key_node.start_mark)
                seen.add(key)
        return super().construct_mapping(node, deep)


def _parse_yaml(text: str, where: str):
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.YAMLError as e:
        raise _yaml_error(e, where) from e


def _resolve(key: str, item: str) -> tuple[list[str], dataclasses.Field]:
    """The schema field a dotted key names (a leaf: a value or a list, never a section)."""
    parts = key.split(".")
    if not key or not all(parts):
        raise ScenarioError(f"--set {item!r}: the key must be dotted field names, "
                            f"e.g. target.circle.omega=5")
    schema, path = Scenario, ""
    for i, part in enumerate(parts):
        known = _fields(schema)
        if part not in known:
            raise ScenarioError(f"--set {item!r}: {'.'.join(parts[: i + 1])} is unknown to the "
                                f"schema; {schema.__name__} has: {', '.join(known)}")
        f = known[part]
        path = ".".join(parts[: i + 1])
        if i < len(parts) - 1:
            if not _is_section(f.type):
                raise ScenarioError(f"--set {item!r}: {path} is a value, not a section")
            schema = f.type
    if _is_section(f.type):
        raise ScenarioError(f"--set {item!r}: {key} is a section; set one of its fields "
                            f"({', '.join(key + '.' + n for n in _fields(f.type))})")
    return parts, f


def apply_override(scenario: Scenario, item: str) -> Scenario:
    """``dotted.key=value``: a copy of ``scenario`` with exactly that one field set to the
    one YAML value ``value`` (not validated; :func:`load_scenario` validates)."""
    if not isinstance(item, str) or "=" not in item:
        raise ScenarioError(f"override {item!r} must look like dotted.key=value")
    key, value_text = item.split("=", 1)
    parts, f = _resolve(key.strip(), item)
    value_text = value_text.strip()
    value = "" if not value_text else _parse_yaml(value_text, f"--set {item!r}")
    _check_raw(value, f, f.type, ".".join(parts))
    nested = value
    for part in reversed(parts):
        nested = {part: nested}
    try:
        return yaml_load_typed(schema=Scenario, data=yaml.safe_dump(nested), defaults=scenario)
    except (RuntimeError, TypeError, ValueError) as e:
        raise ScenarioError(f"--set {item!r}: {' '.join(str(e).split())}") from e


def scenario_path(name_or_path: str) -> Path:
    """A bundled scenario name (``tx90_circle``) or a path to a YAML file."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") and path.is_file():
        return path
    known = sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))
    if name_or_path in known:
        return SCENARIO_DIR / f"{name_or_path}.yaml"
    raise ScenarioError(f"no scenario {name_or_path!r}; bundled scenarios: {', '.join(known)}")


def _load_file(path: Path) -> Scenario:
    try:
        text_ = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(f"{path}: cannot read the scenario ({e})") from e
    raw = _parse_yaml(text_, str(path))
    if raw is None:
        raise ScenarioError(f"{path}: the file is empty; a scenario is a mapping of its fields")
    if isinstance(raw, dict):  # yaml_load_typed drops root keys starting with "_" (anchors)
        raw = {k: v for k, v in raw.items() if not (isinstance(k, str) and k.startswith("_"))}
    try:
        _check_raw(raw, None, Scenario, "")
    except ScenarioError as e:
        raise ScenarioError(f"{path}: {e}") from e
    try:
        return yaml_load_typed(schema=Scenario, data=text_, defaults=Scenario())
    except (RuntimeError, TypeError, ValueError) as e:
        raise ScenarioError(f"{path}: {' '.join(str(e).split())}") from e


def perturbation_times(scenario: "Scenario") -> list[float]:
    """The perturbation times [s] the metrics judge recovery after: ``evaluation.
    perturbation_times_s`` when given, else derived from the world: every rig pose after
    t = 0 (its start, ``cameras.rig_poses[k].time_s``) and the payload's attach time
    (``robot.payload_attach_time_s`` > 0 with ``robot.payload_kg`` > 0); sorted, unique."""
    explicit = [float(t) for t in scenario.evaluation.perturbation_times_s]
    if explicit:
        return sorted(explicit)
    times = {float(pose.time_s) for pose in scenario.cameras.rig_poses if pose.time_s > 0.0}
    if scenario.robot.payload_kg > 0.0 and scenario.robot.payload_attach_time_s > 0.0:
        times.add(float(scenario.robot.payload_attach_time_s))
    return sorted(times)


def load_scenario(name_or_path: str | None = None, overrides: list[str] | tuple = ()) -> Scenario:
    """Schema defaults <- file (if given) <- each override, then :func:`validate`."""
    scenario = Scenario() if name_or_path is None else _load_file(scenario_path(name_or_path))
    if isinstance(overrides, str):
        raise ScenarioError(f"overrides must be a list of dotted.key=value, got {overrides!r}")
    for item in overrides:
        scenario = apply_override(scenario, item)
    return validate(scenario)


def dump_scenario(scenario: Scenario) -> str:
    """The scenario as YAML text (written next to every run's outputs)."""
    return yaml_dump_typed(scenario)


def bundled_scenarios() -> list[tuple[str, str]]:
    """(name, first line of description) for each YAML in ``diagrams/``."""
    out = []
    for path in sorted(SCENARIO_DIR.glob("*.yaml")):
        s = load_scenario(str(path))
        out.append((path.stem, s.description.strip().splitlines()[0] if s.description else ""))
    return out
