"""The on-line R_Cl^b estimate as a pure step: Kabsch window and rig-move detector.

Paper Section II-E, eq. 15 as corrected (docs/method.md): the fit is
:func:`stereo_vs.vision.kabsch.kabsch_R_ClB`; this module holds the sliding window of
(p_B, p_Cl) pairs and the "the rig moved" detector. The rules are documented on
:class:`~stereo_vs.systems.orientation_estimator.OrientationEstimator`, its Drake shell.

``record_kinematics(params, state, now, p_B)`` (every tick) keeps a short history of p_B;
``step(params, state, p_B, p_Cl, triangulation_status)`` writes the new state into ``state``
(the caller's copy) and returns it; the outputs ``R_ClB`` and ``orientation_status`` are
state entries. No pydrake.

Two improvements beside the faithful detector (issue 11 item 3; docs/architecture.md,
"Orientation estimate"; ``history_size=0, jump_test="absolute"`` is the faithful one):

- ``history_size`` > 0: each capture is paired with p_B *at its capture time*, interpolated
  in the history, instead of the p_B of the tick the frame is processed on (capture time +
  latency + one tick later: at 0.75 m/s and 25 ms latency that is a 19 mm mismatch, which
  biases R_ClB by several degrees).
- ``jump_test = "increment"``: a pair whose residual is above ``residual_jump_m`` is suspect
  only when also (a) the *change* of its residual since the last accepted pair,
  ``|R_ClB (p_B - p_B,last) - (p_Cl - p_Cl,last)|``, is above ``residual_jump_m``, or (b) its
  residual is above ``jump_level_ratio`` times the window's residual level (the larger of the
  fit's RMS residual and the RMS of the accepted pairs' residuals against the fit before
  them: their mean, then an exponential average over ``window_size`` pairs, kept across
  restarts). ``"absolute"`` (the faithful test) judges the residual alone. A calibration
  error (focal length, principal point, baseline) makes the map from p_B to p_Cl affine, not
  rigid (a common focal error stretches the triangulated depths), and a planar path cannot
  identify an affine map, so the rigid fit keeps a systematic residual (44 mm RMS at a 30 %
  focal error on tx90_circle, about half a 10 deg rig move's jump) that changes smoothly
  along the path. A sudden move shifts every later residual at once against the last pair
  taken before it (a); a slow move, over many frames, shows in (b) once it is large against
  the calibration's level.

A third, ``fit = "affine"`` (``"rotation"``, eq. 15, is the faithful one): the window is fitted
by :func:`stereo_vs.vision.affine_fit.fit_affine_ClB`, ``p_Cl ~ A_ClB p_B + p_ClB``, which
absorbs the calibration error, and the residuals of both rig-move tests are the affine map's.
The state ``A_ClB`` is the map the controller uses in place of R_ClB (the visual Jacobian,
the end-effector EKF's prediction, the target's standoff); ``R_ClB`` is its rotation part
(:func:`~stereo_vs.vision.affine_fit.rotation_part`). With ``"rotation"`` both are the Kabsch
rotation.
"""

from __future__ import annotations

import dataclasses
import enum

import numpy as np

from stereo_vs.vision import affine_fit, kabsch, projection


class OrientationReason(enum.IntEnum):
    """``orientation_status[REASON]``: what the last update did (or why it could not fit)."""

    OK = 0  # the window was refitted and the fit was accepted
    NO_DATA = 1  # no valid pair has arrived yet
    TOO_FEW_POINTS = 2  # fewer than ``min_points`` pairs in the window: estimate kept
    DEGENERATE = 3  # the window does not span a plane (kabsch refused): estimate kept
    JUMP_SUSPECTED = 4  # the new pair disagrees with the fit; set aside, counting
    RESTARTED = 5  # ``jumps_to_restart`` disagreeing pairs in a row: window restarted


