"""The report's files: PNGs that decode and show something, an index.html whose every link
resolves, trace selection, atomic replacement, and the guards on the output folder."""

from __future__ import annotations

import json
import shutil
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlparse

import matplotlib.image as mpimg
import numpy as np
import pytest
from typer.testing import CliRunner

from softcontact.cli import app
from softcontact.errors import InputError, OutputError, UsageError
from softcontact.report.commands import run_report
from tests.report.conftest import CASES
from tests.report.report_fakes import CFG, build, write_estimate_manifest


def _not_blank(path: Path) -> None:
    img = mpimg.imread(path)  # decodes the PNG
    assert img.ndim == 3
    assert min(img.shape[:2]) > 200
    rgb = img[..., :3]
    non_white = np.mean(np.any(rgb < 0.9, axis=-1))
    assert non_white > 0.02, f"{path.name}: {non_white:.3%} non-white pixels"
    assert rgb.std() > 0.05


class _Links(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.links: list[str] = []
        self.tags: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        for k, v in attrs:
            if k in ("href", "src") and v:
                self.links.append(v)


def _links(out: Path) -> _Links:
    p = _Links()
    p.feed((out / "index.html").read_text(encoding="utf-8"))
    return p


@pytest.mark.parametrize(
    "name",
    ["success_rates.png", "kc_scatter.png", "confusion.png", "kc_distribution.png"],
)
def test_summary_pictures_decode_and_are_not_blank(report, name):
    out, _ = report
    _not_blank(out / name)


def test_trace_pictures(report):
    out, res = report
    traces = sorted((out / "traces").glob("*.png"))
    assert len(traces) == 11 == res.summary["n_traces"]
    assert (out / "traces" / "c05__index.png") in traces
    for p in traces[:3]:
        _not_blank(p)


def test_every_link_and_image_resolves(report):
    out, _ = report
    p = _links(out)
    assert "script" not in p.tags
    assert len(p.links) > 15
    imgs = 0
    for link in p.links:
        u = urlparse(link)
        assert not u.scheme, f"not a relative link: {link}"
        assert not u.netloc, f"not a relative link: {link}"
        assert not link.startswith("/"), link
        target = out / unquote(u.path)
        assert target.is_file(), link
        imgs += link.endswith(".png")
    # every PNG written is shown
    pngs = {str(p.relative_to(out)) for p in out.rglob("*.png")}
    assert pngs <= {unquote(x) for x in p.links}
    assert imgs >= len(pngs)


def test_index_contents(report):
    out, _ = report
    page = (out / "index.html").read_text(encoding="utf-8")
    assert page.index("Success rates") < page.index("K_c against the model")
    assert "80.0 %" in page
    assert "8/10" in page
    assert "dr_hand_index" in page  # provenance
    for word in ("m12", "u11", "no estimate", "unlabelled"):  # reported, not dropped
        assert word in page


def test_no_labels_page_links(report_nolabels):
    out, _ = report_nolabels
    p = _links(out)
    for link in p.links:
        assert (out / unquote(urlparse(link).path)).is_file(), link
    assert len(list((out / "traces").glob("*.png"))) == 2
    _not_blank(out / "kc_distribution.png")
    page = (out / "index.html").read_text(encoding="utf-8")
    assert "No labels were given" in page


def test_trace_choice_wrong_calls_first(folder, tmp_path):
    _, est, labels = folder
    res = run_report(est, CFG, tmp_path / "r", labels=labels, max_traces=3)
    names = sorted(p.name for p in (tmp_path / "r" / "traces").glob("*.png"))
    # wrong calls in log_id order: c04 (phalanx), c06 (DIP position), c08 (missed), n10
    assert names == ["c04__index.png", "c06__index.png", "c08__index.png"]
    assert res.summary["n_traces"] == 3
    res = run_report(est, CFG, tmp_path / "r0", labels=labels, max_traces=0)
    assert not (tmp_path / "r0" / "traces").exists()


def test_missing_trace_is_a_note_not_a_failure(tmp_path):
    cases = [c.__class__(**{**c.__dict__, "trace": c.log_id != "c01"}) for c in CASES[:3]]
    est, labels = build(tmp_path, cases)
    res = run_report(est, CFG, tmp_path / "r", labels=labels, max_traces=5)
    assert res.summary["n_traces"] == 2
    assert any("no trace" in n for n in res.summary["notes"])


def test_failed_run_leaves_previous_report(folder, tmp_path):
    _, est, labels = folder
    out = tmp_path / "r"
    run_report(est, CFG, out, labels=None, max_traces=0)
    before = (out / "index.html").read_bytes()
    bad = tmp_path / "bad.csv"
    bad.write_text(labels.read_text().replace("c03,index,true", "c03,index,maybe"))
    with pytest.raises(InputError):
        run_report(est, CFG, out, labels=bad, max_traces=0)
    assert (out / "index.html").read_bytes() == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".staging")]
    # a rerun replaces the old report whole
    run_report(est, CFG, out, labels=labels, max_traces=0)
    assert (out / "confusion.parquet").is_file()


