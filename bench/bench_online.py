"""Online against offline: agreement, latency and per-sample cost of the online estimator.

Every closing is simulated (``softcontact.sim.simulate_closing``: links 1-7 or no contact,
positions, contact torques and objects drawn as the default mix draws them, current ramp or
position servo), then estimated twice: offline by ``estimate`` on that closing alone
(ingest's conversion, the segmentation and
:func:`~softcontact.estimate.detect.estimate_finger`, under the pipeline's friction prior:
one closing gives no run to learn it from) and online by
:class:`~softcontact.online.OnlineEstimator` fed one sample at a time. Variants: current
noise 5 mA, a finger lag of 20 ms (the pipeline knows it, as after ``calibrate``), and a
friction current ±30 % off the pipeline's.

Figures: detection agreement (the online verdict of the closing, ``classified``, against
offline ``contact_detected``) and the share of closings where a ``contact`` event was
emitted that offline does not confirm; phalanx and DIP A/B agreement where both detected;
median ``contact`` latency (``emitted_at_s`` − the simulator's true contact time) and the
median error of the instant it names (its ``t_s``);
``classified`` latency after the K_c window closes (the sample where offline's torque rise
over its contact instant reaches the longest window it measured over: 1.5 N·mm, 3 N·mm
where it takes the soft window, 5 N·mm or what the closing has for a DIP-range contact's
path shape); the per-sample cost with 1 and with 100 samples per update.

    python bench/bench_online.py [--quick] [--n 200]
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from softcontact.config import PipelineConfig, load_pipeline  # noqa: E402
from softcontact.errors import ModelError  # noqa: E402
from softcontact.estimate.commands import _context, estimate_closings  # noqa: E402
from softcontact.estimate.detect import (  # noqa: E402
    _agrees,
    _closing_span,
    _forward_motion,
    _longer_window,
    _measure_at,
    _Window,
    path_shape_window_nmm,
)
from softcontact.online import OnlineEstimator  # noqa: E402
from softcontact.signal.actuation import actuation_table  # noqa: E402
from softcontact.sim.commands import simulate_closing  # noqa: E402

VARIANTS: list[tuple[str, dict, dict]] = [
    ("nominal (2 mA)", {}, {}),
    ("noise 5 mA", {"noise_a": 0.005}, {}),
    ("lag 20 ms", {"lag_s": 0.02}, {"lag": 0.02}),
    ("friction current +-30 %", {"friction": 0.3}, {}),
]


def _draw(rng: np.random.Generator) -> dict:
    link = None if rng.random() < 0.15 else int(rng.integers(1, 8))
    frac = float(rng.choice([0.4, 0.8])) if link == 7 else float(rng.uniform(0.2, 0.8))
    return {
        "link": link,
        "fraction": frac if link else None,
        "ta_contact_nmm": float(rng.uniform(14.0, 21.0)) if link else None,
        "radius_mm": float(rng.uniform(3.0, 25.0)) if link else None,
        "drive": str(rng.choice(["ramp", "servo"])),
    }


def _window_close_s(ctx, df, est) -> float:
    """When the longest window offline measured over closes: the sample where its torque
    rise over the contact instant reaches the window (the longer one where
    :func:`_measured_kc` takes it, the path shape's for a DIP-range contact)."""
    t, cur, phi = (df[c].to_numpy() for c in ("t_s", "current_a", "motor_position_rad"))
    th, ta, d = (df[c].to_numpy() for c in ("theta_a_rad", "ta_nmm", "direction"))
    i0, i_end, th_raw = _closing_span(ctx, phi, th)
    fm = _forward_motion(ctx, t, cur, ta, th, d.astype(float), th_raw, i0, i_end)
    k = min(int(np.searchsorted(fm.tt, est.t_contact_s)), fm.tt.size - 1)
    s = ctx.settings
    base = _Window(s.kc_window_nmm)
    short = _measure_at(ctx, fm, k, base)
    w = _longer_window(ctx, fm, k, short)
    if w is not None and not _agrees(short, _measure_at(ctx, fm, k, w), w):
        w = None
    nmm = max((w or base).nmm, path_shape_window_nmm(ctx, fm, k, short) or 0.0)
    j = int(np.searchsorted(fm.env, fm.env[k] + nmm))
    return float(fm.tt[j]) if j < fm.tt.size else float("nan")


def _online(cfg, t, cur, phi, chunk: int) -> tuple[list, float]:
    """The events of the online estimator fed ``chunk`` samples per update, and its cost
    per sample (µs)."""
    on = OnlineEstimator(cfg)
    ev = []
    t0 = time.perf_counter()
    if chunk == 1:
        for a, b, c in zip(t.tolist(), cur.tolist(), phi.tolist(), strict=True):
            ev += on.update(a, b, c)
    else:
        for i in range(0, t.size, chunk):
            ev += on.update(t[i : i + chunk], cur[i : i + chunk], phi[i : i + chunk])
    ev += on.finish()
    return ev, (time.perf_counter() - t0) / t.size * 1e6


def _cost(cfg, n: int) -> tuple[float, float]:
    """The per-sample cost (µs) with 1 and 100 samples per update, in this one process
    (the pool's workers share the cores), on the first ``n`` nominal closings."""
    rng = np.random.default_rng(5000)
    us = {1: [], 100: []}
    for _ in range(n):
        try:
            s = simulate_closing(cfg, **_draw(rng), seed=int(rng.integers(1 << 30)))
        except ModelError:
            continue
        # ``OnlineEstimator`` builds (or takes from its cache) the estimator context first.
        _online(cfg, s.t_s[:100], s.current_a[:100], s.position_rad[:100], 1)
        for chunk in us:
            us[chunk].append(_online(cfg, s.t_s, s.current_a, s.position_rad, chunk)[1])
    return float(np.mean(us[1])), float(np.mean(us[100]))


def _one(job: tuple) -> dict:
    cfg, seed, sim_kw, cfg_kw = job
    rng = np.random.default_rng(seed)
    draw = _draw(rng)
    eff = {}
    if "friction" in sim_kw:
        spread = sim_kw["friction"]
        eff["friction_current_a"] = cfg.actuator.friction_current_a * rng.uniform(
            1 - spread, 1 + spread
        )
    sim_cfg = cfg
    if "lag" in cfg_kw:
        cfg = cfg.replace(finger=replace(cfg.finger, lag_time_constant_s=cfg_kw["lag"]))
    noise = sim_kw.get("noise_a")
    while True:  # a drawn object may be touched by another link first: draw again
        try:
            s = simulate_closing(
                sim_cfg, **draw, noise_a=noise, seed=seed, lag_s=sim_kw.get("lag_s"), **eff
            )
            break
        except ModelError:
            draw = _draw(rng)
    import pandas as pd

    raw = pd.DataFrame(
        {"t_s": s.t_s, "current_a": s.current_a, "motor_position_rad": s.position_rad}
    )
    df = actuation_table(raw, cfg)
    ctx = _context(cfg)
    off = estimate_closings(df, ctx)[0].estimate
    out = {"truth_contact": draw["link"] is not None, "t_true": s.truth.t_contact_s}
    out.update(off_det=off.contact_detected, off_ph=off.phalanx, off_dip=off.dip_position)
    out["close_s"] = (
        _window_close_s(ctx, df, off)
        if off.contact_detected and off.status != "too_short"
        else float("nan")
    )
    for chunk in (1, 100):
        on = OnlineEstimator(cfg)
        t0 = time.perf_counter()
        ev = []
        if chunk == 1:
            for a, b, c in zip(
                s.t_s.tolist(), s.current_a.tolist(), s.position_rad.tolist(), strict=False
            ):
                ev += on.update(a, b, c)
        else:
            for i in range(0, s.t_s.size, chunk):
                sl = slice(i, i + chunk)
                ev += on.update(s.t_s[sl], s.current_a[sl], s.position_rad[sl])
        ev += on.finish()
        out[f"us_{chunk}"] = (time.perf_counter() - t0) / s.t_s.size * 1e6
    contact = [e for e in ev if e.kind == "contact"]
    cls = [e for e in ev if e.kind == "classified"]
    # The verdict is the last call: ``reclassified`` after an opening that told, if any.
    calls = [e for e in ev if e.kind in ("classified", "reclassified")]
    c = calls[-1].data if calls else {}
    out.update(
        on_det=bool(c.get("contact_detected")),
        on_contact=bool(contact),
        on_ph=c.get("phalanx"),
        on_dip=c.get("dip_position"),
        t_contact_emit=contact[0].emitted_at_s if contact else float("nan"),
        t_contact_est=contact[0].data["t_s"] if contact else float("nan"),
        trig=contact[0].data.get("trigger") if contact else "",
        drive=draw["drive"],
        link=draw["link"],
        t_cls_emit=cls[0].emitted_at_s if cls else float("nan"),
    )
    return out


def _figures(rows: list[dict]) -> dict:
    det = np.mean([r["on_det"] == r["off_det"] for r in rows])
    spurious = np.mean([r["on_contact"] and not r["off_det"] for r in rows])
    both = [r for r in rows if r["on_det"] and r["off_det"]]
    ph = np.mean([r["on_ph"] == r["off_ph"] for r in both]) if both else float("nan")
    dips = [r for r in both if r["off_ph"] == "DIP" and r["on_ph"] == "DIP"]
    dip = np.mean([r["on_dip"] == r["off_dip"] for r in dips]) if dips else float("nan")
    lat = [
        r["t_contact_emit"] - r["t_true"] for r in rows if r["truth_contact"] and r["on_contact"]
    ]
    err = [
        abs(r["t_contact_est"] - r["t_true"])
        for r in rows
        if r["truth_contact"] and r["on_contact"]
    ]
    cls = [r["t_cls_emit"] - r["close_s"] for r in both if np.isfinite(r["close_s"])]
    return {
        "n": len(rows),
        "det": det,
        "spurious": spurious,
        "phalanx": ph,
        "dip": dip,
        "lat_ms": 1e3 * float(np.median(lat)) if lat else float("nan"),
        "lat90_ms": 1e3 * float(np.percentile(lat, 90)) if lat else float("nan"),
        "t_err_ms": 1e3 * float(np.median(err)) if err else float("nan"),
        "cls_ms": 1e3 * float(np.median(cls)) if cls else float("nan"),
        "cls90_ms": 1e3 * float(np.percentile(cls, 90)) if cls else float("nan"),
        "us_1": float(np.mean([r["us_1"] for r in rows])),
        "us_100": float(np.mean([r["us_100"] for r in rows])),
    }


TARGETS = (
    ("det", ">=", 0.99),
    ("phalanx", ">=", 0.98),
    ("dip", ">=", 0.97),
    ("lat_ms", "<=", 60.0),
    ("cls_ms", "<=", 50.0),
)


def _verdict(f: dict) -> str:
    missed = [k for k, op, v in TARGETS if not (f[k] >= v if op == ">=" else f[k] <= v)]
    return "met" if not missed else "MISSED " + ",".join(missed)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="40 closings per corpus")
    ap.add_argument("--n", type=int, default=0, help="closings of the nominal corpus (200)")
    opts = ap.parse_args(argv)
    n = opts.n or (40 if opts.quick else 200)
    cfg: PipelineConfig = load_pipeline()
    print("== online estimator against offline `estimate` (simulated closings, 1 kHz)")
    print(
        f"{'corpus':<26} {'n':>4} {'detect':>7} {'spur':>6} {'phalanx':>7} {'DIP A/B':>7} "
        f"{'contact ms':>10} {'p90':>6} {'t_s err':>7} {'classif ms':>10} {'p90':>6}"
    )
    for k, (label, sim_kw, cfg_kw) in enumerate(VARIANTS):
        m = n if k == 0 else max(n // 4, 10)
        jobs = [(cfg, 5000 * (k + 1) + i, sim_kw, cfg_kw) for i in range(m)]
        with ProcessPoolExecutor(max_workers=2) as pool:
            rows = list(pool.map(_one, jobs))
        f = _figures(rows)
        print(
            f"{label:<26} {f['n']:>4} {f['det']:>7.1%} {f['spurious']:>6.1%} "
            f"{f['phalanx']:>7.1%} {f['dip']:>7.1%} {f['lat_ms']:>10.0f} {f['lat90_ms']:>6.0f} "
            f"{f['t_err_ms']:>7.0f} "
            f"{f['cls_ms']:>10.0f} {f['cls90_ms']:>6.0f}  {_verdict(f)}"
        )
    us1, us100 = _cost(cfg, 20 if opts.quick else 40)
    ok = max(us1, us100) <= 20.0
    print(
        f"cost per sample, one process: {us1:.1f} us (1 sample per update), {us100:.1f} us "
        f"(100 per update), target <= 20 us: {'met' if ok else 'MISSED'}"
    )
    print(
        "targets: detect >= 99 %, phalanx >= 98 %, DIP A/B >= 97 %, contact latency <= 60 ms "
        "(median), classified <= 50 ms after the K_c window (median)\n"
        "spur: closings with a `contact` event that offline does not confirm; t_s err: median "
        "|`contact` t_s - true contact| (ms)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
