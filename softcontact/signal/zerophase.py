"""The zero-phase Butterworth low-pass of ingest in numpy alone (docs/model.md §2).

``import scipy.signal`` costs more than half a second, more than ingesting a log of a million
samples, and ingest needs two of its functions only. This module gives their results:

* :func:`butter_lowpass_sos` — ``scipy.signal.butter(order, cutoff, fs=fs, output="sos")``:
  the analog prototype's poles −exp(iπm/2N), prewarped (ω = 2·f_s'·tan(π·W_n/f_s'), f_s' = 2),
  through the bilinear transform, the N zeros at z = −1, one second-order section per pair of
  complex poles (and one for an odd order's real pole, with a pole at the origin), built as
  scipy's ``zpk2sos`` builds them (the poles nearest the unit circle last, each with the two
  zeros nearest to it), the gain in the first section;
* :func:`sosfiltfilt` — ``scipy.signal.sosfiltfilt(sos, x, padlen=...)``: odd extension at
  both ends, each pass started in the steady state of the first (last) sample
  (``sosfilt_zi``), forward and backward through the cascade.

The recursion of a section (transposed direct form II, as scipy's ``sosfilt``) is a linear
time-invariant state update z' = A·z + g·x, y = c·z + b₀·x, taken to the section's modal
basis (:class:`_Modal`). It is run on blocks of :data:`BLOCK` samples at once: inside a
block the output is a lower-triangular Toeplitz matrix (the impulse response) times the
input, plus the response to the block's initial state; those initial states follow from one
another by the block transition Λ^B, a linear recurrence solved by log₂(blocks) doubling
steps. Every step is a matrix product, so the whole filter is a few passes of BLAS over the
signal, about as fast as scipy's compiled loop. The numbers are scipy's up to rounding:
within 1e-12 of the signal's scale for cutoffs from 1/200 of the sample rate to Nyquist
(every order 1–8), and within 5e-12 at 1/1000 (tested against scipy).
"""

from __future__ import annotations

import functools

import numpy as np

__all__ = ["BLOCK", "butter_lowpass_sos", "sosfiltfilt"]

#: Samples per block of the blocked recursion (cost per sample grows with it, the number of
#: doubling steps shrinks with it).
BLOCK = 48
#: Below this a block transition is zero (see :func:`_operators`).
_TINY = 1e-250
#: m·n·k of a matrix product below which OpenBLAS computes it in the calling thread.
_ONE_THREAD = 1 << 18


def butter_lowpass_sos(order: int, cutoff_hz: float, fs_hz: float) -> np.ndarray:
    """Second-order sections (n, 6) of a digital Butterworth low-pass, as
    ``scipy.signal.butter(order, cutoff_hz, btype="low", fs=fs_hz, output="sos")``.

    Raises
    ------
    ValueError
        ``order < 1``, or the cutoff not strictly between 0 and the Nyquist frequency.
    """
    return np.array(_butter(int(order), float(cutoff_hz), float(fs_hz)))