# Layout of the ``orientation_status`` state / port.
STATUS_VALID, STATUS_RESIDUAL_RMS_M, STATUS_POINTS, STATUS_RESTARTS, STATUS_REASON = range(5)
STATUS_SIZE = 5

# Layout of the bookkeeping state group.
(_COUNT, _HEAD, _LAST_CAPTURE_TIME, _N_SUSPECTS, _RESTARTS, _HISTORY_HEAD, _LEVEL_MS,
 _LEVEL_N) = range(8)
_BOOK_SIZE = 8
_NEVER = -1.0  # capture times are >= 0, so any real capture is newer than this
_PAIR = 6  # one row of the window: [p_B (3), p_Cl (3)]
_SAMPLE = 4  # one row of the history: [time (s), p_B (3)]

#: The rig-move tests (module docstring).
JUMP_TESTS = ("absolute", "increment")
#: The window fits (module docstring).
FITS = ("rotation", "affine")

#: The state groups, in the order a Drake shell declares them.
STATE_GROUPS = ("window", "suspects", "book", "R_ClB", "p_ClB", "orientation_status",
                "history", "A_ClB")


@dataclasses.dataclass(frozen=True, eq=False)
class OrientationParams:
    """Window and detector constants (documented on ``OrientationEstimator``)."""

    window_size: int = 30
    min_spread_m: float = 0.02
    residual_jump_m: float = 0.02
    jumps_to_restart: int = 3
    prior_R_ClB: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(3))
    min_points: int = 6
    history_size: int = 0  # ticks of p_B history (0: pair with the current tick's p_B)
    jump_test: str = "absolute"  # one of JUMP_TESTS (module docstring)
    jump_level_ratio: float = 4.0  # "increment": the absolute test's floor over the level
    fit: str = "rotation"  # one of FITS (module docstring)
    affine_ridge_m: float = 0.01  # "affine": the spread below which the rotation is kept [m]

    def __post_init__(self):
        if int(self.min_points) != self.min_points or self.min_points < 3:
            raise ValueError(f"min_points must be an integer >= 3, got {self.min_points}")
        if int(self.window_size) != self.window_size or self.window_size < self.min_points:
            raise ValueError(
                f"window_size must be an integer >= min_points, got {self.window_size}")
        if int(self.jumps_to_restart) != self.jumps_to_restart or self.jumps_to_restart < 1:
            raise ValueError(
                f"jumps_to_restart must be an integer >= 1, got {self.jumps_to_restart}")
        if not self.residual_jump_m > 0.0:
            raise ValueError(f"residual_jump_m must be > 0, got {self.residual_jump_m}")
        prior = np.eye(3) if self.prior_R_ClB is None else self.prior_R_ClB
        prior = projection.require_rotation(np.asarray(prior, float).reshape(3, 3),
                                            "prior_R_ClB")
        object.__setattr__(self, "prior_R_ClB", prior)
        if int(self.history_size) != self.history_size or self.history_size < 0:
            raise ValueError(f"history_size must be an integer >= 0, got {self.history_size}")
        if not self.jump_level_ratio > 0.0:
            raise ValueError(f"jump_level_ratio must be > 0, got {self.jump_level_ratio}")
        if self.fit not in FITS:
            raise ValueError(f"fit must be one of {FITS}, got {self.fit!r}")
        if not self.affine_ridge_m >= 0.0:
            raise ValueError(f"affine_ridge_m must be >= 0, got {self.affine_ridge_m}")
        if self.jump_test not in JUMP_TESTS:
            raise ValueError(f"jump_test must be one of {JUMP_TESTS}, got {self.jump_test!r}")
        for name in ("window_size", "min_points", "jumps_to_restart", "history_size"):
            object.__setattr__(self, name, int(getattr(self, name)))


