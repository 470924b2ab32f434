"""Accuracy and speed benchmark of the estimator on real-finger effects. Run by `make bench`.

Everything goes through the real pipeline: `simulate` writes logs in every format with one
effect switched on (or all of them), `ingest` reads them back from disk, `estimate` runs,
and the report's own metric functions score the estimates against the labels and the
simulator's truth. Each effect is scored twice, as a user meets it:

- **before**: estimated with the shipped nominal pipeline;
- **after**: `calibrate` on one free closing (with its opening) of that corpus's finger,
  then estimated with the pipeline file it writes.

Rows: the nominal corpus; finger lag 20 / 80 / 200 ms; current noise 2 / 5 / 8 mA;
finger-object friction μ 0 / 0.3 / 0.6; friction current ±50 % from log to log; springs
and preloads ±10 % off nominal; all effects at once. Then the compute time of estimating
one closing of 3–7 s at 1 kHz (four closings: both drives, DIP, MCP and PIP contacts),
per 6 s of closing, against the target of 1 ms.

    python bench/bench_estimate.py [--quick] [--speed-only]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from softcontact.config import PipelineConfig, load_pipeline  # noqa: E402
from softcontact.estimate.calibrate import run_calibrate  # noqa: E402
from softcontact.estimate.commands import run_estimate  # noqa: E402
from softcontact.ingest.commands import run_ingest  # noqa: E402
from softcontact.model import FingerModel  # noqa: E402
from softcontact.progress import NULL  # noqa: E402
from softcontact.report import inputs, metrics  # noqa: E402
from softcontact.signal.actuation import actuation_arrays  # noqa: E402
from softcontact.sim.commands import run_simulate, simulate_closing  # noqa: E402


def _score(corpus: Path, cfg: PipelineConfig, work: Path) -> dict[str, float]:
    ing = work / "ingested"
    est = work / "estimates"
    run_ingest([corpus / "logs"], cfg, ing, force=True, progress=NULL)
    t0 = time.perf_counter()
    res = run_estimate(ing, cfg, est, force=True)
    model = FingerModel.from_config(cfg.finger)
    per_log = metrics.per_log_table(
        inputs.read_contacts(est),
        inputs.read_labels(
            corpus / "labels.csv",
            link_phalanx=model.phalanx,
            default_finger=cfg.finger.name,
            dip_boundary=cfg.estimate.dip_ab_boundary,
        ),
        inputs.read_truth(corpus / "truth.csv"),
        model,
    )
    s = metrics.summary_table(per_log).set_index(["section", "group", "metric"])
    wrong = per_log["verdict"].isin(["wrong phalanx", "wrong DIP position", "false alarm"])
    confident_wrong = int((wrong & (per_log["status"] == "ok")).sum())

    def get(sec: str, grp: str, met: str, col: str = "value") -> float:
        try:
            return float(s.loc[(sec, grp, met), col])
        except KeyError:
            return float("nan")

    return {
        "n": len(per_log),
        "detection": get("detection", "true_contact", "detected_rate"),
        "false_alarms": get("detection", "no_contact", "false_alarm_rate", "count"),
        "no_contact_n": get("detection", "no_contact", "false_alarm_rate", "n"),
        "phalanx": get("success", "phalanx", "success_rate"),
        "dip_ab": get("success", "dip_position", "success_rate"),
        "median_dt_ms": 1e3 * get("timing", "contact_time", "median_abs_error"),
        "p90_dt_ms": 1e3 * get("timing", "contact_time", "p90_abs_error"),
        **{
            f"kc_{k}_{m}": get("kc", g, m)
            for k, g in (("mcp", "MCP"), ("pip", "PIP"), ("dip", "DIP"), ("all", "all"))
            for m in ("mae", "sd")
        },
        "kc_rel_mae": get("kc", "all", "rel_mae"),
        "ambiguous": get("outcome", "ambiguous", "count"),
        "confident_wrong": confident_wrong,
        "contact_mode": get("success", "contact_mode", "success_rate"),
        "estimate_s": time.perf_counter() - t0,
        "compute_s": float(res.summary.get("compute_s", float("nan"))),
    }


def _calibrated(corpus: Path, cfg: PipelineConfig, work: Path) -> tuple[PipelineConfig, str]:
    """`softcontact calibrate` on the corpus's first free closing; the pipeline it writes."""
    out = work / "calibrated.toml"
    t0 = time.perf_counter()
    res = run_calibrate([corpus / "calibration" / "free_000.csv"], cfg, out)
    took = time.perf_counter() - t0
    if res.exit_code != 0:
        return cfg, f"calibrate failed: {res.text.strip().splitlines()[-1]}"
    cal = load_pipeline(out)
    return cal, (
        f"eta {cal.actuator.efficiency:.3f}, i_f {cal.actuator.friction_current_a * 1e3:.1f} mA, "
        f"{_lag_found(res.summary['values']['lag_time_constant_s'], corpus)}; {took:.1f} s"
    )