@functools.lru_cache(maxsize=64)
def _butter(order: int, cutoff_hz: float, fs_hz: float) -> tuple[tuple[float, ...], ...]:
    if order < 1:
        raise ValueError(f"filter order must be at least 1, got {order}")
    wn = 2.0 * cutoff_hz / fs_hz
    if not 0.0 < wn < 1.0:
        raise ValueError(f"cutoff {cutoff_hz:g} Hz must lie between 0 and fs/2 ({fs_hz / 2:g} Hz)")
    m = np.arange(-order + 1, order, 2, dtype=np.float64)
    warped = 4.0 * np.tan(np.pi * wn / 2.0)
    p_analog = -np.exp(1j * np.pi * m / (2 * order)) * warped
    gain = warped**order * np.real(1.0 / np.prod(4.0 - p_analog))
    poles = (4.0 + p_analog) / (4.0 - p_analog)
    # One pole per section: the upper complex poles, and an odd order's real pole (paired
    # with a pole at the origin). zpk2sos fills the sections from the last, taking the pole
    # nearest the unit circle each time and the two zeros nearest to it from the N zeros at
    # -1 (and, for an odd order, one at the origin).
    todo = [complex(p) for p in poles if p.imag > 0]
    if order % 2:
        todo.append(complex(poles[order // 2].real, 0.0))
    todo.sort(key=lambda p: abs(1.0 - abs(p)))
    zeros = [-1.0] * order + ([0.0] if order % 2 else [])
    sections = []
    for p in todo:
        pair = []
        for _ in range(2):
            k = min(range(len(zeros)), key=lambda i: abs(zeros[i] - p))
            pair.append(zeros.pop(k))
        b = [1.0, -(pair[0] + pair[1]), pair[0] * pair[1]]
        a = [1.0, -2.0 * p.real, p.real**2 + p.imag**2] if p.imag else [1.0, -p.real, 0.0]
        sections.insert(0, b + a)
    sections[0][:3] = [gain * v for v in sections[0][:3]]
    return tuple(tuple(s) for s in sections)


class _Modal:
    """One section's state update in a basis where its powers are exact: z = V·s, and
    s' = Λ·s + g·x, y = c·s + b₀·x with Λ a scaled rotation (complex poles r·e^{±iθ}) or
    diagonal (real poles). Λ^k is written in closed form (r^k, cos kθ, sin kθ), so the
    doubling steps carry no error of repeated squaring, and Λ has no transient growth: in
    the direct-form basis the powers of a near-double pole grow and cancel, which cost
    four digits at a cutoff of 1/1000 of the sample rate."""

    def __init__(self, section: tuple[float, ...]) -> None:
        b0, b1, b2, a0, a1, a2 = (v / section[3] for v in section)
        del a0
        A = np.array([[-a1, 1.0], [-a2, 0.0]])  # transposed direct form II, as sosfilt
        g = np.array([b1 - a1 * b0, b2 - a2 * b0])
        lam, vecs = np.linalg.eig(A)
        self.kind = "direct"
        V = np.eye(2)
        if lam[0].imag != 0.0:
            k = int(np.argmax(lam.imag))
            V = np.column_stack([vecs[:, k].real, vecs[:, k].imag])
            self.kind, self.r, self.theta = "rotation", abs(lam[k]), float(np.angle(lam[k]))
        elif abs(lam[0] - lam[1]) > 1e-6 * max(1.0, float(np.max(np.abs(lam)))):
            V = vecs.real
            self.kind, self.lam = "diagonal", lam.real
        self.A = A  # used by "direct" (repeated real poles: powers by multiplication)
        Vinv = np.linalg.inv(V)
        self.b0 = b0
        self.g = Vinv @ g
        self.c = np.array([1.0, 0.0]) @ V
        self.zi = Vinv @ np.linalg.solve(np.eye(2) - A, g)  # scipy's lfilter_zi, in s

    def power(self, k: int) -> np.ndarray:
        """Λ^k (2, 2)."""
        if self.kind == "rotation":
            rk, c, s = self.r**k, np.cos(k * self.theta), np.sin(k * self.theta)
            return rk * np.array([[c, s], [-s, c]])
        if self.kind == "diagonal":
            return np.diag(self.lam**k)
        return np.linalg.matrix_power(self.A, k)


@functools.lru_cache(maxsize=64)
def _operators(section: tuple[float, ...], block: int) -> tuple:
    """The block operators of one section (in its modal basis): W (B + 2, B), the
    transposed Toeplitz impulse response over the output response to the block's initial
    state; G (B, 2), the block's end state from its input; the block transitions Λ^(B·2^j)
    of the doubling steps (until they vanish); and the steady state
    zi (2,) per unit input."""
    m = _Modal(section)
    powers = np.stack([m.power(k) for k in range(block + 1)])
    ag = powers[:block] @ m.g  # Λ^k g, k = 0..B-1
    h = np.concatenate([[m.b0], ag[: block - 1] @ m.c])
    lag = np.arange(block)[:, None] - np.arange(block)[None, :]
    T = np.where(lag >= 0, h[np.clip(lag, 0, None)], 0.0)
    O = np.einsum("j,kjl->kl", m.c, powers[:block])  # c·Λ^i, (B, 2)
    W = np.concatenate([T.T, O.T])
    G = ag[::-1].copy()
    # Transitions below 1e-250 are flushed to zero and end the doubling: they could not
    # change a double, and subnormal numbers would slow the products down tenfold.
    steps = []
    for j in range(64):
        step = m.power(block * 2**j).T.copy()
        step[np.abs(step) < _TINY] = 0.0
        if not step.any():
            break
        steps.append(step)
    return W, G, tuple(steps), m.zi


def _section(ops: tuple, x: np.ndarray, z0: np.ndarray) -> np.ndarray:
    """One section over ``x`` (any 1-d view) from the initial state ``z0`` (modal basis),
    by blocks."""
    W, G, steps, _ = ops
    block = len(G)
    n = len(x)
    nb = -(-n // block)
    # [input block | its initial state] @ [Toeplitz impulse response; state response].
    XS = np.empty((nb, block + 2))
    X = XS[:, :block]
    _fill(X, x)
    S = np.empty((nb, 2))
    S[0] = z0
    if nb > 1:
        _matmul(X[:-1], G, S[1:])
    for j, step in enumerate(steps):  # S_b = Λ^B·S_{b-1} + S_b, by doubling
        d = 2**j
        if d >= nb:
            break
        S[d:] += S[:-d] @ step
    XS[:, block:] = S
    Y = np.empty((nb, block))
    _matmul(XS, W, Y)
    return Y.reshape(-1)[:n]


def _matmul(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """``out = a @ b`` in slices of rows small enough for OpenBLAS to keep to one thread
    (m·n·k below its threshold of 2^18): its threads buy nothing on products this skinny
    and, on a busy machine or beside the filter's second signal in another thread, made
    the filter four times slower."""
    rows = max(1, _ONE_THREAD // (a.shape[1] * b.shape[1]))
    for i in range(0, len(a), rows):
        np.matmul(a[i : i + rows], b, out=out[i : i + rows])


def _fill(X: np.ndarray, x: np.ndarray) -> None:
    """Rows of ``X`` (nb, B) ← consecutive blocks of ``x``, zeros after its end."""
    nb, block = X.shape
    full = len(x) // block
    X[:full] = x[: full * block].reshape(full, block)
    if full < nb:
        rest = len(x) - full * block
        X[full, :rest] = x[full * block :]
        X[full, rest:] = 0.0


def _cascade(sections: tuple[tuple[float, ...], ...], x: np.ndarray, x0: float) -> np.ndarray:
    """``scipy.signal.sosfilt(sos, x, zi=sosfilt_zi(sos) * x0)``."""
    scale = 1.0
    for sec in sections:
        ops = _operators(sec, BLOCK)
        x = _section(ops, x, ops[3] * (scale * x0))
        scale *= sum(sec[:3]) / sum(sec[3:])
    return x


def sosfiltfilt(sos: np.ndarray, x: np.ndarray, *, padlen: int) -> np.ndarray:
    """Zero-phase filtering of ``x`` (n,) by the sections ``sos`` (k, 6), as
    ``scipy.signal.sosfiltfilt(sos, x, padlen=padlen)`` (odd padding; ``padlen < n``)."""
    x = np.asarray(x, dtype=np.float64)
    n = len(x)
    if not 0 <= padlen < n:
        raise ValueError(f"padlen {padlen} must be below the signal's length {n}")
    sections = tuple(tuple(float(v) for v in row) for row in np.asarray(sos, dtype=np.float64))
    if padlen:
        ext = np.concatenate(
            [
                2.0 * x[0] - x[padlen:0:-1],
                x,
                2.0 * x[-1] - x[-2 : -(padlen + 2) : -1],
            ]
        )
    else:
        ext = x
    y = _cascade(sections, ext, float(ext[0]))
    y = _cascade(sections, y[::-1], float(y[-1]))[::-1]
    return y[padlen : len(y) - padlen].copy()
