"""Accuracy and speed benchmark of the estimator (issue 5, item 6). Run by `make bench`.

Everything goes through the real pipeline: `simulate` writes logs in every format, `ingest`
reads them back from disk, `estimate` runs, and the report's own metric functions score the
estimates against the labels and the simulator's truth. Figures printed:

1. the default corpus (200 logs, default noise): contact detection, false alarms on
   no-contact closings, phalanx and DIP A/B accuracy, median |contact-time error|, K_c MAE
   and SD against the model per phalanx and along the DIP;
2. the same figures for current noise 0.5, 1, 2, 4 and 8 mA;
3. a 10 % efficiency error (the finger's gearhead 10 % better or worse than the pipeline
   says) estimated raw, with the estimator's self-calibration, and after
   `softcontact calibrate` on one free closing of that finger;
4. the compute time of estimating one ~6 s, 1 kHz log.

    python bench/bench_estimate.py [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from softcontact.config import PipelineConfig, load_pipeline  # noqa: E402
from softcontact.estimate.calibrate import fit_calibration, write_calibrated_pipeline  # noqa: E402
from softcontact.estimate.commands import run_estimate  # noqa: E402
from softcontact.ingest.commands import run_ingest  # noqa: E402
from softcontact.model import FingerModel  # noqa: E402
from softcontact.progress import NULL  # noqa: E402
from softcontact.report import inputs, metrics  # noqa: E402
from softcontact.signal.actuation import actuation_arrays  # noqa: E402
from softcontact.sim.commands import run_simulate, simulate_closing  # noqa: E402

TARGETS = {
    "detection": (">=", 0.99),
    "false_alarms": ("==", 0),
    "phalanx": (">=", 0.95),
    "dip_ab": (">=", 0.95),
    "median_dt_ms": ("<=", 10.0),
}


def _with_efficiency(cfg: PipelineConfig, eta: float) -> PipelineConfig:
    return cfg.replace(actuator=dataclasses.replace(cfg.actuator, efficiency=eta))


def _with_lag(cfg: PipelineConfig, lag_s: float) -> PipelineConfig:
    return cfg.replace(simulate=dataclasses.replace(cfg.simulate, lag_s=lag_s))


def _simulate(args: tuple[PipelineConfig, Path, int, int, float | None]) -> Path:
    cfg, out, n, seed, noise_ma = args
    run_simulate(cfg, out, n=n, seed=seed, fmt="mixed", noise_ma=noise_ma, fingers=1)
    return out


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
            corpus / "labels.csv", link_phalanx=model.phalanx, default_finger=cfg.finger.name
        ),
        inputs.read_truth(corpus / "truth.csv"),
        model,
    )
    s = metrics.summary_table(per_log).set_index(["section", "group", "metric"])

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
        "estimate_s": time.perf_counter() - t0,
        "compute_s": float(res.summary.get("compute_s", float("nan"))),
    }


def _calibrated(cfg_true: PipelineConfig, cfg: PipelineConfig, work: Path) -> PipelineConfig:
    """`softcontact calibrate`'s fit on one free closing of the mis-specified finger."""
    log = simulate_closing(cfg_true, link=None, drive="servo", seed=99)
    a = actuation_arrays(log.t_s, log.current_a, log.position_rad, cfg)
    act = cfg.actuator
    fit = fit_calibration(
        log.current_a,
        a["theta_a_rad"],
        a["direction"],
        model=FingerModel.from_config(cfg.finger),
        gear_ratio=act.gear_ratio,
        torque_constant_mnm_per_a=act.torque_constant_mnm_per_a,
        spool_radius_mm=act.spool_radius_mm,
    )
    out = work / "calibrated.toml"
    write_calibrated_pipeline(cfg, fit, out)
    return load_pipeline(out)


def _i(x: float) -> int:
    return 0 if not np.isfinite(x) else int(x)


def _row(label: str, r: dict[str, float]) -> str:
    kc = " ".join(
        f"{r[f'kc_{p}_mae']:>5.2f}/{r[f'kc_{p}_sd']:<5.2f}" for p in ("mcp", "pip", "dip")
    )
    return (
        f"{label:<28} {int(r['n']):>4} {r['detection']:>6.1%} "
        f"{_i(r['false_alarms']):>3}/{_i(r['no_contact_n']):<3} {r['phalanx']:>6.1%} "
        f"{r['dip_ab']:>6.1%} {r['median_dt_ms']:>6.1f} "
        f"{kc} {r['kc_rel_mae']:>5.1%} {_i(r['ambiguous']):>4}"
    )