def test_out_guards(folder, tmp_path):
    root, est, labels = folder
    with pytest.raises(UsageError, match="estimates"):
        run_report(est, CFG, est, labels=None, max_traces=0)
    with pytest.raises(UsageError, match="estimates"):
        run_report(est, CFG, root, labels=None, max_traces=0)
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("keep me")
    with pytest.raises(OutputError, match="not written by softcontact"):
        run_report(est, CFG, foreign, labels=None, max_traces=0)
    assert (foreign / "thesis.tex").read_text() == "keep me"
    lab_dir = tmp_path / "lab"
    lab_dir.mkdir()
    shutil.copy(labels, lab_dir / "labels.csv")
    with pytest.raises(UsageError, match="labels"):
        run_report(est, CFG, tmp_path, labels=lab_dir / "labels.csv", max_traces=0)


def test_cli_json_and_error_line(folder, tmp_path):
    _, est, labels = folder
    runner = CliRunner()
    r = runner.invoke(
        app,
        [
            "report",
            str(est),
            "--out",
            str(tmp_path / "r"),
            "--labels",
            str(labels),
            "--json",
            "--max-traces",
            "0",
        ],
    )
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    assert s["success"]["contact_detection"]["count"] == 8
    bad = tmp_path / "bad.csv"
    bad.write_text(labels.read_text().replace("c03,index,true,5", "c03,index,true,9"))
    r = runner.invoke(
        app, ["report", str(est), "--out", str(tmp_path / "r2"), "--labels", str(bad)]
    )
    assert r.exit_code == 1
    assert "Traceback" not in r.output
    assert "line 4: link 9 out of range 1-7" in r.output


def test_without_truth_no_timing_and_a_note(tmp_path):
    est, labels = build(tmp_path, CASES[:4], truth=False)
    res = run_report(est, CFG, tmp_path / "r", labels=labels, max_traces=0)
    assert res.summary["timing"] == {}
    assert any("No truth.csv" in n for n in res.summary["notes"])
    assert res.summary["success"]["phalanx"]["count"] == 3  # c04 called MCP


def test_empty_estimates(tmp_path):
    import pyarrow.parquet as pq

    from softcontact.schema import CONTACTS

    pq.write_table(CONTACTS.empty_table(), tmp_path / "contacts.parquet")
    write_estimate_manifest(tmp_path)
    res = run_report(tmp_path, CFG, tmp_path / "r", labels=None, max_traces=3)
    assert res.summary["coverage"]["estimates"] == 0
    assert "no estimates" in res.text
    _not_blank(tmp_path / "r" / "kc_distribution.png")


def test_the_learned_friction_prior_and_gain_are_notes(tmp_path):
    """An estimate that learned its friction prior and a finger's gain says so on the page;
    one that did not (the fakes' manifest) has no such note."""
    import json

    est, labels = build(tmp_path, CASES[:3])
    res = run_report(est, CFG, tmp_path / "plain", labels=labels, max_traces=0)
    assert not any("friction prior" in n or "gain" in n for n in res.summary["notes"])
    manifest = json.loads((est / "manifest.json").read_text())
    manifest["run_gain"] = {
        "index": {"closings": 9, "mean": 1.012, "mean_sd": 0.004, "tau": 0.0, "outliers": 1}
    }
    manifest["friction_prior"] = {
        "coefficients": [0.0, 0.6], "weights": [0.8, 0.2], "prior": [0.5, 0.5],
        "contacts": 7, "steps": 40,
    }  # fmt: skip
    (est / "manifest.json").write_text(json.dumps(manifest))
    res = run_report(est, CFG, tmp_path / "learned", labels=labels, max_traces=0)
    page = (tmp_path / "learned" / "index.html").read_text(encoding="utf-8")
    assert "friction prior from 7 contacts: μ 0 0.80, 0.6 0.20" in page
    assert "finger index corrected by the gain 1.012 ± 0.004 from 9 closings" in page
