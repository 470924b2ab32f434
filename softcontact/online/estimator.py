"""The online estimator of one finger: contact, classification and release while it closes.

A causal state machine over the finger's stream (docs/online.md):

1. every sample is conditioned causally (:mod:`softcontact.online.causal`) and kept in a
   bounded buffer (:mod:`softcontact.online.buffer`) from the start of the current closing's
   segment on;
2. closings are the segmentation's (:mod:`softcontact.estimate.segment`): θ_a rising above
   ``estimate.closing_start_rad`` starts one, falling below ``estimate.closing_end_rad``
   ends it (``released``); a new closing's segment starts in the middle of the rest before
   it, where the offline segmentation cuts;
3. a cheap stiffness-jump detector (:func:`softcontact.online.detector.stiffening`) runs on
   a fixed grid of sample indices; when it confirms, the offline estimator's own steps run
   on the buffered closing so far — forward motion, change-point refinement, the contact
   torque and angle of the K_c measurement — and ``contact`` is emitted;
4. once the K_c window after that instant is complete, the offline estimator itself
   (:func:`softcontact.estimate.detect.estimate_finger`, the same context, K_c measurement
   and classification) runs on the closing so far and ``classified`` carries its row; a
   closing that ends before, or whose contact the cheap detector missed, is estimated once
   more at its release (or at :meth:`OnlineEstimator.finish`).

Every decision is taken at a sample index from the samples up to it, never at a chunk
boundary, so any chunking of a stream gives the same events.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from softcontact.config import PipelineConfig
from softcontact.errors import ConfigError, InputError
from softcontact.estimate.commands import _context
from softcontact.estimate.detect import (
    _BREAK_MARGIN_RAD,
    EstimatorContext,
    FingerEstimate,
    ForwardMotion,
    _closing_span,
    _early_contact,
    _fill_contact,
    _first_contact,
    _forward_motion,
    _measure_contact,
    _measured_kc,
    _refine,
    _stiffness_scan,
    detection_reach_nmm,
    estimate_finger,
    longer_window_nmm,
)
from softcontact.estimate.fitting import hinge_scan
from softcontact.estimate.pooling import GainFit
from softcontact.estimate.segment import _rest_middle
from softcontact.online.buffer import SampleBuffer
from softcontact.online.causal import CausalState
from softcontact.online.detector import DetectorSettings, Stiffening
from softcontact.online.events import Event
from softcontact.signal.actuation import actuation_arrays

__all__ = ["OnlineEstimator", "OnlineSettings"]

#: Scalar types of the 1-sample fast path (anything else goes through numpy).
_FAST = frozenset({float, int, np.float64, np.float32, np.int64, np.int32})


@dataclass(frozen=True)
class OnlineSettings:
    """What the online estimator adds to the pipeline: the detector and the memory bound."""

    detector: DetectorSettings = field(default_factory=DetectorSettings)
    #: The rest kept before a closing (s): a longer rest is cut to its last part.
    max_rest_s: float = 30.0
    #: The longest closing kept whole (s); beyond it its oldest samples are dropped.
    max_closing_s: float = 300.0
    #: Offline estimates tried per closing while waiting for the K_c window.
    max_attempts: int = 8
    #: T_a rise (N·mm) between two tries of the offline estimate.
    retry_nmm: float = 0.1
    #: A finger standing still this long (s) after contact is classified on the K_c
    #: windows it has (a hold, a stall at the current limit).
    stop_s: float = 0.05
    #: T_a rise (N·mm) between two tries of the breakaway look (a contact right at the
    #: last breakaway, which the detector cannot see: docs/online.md).
    breakaway_step_nmm: float = 0.5


@dataclass
class _Closing:
    """The state of the closing in progress."""

    index: int
    seg_start: int
    contact: bool = False
    classified: bool = False
    attempts: int = 0
    next_try_nmm: float = math.inf
    env_nmm: float = -math.inf
    contact_env_nmm: float = math.nan
    #: The sample of the contact instant the trigger located (absolute).
    contact_sample: int = -1
    still: int = 0  # samples since the motor last turned forward
    #: T_a (N·mm) of the next breakaway look; inf once no contact there can be found.
    next_look_nmm: float = math.inf
    #: The call of the ``classified`` event (:data:`_CALL` of its row).
    call: tuple = ()


#: The columns whose change makes an opening's estimate a ``reclassified`` event.
_CALL = ("contact_detected", "phalanx", "link", "dip_position", "contact_mode", "status")


class OnlineEstimator:
    """The contact state of one finger while it closes, from its motor current and angle.

    ``update(t_s, current_a, motor_position_rad)`` takes scalars or arrays (time-ordered)
    and returns the :class:`~softcontact.online.events.Event` s that became certain;
    :meth:`finish` ends the stream (the closing in progress is estimated on what came).
    ``finger`` is the stream's finger id; the pipeline's joint map names its model.
    ``gain``: the gain an earlier run's closings of this finger shared (its estimate's
    ``run_gain``), with which each closing's own correction is pooled, as that run did
    (docs/model.md §9.4); None: each closing keeps its own.
    """

    def __init__(
        self,
        pipeline: PipelineConfig,
        finger: str | None = None,
        settings: OnlineSettings | None = None,
        gain: GainFit | None = None,
    ) -> None:
        name = finger if finger is not None else pipeline.finger.name
        model = pipeline.model_for(name)
        if model is None:
            raise ConfigError(pipeline.unmapped_reason(name))
        self.cfg = pipeline if model is pipeline.finger else pipeline.replace(finger=model)
        self.finger = name
        self.settings = settings or OnlineSettings()
        ctx = _context(self.cfg)
        self.ctx: EstimatorContext = ctx if gain is None else replace(ctx, run_gain=gain)
        self._causal = CausalState(self.cfg)
        self._buf = SampleBuffer()
        self._det: Stiffening | None = None
        self._closed = False
        self._closing: _Closing | None = None
        self._n_closings = 0
        self._fall: int | None = None  # first open sample after the last closing
        self._last_t = -math.inf
        self._done = 0  # samples conditioned so far
        self._events: list[Event] = []

    # -- the stream ------------------------------------------------------------------

    def update(self, t_s: Any, current_a: Any, motor_position_rad: Any) -> list[Event]:
        """Feed samples; the events they made certain, in order."""
        fast = _FAST
        if type(t_s) in fast and type(current_a) in fast and type(motor_position_rad) in fast:
            return self._update1(float(t_s), float(current_a), float(motor_position_rad))
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        cur = np.atleast_1d(np.asarray(current_a, dtype=float))
        phi = np.atleast_1d(np.asarray(motor_position_rad, dtype=float))
        if not t.shape == cur.shape == phi.shape or t.ndim != 1:
            raise InputError("update: t_s, current_a and motor_position_rad differ in shape")
        self._check(t, cur, phi)
        nan = np.full(t.size, np.nan)
        self._buf.append(np.vstack([t, cur, phi, nan, nan, nan]))
        step = self._causal.step
        for tj, cj, pj in zip(t.tolist(), cur.tolist(), phi.tolist(), strict=True):
            for th, ta, d, thr, tar in step(tj, cj, pj):
                self._sample(self._done, th, ta, d, thr, tar)
                self._done += 1
        events, self._events = self._events, []
        return events

    def _update1(self, t: float, cur: float, phi: float) -> list[Event]:
        """One sample, without numpy (the fast path of a 1 kHz control loop)."""
        if not (math.isfinite(t) and math.isfinite(cur) and math.isfinite(phi)):
            self._check(np.array([t]), np.array([cur]), np.array([phi]))
        if not t > self._last_t:
            raise InputError(f"sample {self._buf.stop}: time does not increase")
        self._last_t = t
        self._buf.append1(t, cur, phi)
        for th, ta, d, thr, tar in self._causal.step(t, cur, phi):
            self._sample(self._done, th, ta, d, thr, tar)
            self._done += 1
        if not self._events:
            return []
        events, self._events = self._events, []
        return events

    def finish(self) -> list[Event]:
        """End of the stream: the closing in progress is estimated on the samples so far."""
        if self._closing is not None and self._buf.stop > self._closing.seg_start:
            self._final(self._buf.stop - 1)
        self._closing = None
        events, self._events = self._events, []
        return events

    def _check(self, t: np.ndarray, cur: np.ndarray, phi: np.ndarray) -> None:
        n0 = self._buf.stop
        for name, a in (("t_s", t), ("current_a", cur), ("motor_position_rad", phi)):
            bad = ~np.isfinite(a)
            if bad.any():
                raise InputError(f"sample {n0 + int(np.argmax(bad))}: {name} is not finite")
        steps = np.diff(np.r_[self._last_t, t])
        if not (steps > 0).all():
            raise InputError(f"sample {n0 + int(np.argmin(steps > 0))}: time does not increase")
        self._last_t = float(t[-1])

    def _emit(self, kind: str, index: int, data: dict[str, Any]) -> None:
        c = self._closing
        closing = c.index if c is not None else self._n_closings - 1
        t = float(self._buf.view("t", index, index + 1)[0])
        self._events.append(Event(kind, self.finger, closing, t, index, data))

    # -- per sample ---------------------------------------------------------------------

    def _sample(self, i: int, th: float, ta: float, d: int, thr: float, tar: float) -> None:
        """Sample ``i`` is conditioned (filtered θ_a, T_a, direction; raw θ_a, T_a): the
        decisions it brings."""
        self._buf.set(i, th, ta, d)
        cfg = self.ctx.settings
        if not self._closed and th > cfg.closing_start_rad:
            self._closed = True
            self._start_closing(i)
        elif self._closed and th < cfg.closing_end_rad:
            self._closed = False
            self._release(i)
        c = self._closing
        if c is not None and self._closed:
            self._in_closing(c, i, th, ta, d, thr, tar)
        if i % 1024 == 0:
            self._bound_memory(i)

    def _in_closing(
        self, c: _Closing, i: int, th: float, ta: float, d: int, thr: float, tar: float
    ) -> None:
        c.env_nmm = max(c.env_nmm, ta)
        det = self._det
        if det is not None and not c.contact and det.at(self._buf, i, th, thr, tar, d):
            self._contact(c, i)
        if not c.contact and c.env_nmm >= c.next_look_nmm:
            self._breakaway_look(c, i)
        # The finger has stood still (or opened) for ``stop_s``: the closing's torque has
        # stopped rising, and the K_c windows it has are all it will have.
        c.still = 0 if d == 1 else c.still + 1
        stopped = c.still == self._stop_samples
        waiting = c.contact and not c.classified and c.attempts < self.settings.max_attempts
        if waiting and (c.env_nmm >= c.next_try_nmm or (stopped and c.attempts > 0)):
            self._try_classify(c, i, stopped=stopped)

    def _start_closing(self, i: int) -> None:
        buf, cfg = self._buf, self.ctx.settings
        start = buf.start
        if self._fall is not None and self._fall < i:
            th = buf.view("th", self._fall, i)
            start = self._fall + _rest_middle(th, cfg.closing_end_rad)
            buf.drop_before(start)
        self._closing = _Closing(self._n_closings, start)
        self._closing.next_look_nmm = self._first_look_nmm()
        self._n_closings += 1
        if self._det is None:
            self._det = Stiffening(self.settings.detector, self._causal.step_s, self.ctx)
            self._stop_samples = max(1, round(self.settings.stop_s / self._causal.step_s))
        self._det.reset(start)

    def _release(self, i: int) -> None:
        c = self._closing
        if c is not None:
            if not self._final(i):
                self._with_opening(c, i)
            self._emit("released", i, {"t_s": float(self._buf.view("t", i, i + 1)[0])})
        self._closing = None
        self._fall = i

    def _bound_memory(self, i: int) -> None:
        """Drop what no closing needs: rest older than ``max_rest_s``, and the oldest
        samples of a closing longer than ``max_closing_s``."""
        buf, s = self._buf, self.settings
        t_now = float(buf.view("t", i, i + 1)[0])
        keep = s.max_rest_s if self._closing is None else s.max_closing_s
        t = buf.view("t", buf.start, i + 1)
        cut = buf.start + int(np.searchsorted(t, t_now - keep))
        if cut > buf.start:
            buf.drop_before(cut)
            if self._fall is not None:
                self._fall = max(self._fall, cut)
            if self._closing is not None:
                self._closing.seg_start = max(self._closing.seg_start, cut)

    # -- the offline steps on the closing so far ---------------------------------------

    def _prefix(self, c: _Closing, i: int) -> tuple[np.ndarray, ...]:
        """The raw samples of the closing up to ``i`` and ingest's conversion of them (the
        zero-phase filter over what has come), with the stream's rest position."""
        lo, hi = c.seg_start, i + 1
        t, cur, phi = (self._buf.view(n, lo, hi).copy() for n in ("t", "cur", "phi"))
        d = actuation_arrays(t, cur, phi, self.cfg, rest_motor_position_rad=self._causal.phi_rest)
        return t, cur, phi, d["ta_nmm"], d["theta_a_rad"], d["direction"]

    def _forward(self, arrays: tuple[np.ndarray, ...]) -> ForwardMotion | None:
        t, cur, phi, ta, th, dirn = arrays
        span = _closing_span(self.ctx, phi, th)
        if isinstance(span, str):
            return None
        i0, i_end, th_raw = span
        fm = _forward_motion(self.ctx, t, cur, ta, th, dirn.astype(float), th_raw, i0, i_end)
        return None if isinstance(fm, str) else fm

    def _contact(self, c: _Closing, i: int) -> None:
        """The detector confirmed at ``i``: locate the instant with the offline change-point
        refinement and emit ``contact``."""
        arrays = self._prefix(c, i)
        fm = self._forward(arrays)
        if fm is None or fm.thf.size - fm.r0 < 10:
            return
        cfg = self.ctx.settings
        hint = self._det.onset(i) - c.seg_start
        found = int(np.clip(np.searchsorted(fm.idx, hint), fm.r0, fm.thf.size - 1))
        # A current ramp's contact shows in the encoder at once; a lagged finger rounds it.
        slowed = self._det.reason == "slowing" and self.ctx.lag_s <= 0
        det = self._det
        around = (det.needed + 1) * det.grid + det.n_speed  # where the slowing began
        k = _slowing_instant(fm, found, det.n_pre, around) if slowed else None
        if k is None:
            k = _refine(
                found, fm.env, fm.thraw, fm.traw, fm.t_move, fm.r0, fm.thf.size,
                cfg.pre_window_nmm, cfg.kc_window_nmm,
            ).idx  # fmt: skip
        self._contact_at(c, i, fm, k, self._det.reason)

    def _first_look_nmm(self) -> float:
        """T_a of the first breakaway look: where a contact at the first breakaway has the
        windows the look needs; inf where the model's joints break away together (the look
        has nothing to straighten)."""
        ctx = self.ctx
        if not ctx.breaks_apart:
            return math.inf
        return float(ctx.free_ta_nmm[1]) + detection_reach_nmm(ctx.settings)

    def _breakaway_look(self, c: _Closing, i: int) -> None:
        """The offline second look (:func:`softcontact.estimate.detect._early_contact`) on
        the closing so far, every ``breakaway_step_nmm`` until T_a is past the span it
        covers, where the first scan finds nothing (offline's order): a contact it finds,
        with its windows inside what has come, is ``contact``."""
        ctx, cfg = self.ctx, self.ctx.settings
        c.next_look_nmm = c.env_nmm + self.settings.breakaway_step_nmm
        margin = _BREAK_MARGIN_RAD * ctx.kt_nmm_per_rad
        reach = detection_reach_nmm(cfg)
        if c.env_nmm > ctx.ta_break_nmm + margin + cfg.detect_pre_window_nmm + reach:
            c.next_look_nmm = math.inf  # the last look covering the whole span
        fm = self._forward(self._prefix(c, i))
        if fm is None or fm.r0 >= fm.thf.size:
            return
        meas = _early_contact(ctx, fm, [])
        if meas is None or fm.env[-1] < fm.env[meas.kc_idx] + reach:
            return
        scan = _stiffness_scan(ctx, fm)
        if not isinstance(scan, str) and _first_contact(ctx, fm, scan, []) is not None:
            return  # the first scan's contact, the detector's to find
        self._contact_at(c, i, fm, meas.kc_idx, "breakaway")

    def _contact_at(self, c: _Closing, i: int, fm: ForwardMotion, k: int, trigger: str) -> None:
        """``contact`` at forward sample ``k`` of the closing so far, emitted at ``i``."""
        cfg = self.ctx.settings
        meas = _measure_contact(self.ctx, fm, k, cfg.kc_window_nmm)
        c.contact = True
        c.contact_sample = c.seg_start + int(fm.idx[k])
        c.contact_env_nmm = float(fm.env[k])
        c.next_try_nmm = c.contact_env_nmm + cfg.kc_window_nmm + self.settings.retry_nmm
        data = {"t_s": float(fm.tt[k]), "ta_nmm": meas.ta_c_nmm, "theta_a_rad": meas.theta_c_rad}
        self._emit("contact", i, {**data, "trigger": trigger})

    def _estimate(self, c: _Closing, i: int) -> tuple[FingerEstimate, tuple[np.ndarray, ...]]:
        c.attempts += 1
        arrays = self._prefix(c, i)
        return estimate_finger(*arrays, ctx=self.ctx), arrays

    def _try_classify(self, c: _Closing, i: int, *, stopped: bool = False) -> None:
        """The offline estimate of the closing so far; ``classified`` when its K_c is
        measured on the window the whole closing would give."""
        est, arrays = self._estimate(c, i)
        c.next_try_nmm = c.env_nmm + self.settings.retry_nmm
        if not est.contact_detected or est.status == "too_short":
            # The offline scan confirms a stiffening over ``detect_window_nmm`` after it,
            # which the closing so far may not have yet: measure the contact located.
            est = self._measured_at_contact(c, arrays)
            if est is None:
                return
        need = 0.0 if stopped else self._rise_still_needed(est, arrays)
        if need > 0.0:
            # The contact's longer window: look again once it is there.
            c.attempts -= 1
            c.next_try_nmm = c.contact_env_nmm + need
            return
        self._classified(c, i, est)

    def _measured_at_contact(
        self, c: _Closing, arrays: tuple[np.ndarray, ...]
    ) -> FingerEstimate | None:
        """The offline K_c measurement and classification (:func:`_measured_kc`,
        :func:`_fill_contact`) at the change point refined from the instant ``contact``
        located; None while its K_c window is incomplete or its stiffening did not hold."""
        fm = self._forward(arrays)
        if fm is None or c.contact_sample < 0:
            return None
        cfg = self.ctx.settings
        found = int(np.clip(np.searchsorted(fm.idx, c.contact_sample - c.seg_start), 0, None))
        if found >= fm.thf.size:
            return None
        cp = _refine(
            found, fm.env, fm.thraw, fm.traw, fm.t_move, fm.r0, fm.thf.size,
            cfg.pre_window_nmm, cfg.kc_window_nmm,
        )  # fmt: skip
        meas = _measured_kc(self.ctx, fm, cp)
        if meas.outcome != "ok":
            return None
        est = FingerEstimate(traces={"segment": np.zeros(arrays[0].size, dtype=np.int8)})
        _fill_contact(est, self.ctx, fm, meas)
        return est

    def _rise_still_needed(self, est: FingerEstimate, arrays: tuple[np.ndarray, ...]) -> float:
        """0 when more samples cannot change the classification, else the torque rise past
        the contact (N·mm) after which they cannot: the offline measurement takes a longer
        window once the closing has it (3 N·mm in the MCP/PIP range; 5 N·mm in the DIP
        range, for the path's shape and where it gives K_c a smaller SD), so the class is
        final once that window is complete."""
        cfg = self.ctx.settings
        fm = self._forward(arrays)
        if fm is None:
            return 0.0
        k = min(int(np.searchsorted(fm.tt, est.t_contact_s)), fm.thf.size - 1)
        short = _measure_contact(self.ctx, fm, k, cfg.kc_window_nmm)
        soft = short.kc_nmm_per_rad < cfg.soft_kc_ratio * self.ctx.kt_nmm_per_rad
        nmm = longer_window_nmm(cfg, soft)
        if nmm is None:
            return 0.0
        return nmm if _measure_contact(self.ctx, fm, k, nmm).outcome == "too_short" else 0.0

    def _final(self, i: int) -> bool:
        """The closing ends (release or end of stream): its estimate on everything it had,
        if it was not classified yet (then True)."""
        c = self._closing
        if c is None or c.classified:
            return False
        est, _ = self._estimate(c, i)
        if est.contact_detected and not c.contact:
            c.contact = True
            self._emit(
                "contact",
                i,
                {
                    "t_s": est.t_contact_s,
                    "ta_nmm": est.ta_contact_nmm,
                    "theta_a_rad": est.theta_a_contact_rad,
                    "trigger": "closing end",
                },
            )
        if c.contact:
            self._classified(c, i, est)
        return True

    def _with_opening(self, c: _Closing, i: int) -> None:
        """A classified closing has opened: the offline estimate on the closing and its
        opening, ``reclassified`` where the opening was measured and changed the call
        (docs/model.md §9.2: it tells a contact that slipped with friction from one that
        did not, which the K_c window alone may not)."""
        if not c.classified:
            return
        est, _ = self._estimate(c, i)
        row = est.row()
        if est.opening_ratio is None or tuple(row[k] for k in _CALL) == c.call:
            return
        self._emit_row("reclassified", i, row)

    def _classified(self, c: _Closing, i: int, est: FingerEstimate) -> None:
        c.classified = True
        row = est.row()
        c.call = tuple(row[k] for k in _CALL)
        self._emit_row("classified", i, row)

    def _emit_row(self, kind: str, i: int, row: dict[str, Any]) -> None:
        """An event carrying offline's contacts row, its contact instant as ``t_s``."""
        row["t_s"] = row.pop("t_contact_s")
        self._emit(kind, i, row)


def _slowing_instant(fm: ForwardMotion, found: int, pre: int, around: int) -> int | None:
    """Where θ_a(time in motion) bends down, from the raw encoder: the continuous hinge of
    least RSS with the candidates from ``around`` forward samples before ``found`` on, fitted
    from ``pre`` samples before them. Under a current ramp the encoder shows the contact to a
    sample or two from the first tens of ms after it, where the joint T_a(θ_a) hinge of the
    refinement, in the current's noise, has too little torque after it yet. None where no
    candidate slows."""
    m = fm.thraw.size
    lo = max(fm.r0, found - around - pre)
    kk = np.arange(max(found - around, lo + 5), m - 4, dtype=np.int64)
    if kk.size == 0:
        return None
    fit = hinge_scan(fm.t_move, fm.thraw, kk, np.full(kk.size, lo), np.full(kk.size, m))
    rss = np.where(fit.slope_post < fit.slope_pre, fit.rss, np.inf)
    j = int(np.argmin(rss))
    return int(kk[j]) if np.isfinite(rss[j]) else None
