"""The estimator on logs of an independent contact engine (tests/engine/contact_engine.py).

Our own simulator cannot judge the estimator: it shares the estimator's model. The engine is
formulated independently (time-stepping backward Euler, penalty contacts, Coulomb stick/slip
by anchor springs, Kelvin–Voigt joints). Each corpus is one real finger, 1 kHz CSV logs of
ramps and servos with contacts on links 1–7 or none (radii 4–25 mm, contact torques
14–20 N·mm), one effect switched on (or all). Every corpus is scored as a user meets it:
`calibrate` on its free closing, then ingest + estimate with the pipeline it writes, scored
by the report's own metrics (bench_estimate's helpers); then again with the engine's true
finger (the estimator alone, without calibration's errors). Then the DIP's own corpora
(``--dip``): every closing on the last link, for DIP A/B with a count that says something.

    python bench/bench_engine.py [--n 48] [--dip 32] [--out DIR] [--only LABEL] [--wrong]

Corpora are cached under ``--out`` (default: a temporary folder) and reused when their
parameters match.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from bench_estimate import HEADER, LEGEND, _calibrated, _row, _score  # noqa: E402

from softcontact.config import load_pipeline  # noqa: E402
from tests.engine.contact_engine import K_PEN, Effects, write_corpus  # noqa: E402

#: Current noise of every corpus but the noise one (A), as bench_estimate's nominal.
BASE_NOISE = 0.002
CORPORA: list[tuple[str, Effects]] = [
    ("nominal", Effects()),
    ("lag 80 ms", Effects(lag_s=0.08)),
    ("noise 5 mA", Effects(noise_a=0.005)),
    ("friction mu 0.6", Effects(mu=0.6)),
    ("friction current +-50 %", Effects(friction_spread=0.5)),
    ("finger +-10 %", Effects(finger_spread=0.1)),
    (
        "all: lag 80, 5 mA, mu 0.3, +-50 %, +-10 %",
        Effects(lag_s=0.08, noise_a=0.005, mu=0.3, friction_spread=0.5, finger_spread=0.1),
    ),
    # Last, so that the corpora above keep their seeds (the seed is 8800 or 4200 + index).
    ("friction mu 0.3", Effects(mu=0.3)),
]


def _corpus(folder: Path, n: int, seed: int, fx: Effects, workers: int, links: tuple = ()) -> float:
    """Write (or reuse) one corpus; the seconds it took (0 when cached)."""
    key = {"n": n, "seed": seed, "effects": dataclasses.asdict(fx), "k_pen": K_PEN, "v": 1}
    if links:
        key["links"] = list(links)
    stamp = folder / "corpus.json"
    if stamp.is_file() and json.loads(stamp.read_text()) == key:
        return 0.0
    t0 = time.perf_counter()
    write_corpus(folder, n, seed, fx, workers=workers, links=links)
    stamp.write_text(json.dumps(key))
    return time.perf_counter() - t0


def wrong_cases(corpus: Path, estimates: Path) -> pd.DataFrame:
    """Closings whose call disagrees with the engine: the estimate beside the truth."""
    df = _joined(corpus, estimates)
    det = df["contact_detected"].astype(bool)
    wrong = det != (df["contact_true"].astype(str).str.lower() == "true")
    wrong |= det & (df["phalanx"] != df["phalanx_true"])
    dip = det & (df["phalanx_true"] == "DIP") & (df["phalanx"] == "DIP")
    wrong |= dip & (df["dip_position"] != df["dip_position_true"])
    cols = ["log_id", "drive_true", "link_true", "position_fraction_true", "radius_mm_true",
            "ta_contact_nmm_true", "contact_mode_true", "kc_engine_tangent_nmm_per_rad_true",
            "kc_engine_nmm_per_rad_true", "contact_detected", "phalanx", "link",
            "position_fraction", "dip_position", "ta_contact_nmm", "kc_measured_nmm_per_rad",
            "confidence", "status"]  # fmt: skip
    return df.loc[wrong, [c for c in cols if c in df.columns]]


def _joined(corpus: Path, estimates: Path) -> pd.DataFrame:
    """Truth (columns suffixed ``_true``) beside the estimates, one row per closing."""
    est = pd.read_parquet(estimates / "contacts.parquet")
    est["log_id"] = est["log_id"].astype(str)
    truth = pd.read_csv(corpus / "truth.csv", dtype={"log_id": str})
    truth = truth.rename(columns={c: f"{c}_true" for c in truth.columns if c != "log_id"})
    return truth.merge(est, on="log_id")


def dip_away_from_boundary(corpus: Path, estimates: Path, margin: float = 0.1) -> str:
    """DIP A/B among detected DIP contacts at least ``margin`` from the A/B boundary (the
    corpora draw fractions uniformly, so some sit where no estimator can say A or B)."""
    df = _joined(corpus, estimates)
    dip = df["contact_detected"].astype(bool) & (df["link_true"] == 7)
    far = dip & ((df["position_fraction_true"] - 0.6).abs() >= margin)
    ok = far & (df["dip_position"] == df["dip_position_true"])
    return f"DIP A/B at >= {margin:g} from the boundary {int(ok.sum())}/{int(far.sum())}"


def wilson_interval(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a rate k/n (95 % at z = 1.96): with 32 closings one
    miss more or less moves the rate by 3 %, and the interval says how little that tells."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def dip_precision(corpus: Path, estimates: Path) -> tuple[str, int, int, list[float]]:
    """DIP A/B among detected DIP contacts called DIP, with its Wilson interval, and the
    error of the position itself (estimate − truth, fraction of the link), which counts
    every contact and not only those the boundary happens to split: the line, the right
    calls, the calls and the errors."""
    df = _joined(corpus, estimates)
    dip = df[
        df["contact_detected"].astype(bool) & (df["link_true"] == 7) & (df["phalanx"] == "DIP")
    ]
    right, n = int((dip["dip_position"] == dip["dip_position_true"]).sum()), len(dip)
    err = (dip["position_fraction"] - dip["position_fraction_true"]).astype(float).tolist()
    return _precision_line(right, n, err), right, n, err


def _precision_line(right: int, n: int, err: list[float]) -> str:
    lo, hi = wilson_interval(right, n)
    e = np.asarray(err, dtype=float)
    rms = float(np.sqrt(np.mean(e**2))) if e.size else float("nan")
    bias = float(np.mean(e)) if e.size else float("nan")
    return (
        f"DIP A/B {right}/{n} (95 % CI {100 * lo:.0f}–{100 * hi:.0f} %); position error "
        f"RMS {rms:.3f}, mean {bias:+.3f} of the link"
    )


def _effects(label: str, fx: Effects) -> Effects:
    """The corpus's effects with the base current noise where it is not the effect."""
    if label != "noise 5 mA" and not label.startswith("all"):
        return dataclasses.replace(fx, noise_a=BASE_NOISE)
    return fx