def _lag_found(lag: dict, corpus: Path) -> str:
    """calibrate's lag ± SD against the corpus's true one (its true_pipeline.toml)."""
    true = corpus / "true_pipeline.toml"
    tau = load_pipeline(true).finger.lag_time_constant_s if true.is_file() else None
    truth = "" if tau is None else f" (true {tau * 1e3:.0f} ms)"
    if not lag["determined"]:
        return f"lag not determined, left at {lag['value'] * 1e3:.0f} ms{truth}"
    sd = float(lag["sd"] or 0.0)
    if tau is not None and sd > 0:
        truth = f" (true {tau * 1e3:.0f} ms, z {(lag['value'] - tau) / sd:+.1f})"
    return f"lag {lag['value'] * 1e3:.0f} ± {sd * 1e3:.0f} ms{truth}"


def _i(x: float) -> int:
    return 0 if not np.isfinite(x) else int(x)


def _row(label: str, r: dict[str, float]) -> str:
    return (
        f"{label:<34} {int(r['n']):>4} {r['detection']:>7.1%} "
        f"{_i(r['false_alarms']):>3}/{_i(r['no_contact_n']):<3} {r['phalanx']:>7.1%} "
        f"{r['dip_ab']:>7.1%} {r['median_dt_ms']:>7.1f} {r['kc_all_mae']:>8.2f} "
        f"{r['kc_rel_mae']:>6.1%} {_i(r['ambiguous']):>5} {_i(r['confident_wrong']):>5} "
        f"{r['contact_mode']:>6.1%}"
    )


HEADER = (
    f"{'corpus':<34} {'n':>4} {'detect':>7} {'FA':>7} {'phalanx':>7} {'DIP A/B':>7} "
    f"{'|dt| ms':>7} {'K_c MAE':>8} {'rel':>6} {'ambig':>5} {'wrong':>5} {'mode':>6}"
)
LEGEND = (
    "detect: true contacts found; FA: false alarms / closings without contact; phalanx and\n"
    "DIP A/B: right calls among detected true (DIP) contacts; |dt|: median contact-time error;\n"
    "K_c MAE: |measured - model at the label| (N·mm/rad) and relative; ambig: calls flagged\n"
    "ambiguous; wrong: wrong calls with status ok (confident and wrong); mode: contact_mode\n"
    "equal to the simulator's at first contact. Rows: 'before' with the shipped nominal\n"
    "pipeline, 'after calibrate' with the file `calibrate` writes from the corpus's first free\n"
    "closing, 'true finger' with the simulator's own true_pipeline.toml (the estimator alone)."
)