def initial_state(p: OrientationParams) -> dict[str, np.ndarray]:
    """The state groups (:data:`STATE_GROUPS`): the prior, no data."""
    book = np.zeros(_BOOK_SIZE)
    book[_LAST_CAPTURE_TIME] = _NEVER
    status = np.zeros(STATUS_SIZE)
    status[STATUS_REASON] = OrientationReason.NO_DATA
    return {"window": np.zeros(p.window_size * _PAIR),
            "suspects": np.zeros(p.jumps_to_restart * _PAIR), "book": book,
            "R_ClB": p.prior_R_ClB.reshape(9).copy(), "p_ClB": np.zeros(3),
            "orientation_status": status, "history": _initial_history(p),
            "A_ClB": p.prior_R_ClB.reshape(9).copy()}


def _initial_history(p: OrientationParams) -> np.ndarray:
    history = np.zeros((max(p.history_size, 1), _SAMPLE))
    history[:, 0] = _NEVER
    return history.reshape(-1)


def record_kinematics(p: OrientationParams, state: dict, now: float, p_B) -> dict:
    """Every tick: keeps (now, p_B) in the history ring (when ``history_size`` > 0)."""
    if p.history_size > 0:
        book = state["book"]
        history = state["history"].reshape(-1, _SAMPLE)
        head = int(book[_HISTORY_HEAD])
        history[head, 0] = now
        history[head, 1:] = p_B
        book[_HISTORY_HEAD] = (head + 1) % p.history_size
    return state


def p_B_at(p: OrientationParams, state: dict, t: float, p_B_now) -> np.ndarray:
    """p_B at time ``t`` [s], linearly interpolated in the history; clamped to the oldest
    (newest) sample before (after) it; ``p_B_now`` when there is no history."""
    history = state["history"].reshape(-1, _SAMPLE)
    if p.history_size == 0:
        return np.asarray(p_B_now, float)
    head = int(state["book"][_HISTORY_HEAD])
    ordered = np.roll(history, -head, axis=0)  # oldest first
    ordered = ordered[ordered[:, 0] > _NEVER]
    if ordered.shape[0] == 0:
        return np.asarray(p_B_now, float)
    times = ordered[:, 0]
    return np.array([np.interp(t, times, ordered[:, 1 + k]) for k in range(3)])


def is_new_pair(state, triangulation_status) -> bool:
    """True when the triangulation is valid and its capture time newer than the last used."""
    valid, _, capture_time = triangulation_status
    return valid >= 0.5 and capture_time > state["book"][_LAST_CAPTURE_TIME]