def dip_rows(root: Path, n: int, only: str, workers: int) -> None:
    """The DIP's own corpora: ``n`` closings per effect, every one touching the last link
    at fractions 0.1–0.9 (the mixed corpora hold only 4–9 DIP contacts each), scored after
    calibrate; with the DIP A/B of the contacts at least 0.1 from the boundary."""
    cfg = load_pipeline()
    print(f"\n== DIP only: {n} closings per corpus, all on the last link (after calibrate)")
    print(HEADER)
    right = total = 0
    errors: list[float] = []
    for k, (label, fx) in enumerate(CORPORA):
        if only not in label:
            continue
        corpus = root / f"dip{k}"
        t_gen = _corpus(corpus, n, 8800 + k, _effects(label, fx), workers, links=(7,))
        cal, _ = _calibrated(corpus, cfg, corpus / "k")
        print(_row(f"{label}: DIP only", _score(corpus, cal, corpus / "a")))
        far = dip_away_from_boundary(corpus, corpus / "a" / "estimates")
        line, r, m, err = dip_precision(corpus, corpus / "a" / "estimates")
        right, total, errors = right + r, total + m, errors + err
        print(f"{'':<34} {far}; engine {t_gen:.0f} s")
        print(f"{'':<34} {line}")
        sys.stdout.flush()
    print(f"{'DIP-only corpora together':<34} {_precision_line(right, total, errors)}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=48, help="closings per corpus")
    ap.add_argument("--out", default="", help="folder for the corpora (default: a temp dir)")
    ap.add_argument("--only", default="", help="only the corpora whose label contains this")
    ap.add_argument("--workers", type=int, default=2, help="processes generating closings")
    ap.add_argument("--wrong", action="store_true", help="list the wrong calls of each corpus")
    ap.add_argument("--dip", type=int, default=32, help="closings per DIP-only corpus (0: none)")
    opts = ap.parse_args(argv)
    cfg = load_pipeline()
    tmp = None if opts.out else tempfile.TemporaryDirectory(prefix="softcontact-engine-")
    root = Path(opts.out or tmp.name)
    t_all = time.perf_counter()
    print("== estimator on the independent contact engine (engine -> CSV -> calibrate, ingest,")
    print(
        f"   estimate -> report metrics); {opts.n} closings per corpus, 1 kHz, k_pen {K_PEN:g} N/mm"
    )
    print(LEGEND)
    print(
        "Here: no 'before' rows; 'true finger' is the engine's true_pipeline.toml, 'mode' and\n"
        "K_c's truth the engine's (K_c MAE against the frictionless model at the label)."
    )
    print(HEADER)
    for k, (label, fx) in enumerate(CORPORA):
        if opts.only not in label:
            continue
        fx = _effects(label, fx)
        corpus = root / f"c{k}"
        t_gen = _corpus(corpus, opts.n, 4200 + k, fx, opts.workers)
        t0 = time.perf_counter()
        cal, note = _calibrated(corpus, cfg, corpus / "k")
        after = _score(corpus, cal, corpus / "a")
        true = _score(corpus, load_pipeline(corpus / "true_pipeline.toml"), corpus / "t")
        t_score = time.perf_counter() - t0
        print(_row(f"{label}: after calibrate", after))
        print(_row(f"{label}: true finger", true))
        dips = [dip_away_from_boundary(corpus, corpus / t / "estimates") for t in ("a", "t")]
        print(f"{'':<34} calibrate: {note}; engine {t_gen:.0f} s, score {t_score:.0f} s")
        print(f"{'':<34} {dips[0]} (true finger {dips[1].split()[-1]})")
        if opts.wrong:
            with pd.option_context("display.width", 250, "display.max_columns", 30):
                for tag in ("a", "t"):
                    w = wrong_cases(corpus, corpus / tag / "estimates")
                    if len(w):
                        print(f"   wrong ({'calibrated' if tag == 'a' else 'true finger'}):")
                        print(w.round(3).to_string(index=False))
        sys.stdout.flush()
    if opts.dip:
        dip_rows(root, opts.dip, opts.only, opts.workers)
    print(f"total {time.perf_counter() - t_all:.0f} s")
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