#: (label, simulate effects, noise mA); every corpus also writes one free closing.
_NOMINAL_NOISE_MA = 2.0
EFFECTS: list[tuple[str, dict[str, float], float]] = [
    ("nominal", {}, _NOMINAL_NOISE_MA),
    ("lag 20 ms", {"lag_s": 0.02}, _NOMINAL_NOISE_MA),
    ("lag 80 ms", {"lag_s": 0.08}, _NOMINAL_NOISE_MA),
    ("lag 200 ms", {"lag_s": 0.2}, _NOMINAL_NOISE_MA),
    ("noise 2 mA", {}, 2.0),
    ("noise 5 mA", {}, 5.0),
    ("noise 8 mA", {}, 8.0),
    ("friction mu 0", {"contact_friction": 0.0}, _NOMINAL_NOISE_MA),
    ("friction mu 0.3", {"contact_friction": 0.3}, _NOMINAL_NOISE_MA),
    ("friction mu 0.6", {"contact_friction": 0.6}, _NOMINAL_NOISE_MA),
    ("friction current +-50 %", {"friction_spread": 0.5}, _NOMINAL_NOISE_MA),
    ("finger +-10 %", {"finger_spread": 0.1}, _NOMINAL_NOISE_MA),
    (
        "all: lag 80, 5 mA, mu 0.3, +-50 %, +-10 %",
        {"lag_s": 0.08, "contact_friction": 0.3, "friction_spread": 0.5, "finger_spread": 0.1},
        5.0,
    ),
]

#: Targets of the real-finger effects, after calibration (all effects: phalanx, DIP only).
EACH_TARGETS = {"detection": 0.99, "phalanx": 0.97, "dip_ab": 0.95}
ALL_TARGETS = {"phalanx": 0.95, "dip_ab": 0.90}


def _simulate(args: tuple[PipelineConfig, Path, int, int, float, dict[str, float]]) -> Path:
    cfg, out, n, seed, noise_ma, effects = args
    run_simulate(
        cfg,
        out,
        n=n,
        seed=seed,
        fmt="mixed",
        noise_ma=noise_ma,
        fingers=1,
        calibration_logs=1,
        **effects,
    )
    return out


def _verdict(label: str, r: dict[str, float]) -> str:
    """Whether a row after calibrate meets its targets; on every row, none of its wrong
    calls may have status ``ok`` (where the physics cannot tell, ``ambiguous``)."""
    if label == "nominal":
        ok = r["detection"] == 1 and r["phalanx"] == 1 and r["dip_ab"] == 1
        return "100 % on every call: " + ("met" if ok else "MISSED")
    targets = ALL_TARGETS if label.startswith("all") else EACH_TARGETS
    missed = [k for k, v in targets.items() if not r[k] >= v]
    if r["confident_wrong"] != 0:
        missed.append("confident_wrong")
    if not label.startswith("all"):
        if r["false_alarms"] != 0:
            missed.append("false_alarms")
        if not r["median_dt_ms"] <= 10.0:
            missed.append("median_dt")
    return "targets met" if not missed else "MISSED: " + ", ".join(missed)


#: The closings of the speed figure: (label, simulate_closing keywords), 1 kHz, one contact
#: each, both drives, a DIP, an MCP and a PIP contact.
SPEED_CLOSINGS: list[tuple[str, dict]] = [
    ("DIP A, current ramp", dict(link=7, fraction=0.4, ta_contact_nmm=18.0, drive="ramp")),
    ("DIP B, position servo", dict(link=7, fraction=0.8, ta_contact_nmm=16.0, drive="servo")),
    ("MCP, current ramp", dict(link=2, fraction=0.5, ta_contact_nmm=15.0, drive="ramp")),
    ("PIP, position servo", dict(link=5, fraction=0.5, ta_contact_nmm=20.0, drive="servo")),
]
#: Target: compute per 6 s of a 1 kHz closing.
SPEED_TARGET_MS_PER_6S = 1.0