def step(p: OrientationParams, state: dict, p_B, p_Cl, triangulation_status) -> dict:
    """Takes the pair (p_B, p_Cl) if it is new (:func:`is_new_pair`) and finite, checks it
    against the current fit, and refits or restarts the window. With ``history_size`` > 0,
    ``p_B`` (this tick's) is replaced by :func:`p_B_at` the capture time."""
    if not is_new_pair(state, triangulation_status):
        return state  # Nothing new: the state is left as it is.
    p_B = p_B_at(p, state, float(triangulation_status[2]), p_B)
    pair = np.concatenate([p_B, p_Cl])
    if not np.all(np.isfinite(pair)):
        return state
    book, status = state["book"], state["orientation_status"]
    window = state["window"].reshape(-1, _PAIR)
    book[_LAST_CAPTURE_TIME] = triangulation_status[2]

    fit_ok = bool(status[STATUS_VALID] > 0.5)
    residual_m = 0.0
    A_ClB = state["A_ClB"].reshape(3, 3)  # the fit's map (R_ClB for the rotation fit)
    if fit_ok and p.fit == "affine":
        residual_m = affine_fit.affine_residuals(A_ClB, state["p_ClB"], pair[:3], pair[3:])
    elif fit_ok:
        fit = kabsch.KabschResult(
            R_ClB=state["R_ClB"].reshape(3, 3), p_ClB=state["p_ClB"].copy(),
            residual_rms_m=float(status[STATUS_RESIDUAL_RMS_M]), singular_values=np.zeros(3),
            ok=True, reason="")
        residual_m = float(kabsch.point_residual(fit, pair[:3], pair[3:]))
    suspect = fit_ok and residual_m > p.residual_jump_m
    if suspect and p.jump_test == "increment" and book[_COUNT] > 0:
        last = window[int(book[_HEAD] - 1) % p.window_size]
        level = max(float(np.sqrt(book[_LEVEL_MS])), float(status[STATUS_RESIDUAL_RMS_M]))
        suspect = (increment_residual(A_ClB, pair, last) > p.residual_jump_m
                   or residual_m > p.jump_level_ratio * level)
    if suspect:
        suspects = state["suspects"].reshape(-1, _PAIR)
        n = int(book[_N_SUSPECTS])
        suspects[n] = pair
        n += 1
        if n < p.jumps_to_restart:
            book[_N_SUSPECTS] = n
            status[STATUS_REASON] = OrientationReason.JUMP_SUSPECTED
        else:  # The rig moved: restart the window from the disagreeing pairs.
            window[:] = 0.0
            window[:n] = suspects[:n]
            book[_COUNT], book[_HEAD], book[_N_SUSPECTS] = n, n % p.window_size, 0
            book[_RESTARTS] += 1
            status[STATUS_VALID] = 0.0
            status[STATUS_RESIDUAL_RMS_M] = 0.0
            status[STATUS_REASON] = OrientationReason.RESTARTED
            _refit(p, state, window)
            if status[STATUS_REASON] != OrientationReason.OK:
                status[STATUS_REASON] = OrientationReason.RESTARTED
    else:
        book[_N_SUSPECTS] = 0
        if fit_ok:  # the residual level, kept across restarts (the calibration is)
            book[_LEVEL_N] = min(book[_LEVEL_N] + 1.0, p.window_size)
            book[_LEVEL_MS] += (residual_m**2 - book[_LEVEL_MS]) / book[_LEVEL_N]
        window[int(book[_HEAD])] = pair
        book[_HEAD] = (book[_HEAD] + 1) % p.window_size
        book[_COUNT] = min(book[_COUNT] + 1, p.window_size)
        _refit(p, state, window)
    status[STATUS_POINTS] = book[_COUNT]
    status[STATUS_RESTARTS] = book[_RESTARTS]
    return state


def increment_residual(R_ClB, pair, last) -> float:
    """``|R_ClB (p_B - p_B,last) - (p_Cl - p_Cl,last)|`` [m]: how much the fit's residual
    changed between the pair ``last`` and ``pair`` (rows [p_B, p_Cl]); ``R_ClB`` is the fit's
    map (A_ClB for the affine fit)."""
    d = np.asarray(pair, float) - np.asarray(last, float)
    return float(np.linalg.norm(np.asarray(R_ClB) @ d[:3] - d[3:]))


def _refit(p, state, window):
    """Refits eq. 15 (or the affine map) on the filled rows; updates the status and the
    estimate in place."""
    status = state["orientation_status"]
    count = int(state["book"][_COUNT])
    if count < p.min_points:
        status[STATUS_REASON] = OrientationReason.TOO_FEW_POINTS
        return
    rows = window[:count]
    if p.fit == "affine":
        result = affine_fit.fit_affine_ClB(rows[:, :3], rows[:, 3:], p.min_spread_m,
                                           p.affine_ridge_m)
    else:
        result = kabsch.kabsch_R_ClB(rows[:, :3], rows[:, 3:], min_spread_m=p.min_spread_m)
    if not result.ok:
        status[STATUS_REASON] = OrientationReason.DEGENERATE
        return
    state["R_ClB"][:] = np.asarray(result.R_ClB).reshape(9)
    A_ClB = result.A_ClB if p.fit == "affine" else result.R_ClB
    state["A_ClB"][:] = np.asarray(A_ClB).reshape(9)
    state["p_ClB"][:] = result.p_ClB
    status[STATUS_VALID] = 1.0
    status[STATUS_RESIDUAL_RMS_M] = result.residual_rms_m
    status[STATUS_REASON] = OrientationReason.OK