HEADER = (
    f"{'corpus':<28} {'n':>4} {'detect':>6} {'FA':>7} {'phalanx':>6} {'DIP AB':>6} "
    f"{'|dt|ms':>6} {'K_c MCP MAE/SD':>11} {'PIP':>11} {'DIP':>11} {'relMAE':>6} {'ambig':>5}"
)


def _speed(cfg: PipelineConfig) -> tuple[float, int]:
    from softcontact.estimate import EstimatorContext, estimate_finger

    log = simulate_closing(
        cfg, link=7, fraction=0.4, ta_contact_nmm=18.0, radius_mm=8.0, drive="ramp", seed=7
    )
    a = actuation_arrays(log.t_s, log.current_a, log.position_rad, cfg)
    ctx = EstimatorContext.build(FingerModel.from_config(cfg.finger), cfg.actuator, cfg.estimate)
    args = (log.t_s, log.current_a, log.position_rad, a["ta_nmm"], a["theta_a_rad"], a["direction"])
    times = []
    for _ in range(60):
        t0 = time.process_time()
        estimate_finger(*args, ctx=ctx)
        times.append(time.process_time() - t0)
    return float(np.median(times)), int(log.t_s.size)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small corpora (a smoke run)")
    opts = ap.parse_args(argv)
    n_main, n_sweep = (40, 20) if opts.quick else (200, 60)
    cfg = load_pipeline()
    noises = [0.5, 1.0, 2.0, 4.0, 8.0]
    etas = [0.77, 0.63]
    lags = [0.03, 0.06]  # model.md §7: damping lags θ_a a few hundredths of a rad at 0.5 rad/s
    print("== estimator accuracy (simulate -> files -> ingest -> estimate -> report metrics)")
    with tempfile.TemporaryDirectory(prefix="softcontact-bench-") as tmp:
        work = Path(tmp)
        jobs = [(cfg, work / "main", n_main, 2026, None)]
        jobs += [(cfg, work / f"noise{x}", n_sweep, 300 + k, x) for k, x in enumerate(noises)]
        jobs += [
            (_with_efficiency(cfg, e), work / f"eta{e}", n_sweep, 400 + k, None)
            for k, e in enumerate(etas)
        ]
        jobs += [
            (_with_lag(cfg, lag), work / f"lag{lag}", n_sweep, 500 + k, None)
            for k, lag in enumerate(lags)
        ]
        t0 = time.perf_counter()
        with ProcessPoolExecutor(max_workers=2) as pool:
            list(pool.map(_simulate, jobs))
        print(f"simulated {sum(j[2] for j in jobs)} logs in {time.perf_counter() - t0:.0f} s")
        print(HEADER)
        main_r = _score(work / "main", cfg, work / "s_main")
        print(_row(f"default noise ({cfg.simulate.current_noise_a * 1e3:g} mA)", main_r))
        print("-- current noise sweep")
        for x in noises:
            print(_row(f"noise {x:g} mA", _score(work / f"noise{x}", cfg, work / f"s_n{x}")))
        print("-- 10 % efficiency error (pipeline says 0.70)")
        no_self = cfg.replace(estimate=dataclasses.replace(cfg.estimate, self_calibrate=False))
        for e in etas:
            corpus = work / f"eta{e}"
            true = _with_efficiency(cfg, e)
            cal = _calibrated(true, cfg, work / f"cal{e}")
            cal_no_self = cal.replace(estimate=no_self.estimate)
            print(_row(f"eta {e}: uncorrected", _score(corpus, no_self, work / f"a{e}")))
            print(_row(f"eta {e}: self-calibrated", _score(corpus, cfg, work / f"b{e}")))
            print(
                _row(
                    f"eta {e}: calibrate (eta={cal.actuator.efficiency:.3f})",
                    _score(corpus, cal_no_self, work / f"c{e}"),
                )
            )
        print("-- finger damping: first-order lag of θ_a behind the quasi-static curve")
        for lag in lags:
            print(_row(f"lag {lag * 1e3:g} ms", _score(work / f"lag{lag}", cfg, work / f"l{lag}")))
        print("\n== targets at default noise")
        ok_all = True
        for key, (op, val) in TARGETS.items():
            got = main_r[key]
            ok = {"<=": got <= val, ">=": got >= val, "==": got == val}[op]
            ok_all &= bool(ok)
            print(f"  {key:<14} {got:10.4g}  target {op} {val:<6g} {'met' if ok else 'MISSED'}")
        print("  paper (K_c MAE / SD): per phalanx 0.37 / 0.22, along the DIP 0.53 / 0.45")
    med, n = _speed(cfg)
    ok = med <= 0.005
    print(
        f"\n== speed: estimate of one {n}-sample log ({n / 1000:.1f} s at 1 kHz): "
        f"{med * 1e3:.2f} ms CPU (median of 60), target <= 5 ms: {'met' if ok else 'MISSED'}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