def _speed(cfg: PipelineConfig) -> list[tuple[str, float, float]]:
    """(label, duration s, CPU ms of one estimate) per closing of SPEED_CLOSINGS: the
    process time of ``estimate_finger`` on the ingested arrays (the estimator's compute,
    without reading or writing), median of 60 runs."""
    from softcontact.estimate import EstimatorContext, estimate_finger

    ctx = EstimatorContext.from_pipeline(cfg)
    out = []
    for seed, (label, kw) in enumerate(SPEED_CLOSINGS, start=7):
        log = simulate_closing(cfg, radius_mm=8.0, seed=seed, **kw)
        a = actuation_arrays(log.t_s, log.current_a, log.position_rad, cfg)
        args = (log.t_s, log.current_a, log.position_rad, a["ta_nmm"], a["theta_a_rad"])
        args = (*args, a["direction"])
        times = []
        for _ in range(60):
            t0 = time.process_time()
            estimate_finger(*args, ctx=ctx)
            times.append(time.process_time() - t0)
        duration = float(log.t_s[-1] - log.t_s[0])
        out.append((label, duration, 1e3 * float(np.median(times))))
    return out


def print_speed(cfg: PipelineConfig) -> bool:
    """Print the estimator's compute per closing and per 6 s of closing; True when met."""
    rows = _speed(cfg)
    print("\n== speed: CPU time of estimate_finger per closing (1 kHz; median of 60 runs)")
    per6 = []
    for label, duration, ms in rows:
        per6.append(ms * 6.0 / duration)
        print(f"  {label:<24} {duration:5.1f} s  {ms:6.2f} ms  = {per6[-1]:5.2f} ms per 6 s")
    med = float(np.median(per6))
    ok = med <= SPEED_TARGET_MS_PER_6S
    print(
        f"  median {med:.2f} ms per 6 s of closing, target <= {SPEED_TARGET_MS_PER_6S:g} ms: "
        f"{'met' if ok else 'MISSED'}"
    )
    return ok


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small corpora (a smoke run)")
    ap.add_argument("--only", default="", help="only the corpora whose label contains this")
    ap.add_argument("--n", type=int, default=0, help="logs per corpus (default 48; quick 16)")
    ap.add_argument("--speed-only", action="store_true", help="only the compute time")
    opts = ap.parse_args(argv)
    if opts.speed_only:
        print_speed(load_pipeline())
        return 0
    n = opts.n or (16 if opts.quick else 96)
    effects = [e for e in EFFECTS if opts.only in e[0]]
    cfg = load_pipeline()
    print("== estimator on real-finger effects (simulate -> files -> ingest -> estimate -> report)")
    with tempfile.TemporaryDirectory(prefix="softcontact-bench-") as tmp:
        work = Path(tmp)
        # Each corpus keeps its seed (from its place in EFFECTS) whatever --only selects.
        jobs = [
            (cfg, work / f"c{k}", n, 900 + EFFECTS.index(e), e[2], e[1])
            for k, e in enumerate(effects)
        ]
        t0 = time.perf_counter()
        with ProcessPoolExecutor(max_workers=2) as pool:
            list(pool.map(_simulate, jobs))
        print(f"simulated {sum(j[2] for j in jobs)} logs in {time.perf_counter() - t0:.0f} s")
        print(LEGEND)
        print(HEADER)
        for k, (label, _, _) in enumerate(effects):
            corpus = work / f"c{k}"
            before = _score(corpus, cfg, work / f"b{k}")
            cal, note = _calibrated(corpus, cfg, work / f"k{k}")
            after = _score(corpus, cal, work / f"a{k}")
            print(_row(f"{label}: before", before))
            print(_row(f"{label}: after calibrate", after) + f"  {_verdict(label, after)}")
            print(f"{'':<34} calibrate: {note}")
            true = load_pipeline(corpus / "true_pipeline.toml")
            print(_row(f"{label}: true finger", _score(corpus, true, work / f"t{k}")))
    print_speed(cfg)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
