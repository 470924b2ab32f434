"""Motor current and position to actuation torque T_a and actuator angle θ_a (docs/model.md §2).

Pure functions on numpy arrays with keyword-only options (no I/O, no state), so that ingest,
calibrate, the estimator and a notebook all use the same arithmetic:

* :func:`lowpass` — zero-phase Butterworth low-pass: scipy's ``butter(..., output="sos")`` +
  ``sosfiltfilt``, computed in numpy by :mod:`softcontact.signal.zerophase` (importing
  ``scipy.signal`` would cost more than filtering a long log). Samples need not be exactly
  uniform: when the intervals vary by more than 1 % of their median, the signal is linearly
  resampled onto a uniform grid at the median interval, filtered there, and interpolated
  back to the original instants. (Filtering the raw samples as if they were uniform would
  stretch the filter's response across jitter and gaps; resampling costs two ``np.interp``
  passes.) Logs shorter than the filter's default
  pad length are filtered with a shorter pad; a cutoff at or above the Nyquist frequency
  leaves the signal as it is (there is nothing above it to remove).
* :func:`velocity` — dθ/dt by second-order finite differences on the actual instants.
* :func:`motion_direction` — +1 closing, −1 opening, 0 at rest: a dead band
  |θ̇_a| ≤ ``rest_velocity_rad_s`` with hysteresis (motion starts above the threshold and ends
  below ``release_fraction`` × threshold), so noise at rest does not flicker the sign.
* :func:`actuation_torque_nmm` — T_a = N·η·k_M·(i − i_f·sgn(φ̇))·(r_1/r_s) in N·mm
  (k_M in mN·m/A = N·mm/A; sgn(φ̇) is the motion direction, 0 at rest); the gain
  N·η·k_M·(r_1/r_s) is :func:`torque_gain_nmm_per_a`, the one place it is written (the
  estimator, calibrate and the simulator's sensor use it too).
* :func:`rest_motor_position` and :func:`actuator_angle_rad` —
  θ_a = ((φ − φ_rest)/N)·(r_s/r_1), φ_rest the mean filtered motor angle over the initial rest:
  the first ``rest_window_s`` seconds, cut short where motion starts (a log that starts in
  motion uses its first sample).
* :func:`actuation_arrays` / :func:`actuation_table` — all of the above for one finger's log,
  giving the columns of :data:`softcontact.schema.SAMPLES`.

Sign convention: positive current drives the finger closed and the motor angle grows as it
closes (docs/formats.md: signed current and position; the same sign for both).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING

import numpy as np

from softcontact.errors import InputError
from softcontact.signal.zerophase import butter_lowpass_sos, sosfiltfilt

if TYPE_CHECKING:
    import pandas as pd

    from softcontact.config import PipelineConfig

__all__ = [
    "actuation_arrays",
    "actuation_table",
    "actuation_torque_nmm",
    "actuator_angle_rad",
    "lowpass",
    "motion_direction",
    "rest_motor_position",
    "torque_gain_nmm_per_a",
    "velocity",
]

#: Relative spread of sample intervals below which a log counts as uniformly sampled.
UNIFORM_TOLERANCE = 0.01
#: Logs at least this long filter current and position in two threads.
_THREADED_MIN = 200_000


def _filtfilt(sos: np.ndarray, x: np.ndarray) -> np.ndarray:
    n = len(x)
    default = 3 * (2 * len(sos) + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum())))
    return sosfiltfilt(sos, x, padlen=min(default, n - 1))


def lowpass(
    x: np.ndarray,
    *,
    t_s: np.ndarray | None = None,
    fs_hz: float | None = None,
    cutoff_hz: float,
    order: int = 2,
) -> np.ndarray:
    """Zero-phase Butterworth low-pass of a sampled signal.

    Parameters
    ----------
    x : numpy.ndarray, shape (n,)
        The signal (any unit; returned in the same unit).
    t_s : numpy.ndarray, shape (n,), optional
        Sample instants (s), strictly increasing. Give this or ``fs_hz``.
    fs_hz : float, optional
        Sampling rate (Hz) of a uniformly sampled ``x``.
    cutoff_hz : float
        −3 dB frequency of the forward pass (the zero-phase result has −6 dB there).
    order : int
        Butterworth order of each pass.

    Returns
    -------
    numpy.ndarray of float64, shape (n,)
    """
    x = np.asarray(x, dtype=np.float64)
    n = len(x)
    if n < 3:
        return x.copy()
    uniform = True
    if fs_hz is None:
        if t_s is None:
            raise ValueError("give t_s or fs_hz")
        t = np.asarray(t_s, dtype=np.float64)
        dt_all = np.diff(t)
        dt = float(np.median(dt_all))
        if not dt > 0:
            raise ValueError("sample instants must increase")
        fs_hz = 1.0 / dt
        uniform = float(np.max(np.abs(dt_all - dt))) <= UNIFORM_TOLERANCE * dt
        del dt_all
    if cutoff_hz >= 0.5 * fs_hz:
        return x.copy()
    sos = butter_lowpass_sos(order, cutoff_hz, fs_hz)
    if uniform:
        return _filtfilt(sos, x)
    dt = 1.0 / fs_hz
    m = int(np.ceil((t[-1] - t[0]) / dt)) + 1
    if m > 4 * n + 16:  # pathological spacing: filter the samples on the median interval
        return _filtfilt(sos, x)
    grid = t[0] + dt * np.arange(m)
    y = _filtfilt(sos, np.interp(grid, t, x))
    return np.interp(t, grid, y)


def velocity(x: np.ndarray, *, t_s: np.ndarray) -> np.ndarray:
    """Time derivative dx/dt (unit of x per s) by second-order differences, shape (n,)."""
    x = np.asarray(x, dtype=np.float64)
    if len(x) < 2:
        return np.zeros_like(x)
    t = np.asarray(t_s, dtype=np.float64)
    # Central differences (x[i+1] − x[i−1]) / (t[i+1] − t[i−1]) inside, one-sided at the
    # ends: np.gradient's non-uniform formula costs several times more on long logs and
    # the signal is already low-passed.
    out = np.empty_like(x)
    inner = np.subtract(x[2:], x[:-2], out=out[1:-1])  # in place: one temporary fewer
    np.divide(inner, t[2:] - t[:-2], out=inner)
    out[0] = (x[1] - x[0]) / (t[1] - t[0])
    out[-1] = (x[-1] - x[-2]) / (t[-1] - t[-2])
    return out


def motion_direction(
    velocity_rad_s: np.ndarray, *, rest_velocity_rad_s: float, release_fraction: float = 0.5
) -> np.ndarray:
    """Direction of motion with a dead band and hysteresis (a Schmitt trigger), vectorised.

    Parameters
    ----------
    velocity_rad_s : numpy.ndarray, shape (n,)
        dθ_a/dt (rad/s).
    rest_velocity_rad_s : float
        Motion starts when |θ̇_a| exceeds this.
    release_fraction : float
        Motion ends when |θ̇_a| falls to ``release_fraction × rest_velocity_rad_s`` or below
        (0 < fraction ≤ 1; 1 means no hysteresis).

    Returns
    -------
    numpy.ndarray of int8, shape (n,)
        +1 closing, −1 opening, 0 at rest. The log is taken to start at rest.
    """
    v = np.asarray(velocity_rad_s, dtype=np.float64)
    n = len(v)
    hi = float(rest_velocity_rad_s)
    lo = hi * float(release_fraction)
    closing, opening = v > hi, v < -hi
    rest = v <= lo
    rest &= v >= -lo  # |v| <= lo without a float temporary (NaN: neither)
    code = closing.view(np.int8) - opening.view(np.int8)
    code[rest] = 0
    if n == 0:
        return code
    decided = closing | opening
    decided |= rest
    decided[0] = True  # the log starts at rest (code 0 unless it starts moving)
    # The state of each sample: the code of the last decided sample at or before it.
    idx = np.arange(n, dtype=np.int32 if n < 2**31 else np.int64)
    idx *= decided
    np.maximum.accumulate(idx, out=idx)
    out = code.take(idx)
    # A kept state must agree with the sign of the velocity (a jump across the dead band).
    flip = (out > 0) & (v < 0)
    flip |= (out < 0) & (v > 0)
    flip &= ~decided
    out[flip] = 0
    return out


def torque_gain_nmm_per_a(
    *,
    gear_ratio: float,
    efficiency: float,
    torque_constant_mnm_per_a: float,
    r1_mm: float,
    spool_radius_mm: float,
) -> float:
    """The current-to-torque gain dT_a/di = N·η·k_M·(r_1/r_s), N·mm per A of motor current
    (docs/model.md §2)."""
    return gear_ratio * efficiency * torque_constant_mnm_per_a * (r1_mm / spool_radius_mm)


def actuation_torque_nmm(
    current_a: np.ndarray,
    direction: np.ndarray,
    *,
    gear_ratio: float,
    efficiency: float,
    torque_constant_mnm_per_a: float,
    friction_current_a: float,
    r1_mm: float,
    spool_radius_mm: float,
    friction_current_opening_a: float | None = None,
) -> np.ndarray:
    """Actuation torque T_a = N·η·k_M·(i − i_f·sgn(φ̇))·(r_1/r_s) in N·mm (docs/model.md §2).

    The friction current may differ by direction: ``friction_current_a`` while the motor
    turns forward (closing), ``friction_current_opening_a`` (default: the same) backward.

    Parameters
    ----------
    current_a : numpy.ndarray, shape (n,)
        Motor current (A), filtered.
    direction : numpy.ndarray of int, shape (n,)
        sgn(φ̇): +1, −1 or 0 (rest: no friction term).
    gear_ratio, efficiency, torque_constant_mnm_per_a, friction_current_a : float
        N, η, k_M (mN·m/A, i.e. N·mm/A), i_f (A) while closing.
    friction_current_opening_a : float or None
        i_f (A) while opening; None: ``friction_current_a``.
    r1_mm, spool_radius_mm : float
        MCP moment arm r_1 and spool radius r_s (mm).

    Returns
    -------
    numpy.ndarray of float64, shape (n,)
    """
    gain = torque_gain_nmm_per_a(
        gear_ratio=gear_ratio,
        efficiency=efficiency,
        torque_constant_mnm_per_a=torque_constant_mnm_per_a,
        r1_mm=r1_mm,
        spool_radius_mm=spool_radius_mm,
    )
    i = np.asarray(current_a, dtype=np.float64)
    d = np.asarray(direction, dtype=np.float64)
    i_open = friction_current_opening_a
    if i_open is None:
        i_open = friction_current_a
    if i_open == friction_current_a:
        # gain·(i − i_f·d), computed in one new array (d is ours only if it was converted).
        out = np.multiply(d, friction_current_a, out=None if d is direction else d)
        np.subtract(i, out, out=out)
        return np.multiply(out, gain, out=out)
    return gain * (i - np.where(d > 0, friction_current_a, i_open) * d)


def actuator_angle_rad(
    motor_position_rad: np.ndarray,
    *,
    rest_motor_position_rad: float,
    gear_ratio: float,
    r1_mm: float,
    spool_radius_mm: float,
) -> np.ndarray:
    """Actuator angle θ_a = ((φ − φ_rest)/N)·(r_s/r_1) in rad, shape (n,) (docs/model.md §2)."""
    phi = np.asarray(motor_position_rad, dtype=np.float64)
    return (phi - rest_motor_position_rad) * (spool_radius_mm / (gear_ratio * r1_mm))


def rest_motor_position(
    motor_position_rad: np.ndarray,
    *,
    t_s: np.ndarray,
    direction: np.ndarray,
    rest_window_s: float,
) -> float:
    """φ_rest: mean motor angle (rad) over the initial rest.

    The rest is the first ``rest_window_s`` seconds of the log, cut short at the first sample
    in motion (``direction != 0``); at least the first sample.
    """
    phi = np.asarray(motor_position_rad, dtype=np.float64)
    t = np.asarray(t_s, dtype=np.float64)
    if len(phi) == 0:
        raise InputError("no samples: the rest position is undefined")
    end = int(np.searchsorted(t, t[0] + rest_window_s, side="right"))
    moving = np.asarray(direction)[:end] != 0  # only the window: motion after it is moot
    if moving.any():
        end = int(np.argmax(moving))
    return float(np.mean(phi[: max(end, 1)]))


def _lowpass_pair(a: np.ndarray, b: np.ndarray, filt: dict) -> tuple[np.ndarray, np.ndarray]:
    """:func:`lowpass` of two signals; side by side in two threads on long logs (the
    filter's matrix products release the GIL)."""
    if len(a) < _THREADED_MIN:
        return lowpass(a, **filt), lowpass(b, **filt)
    with ThreadPoolExecutor(1) as pool:
        fb = pool.submit(lowpass, b, **filt)
        fa = lowpass(a, **filt)
        return fa, fb.result()


def actuation_arrays(
    t_s: np.ndarray,
    current_a: np.ndarray,
    motor_position_rad: np.ndarray,
    cfg: PipelineConfig,
    *,
    rest_motor_position_rad: float | None = None,
    median_step_s: float | None = None,
) -> dict[str, np.ndarray]:
    """The derived SAMPLES columns of one finger's log.

    Parameters
    ----------
    t_s, current_a, motor_position_rad : numpy.ndarray of float64, shape (n,)
        Time (s, strictly increasing), motor current (A), motor shaft angle (rad), finite.
    cfg : PipelineConfig
        ``cfg.ingest`` (filter, rest detection), ``cfg.actuator``, ``cfg.finger`` (r_1).
    rest_motor_position_rad : float or None
        φ_rest when it is known from elsewhere (a stream whose initial rest has scrolled
        out of the samples given); None: from the initial rest of these samples.
    median_step_s : float or None
        The median interval of ``t_s`` (s) when the caller has it (validation computes
        it); None: computed here.

    Returns
    -------
    dict of numpy.ndarray, shape (n,)
        ``ta_nmm``, ``theta_a_rad``, ``theta_a_velocity_rad_s`` (float64) and ``direction``
        (int8).

    Raises
    ------
    InputError
        Fewer than 2 samples, non-finite values or non-increasing time.
    """
    t = np.asarray(t_s, dtype=np.float64)
    n = len(t)
    if n < 2:
        raise InputError(f"{n} samples: at least 2 are needed")
    for name, arr in (
        ("t_s", t),
        ("current_a", current_a),
        ("motor_position_rad", motor_position_rad),
    ):
        finite = np.isfinite(arr)
        if not finite.all():
            raise InputError(f"sample {int(np.argmin(finite))}: {name} is not finite")
    steps = np.diff(t)
    lo, hi = float(steps.min()), float(steps.max())
    if not lo > 0:
        raise InputError(f"sample {int(np.argmin(steps > 0)) + 1}: time does not increase")
    dt = float(np.median(steps)) if median_step_s is None else float(median_step_s)
    del steps
    # max |step − dt| from the extreme steps (no temporary the size of the log).
    uniform = max(hi - dt, dt - lo) <= UNIFORM_TOLERANCE * dt
    ing, act = cfg.ingest, cfg.actuator
    r1 = cfg.finger.joints[0].moment_arm_mm
    geo = {"gear_ratio": act.gear_ratio, "r1_mm": r1, "spool_radius_mm": act.spool_radius_mm}
    # The uniformity test of lowpass, done once here for both signals.
    filt = {
        "cutoff_hz": ing.filter_cutoff_hz,
        "order": ing.filter_order,
        **({"fs_hz": 1.0 / dt} if uniform else {"t_s": t}),
    }
    phi_f, current_f = _lowpass_pair(motor_position_rad, current_a, filt)
    theta = actuator_angle_rad(phi_f, rest_motor_position_rad=0.0, **geo)
    vel = velocity(theta, t_s=t)
    direction = motion_direction(vel, rest_velocity_rad_s=ing.rest_velocity_rad_s)
    phi_rest = rest_motor_position_rad
    if phi_rest is None:
        phi_rest = rest_motor_position(
            phi_f, t_s=t, direction=direction, rest_window_s=ing.rest_window_s
        )
    theta -= phi_rest * (act.spool_radius_mm / (act.gear_ratio * r1))
    del phi_f
    ta = actuation_torque_nmm(
        current_f,
        direction,
        efficiency=act.efficiency,
        torque_constant_mnm_per_a=act.torque_constant_mnm_per_a,
        friction_current_a=act.friction_current_a,
        friction_current_opening_a=act.opening_friction_current_a,
        gear_ratio=act.gear_ratio,
        r1_mm=r1,
        spool_radius_mm=act.spool_radius_mm,
    )
    return {
        "ta_nmm": ta,
        "theta_a_rad": theta,
        "theta_a_velocity_rad_s": vel,
        "direction": direction,
    }


def _repeat(value: str, n: int):
    import pyarrow as pa

    return pa.chunked_array([pa.array([value], pa.string()).take(np.zeros(n, np.int32))])


def actuation_table(df: pd.DataFrame, cfg: PipelineConfig) -> pd.DataFrame:
    """One finger's canonical samples → the SAMPLES table (:data:`softcontact.schema.SAMPLES`).

    Parameters
    ----------
    df : pandas.DataFrame
        Columns ``finger``, ``t_s``, ``current_a``, ``motor_position_rad`` of one finger
        (``log_id`` may be present and is dropped), sorted by strictly increasing time, finite.
        Without a ``finger`` column the pipeline's default finger is used.
    cfg : PipelineConfig

    Returns
    -------
    pandas.DataFrame
        The SAMPLES columns but ``log_id``: ``finger, t_s, current_a, motor_position_rad,
        ta_nmm, theta_a_rad, theta_a_velocity_rad_s, direction``; current and position as
        given (unfiltered).

    Raises
    ------
    InputError
        Several fingers, missing columns, or samples :func:`actuation_arrays` rejects.
    """
    import pandas as pd

    for col in ("t_s", "current_a", "motor_position_rad"):
        if col not in df.columns:
            raise InputError(f"actuation_table: missing column {col!r}")
    if "finger" in df.columns:
        fingers = pd.unique(df["finger"])
        if len(fingers) > 1:
            raise InputError(f"actuation_table: one finger at a time, got {len(fingers)}")
        finger = str(fingers[0]) if len(fingers) else cfg.finger.name
    else:
        finger = cfg.finger.name
    t = df["t_s"].to_numpy(dtype=np.float64)
    cur = df["current_a"].to_numpy(dtype=np.float64)
    pos = df["motor_position_rad"].to_numpy(dtype=np.float64)
    derived = actuation_arrays(t, cur, pos, cfg)
    out = pd.DataFrame(
        {
            "finger": pd.Series(pd.arrays.ArrowStringArray(_repeat(finger, len(t)))),
            "t_s": t,
            "current_a": cur,
            "motor_position_rad": pos,
            **derived,
        }
    )
    out["direction"] = out["direction"].astype(np.int8)
    return out
