"""Tests of ``blendvision compare`` through ``blendvision.cli.main``."""

from __future__ import annotations

import base64
import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose

from blendvision.cli import main
from test_compare import FPS, peak_series

URL = re.compile(r"https?://|src=[\"']//|url\(")


def write_measured(folder: Path, *, label: str | None = None, period_s=12.0, duration_s=60.0, rpm=5.0):
    """An ``analyze``-like folder: concentration.csv (+ summary.json with label and rpm)."""
    folder.mkdir(parents=True)
    t = np.arange(0.0, duration_s, 1.0 / FPS)
    c = peak_series(t, period_s=period_s)
    pd.DataFrame({"frame": np.arange(t.size), "time_s": t, "marker_px": np.round(c * 1000),
                  "window_px": 1000, "concentration": c}).to_csv(folder / "concentration.csv", index=False)
    summary = {"rpm": rpm, "half_window": {"samples": 150, "seconds": 5.0}}
    if label:
        summary["label"] = label
    (folder / "summary.json").write_text(json.dumps(summary))
    return folder


def write_simulated(folder: Path, *, lag_s=2.0, label=None, model="parabolic", period_s=12.0, scale=0.6):
    """A ``simulate``-like folder: series.csv whose clock starts ``lag_s`` after the measured one."""
    folder.mkdir(parents=True)
    ts = np.arange(0.0, 55.0, 0.05)
    c = scale * peak_series(ts + lag_s, period_s=period_s)
    pd.DataFrame({"time_s": ts, "concentration": c, "variance": np.nan, "rsd": np.nan}).to_csv(
        folder / "series.csv", index=False)
    summary = {"model": model, "rpm": 5.0}
    if label:
        summary["label"] = label
    (folder / "summary.json").write_text(json.dumps(summary))
    return folder


def lookup(doc, key):
    value = doc
    for part in key.split("."):
        value = value[int(part)] if isinstance(value, list) else value[part]
    return value


def check_report(out: Path) -> dict:
    """The report folder's invariants; returns comparison.json."""
    doc = json.loads((out / "comparison.json").read_text())
    page = (out / "report.html").read_text(encoding="utf-8")
    assert not URL.search(page)
    embedded = sorted(base64.b64decode(e) for e in re.findall(r'src="data:image/png;base64,([^"]+)"', page))
    assert embedded == sorted((out / name).read_bytes() for name in doc["figures"])
    cells = re.findall(r'<td data-key="([^"]+)">([^<]*)</td>', page)
    assert cells
    for key, text in cells:
        value = lookup(doc, key)
        if value is None:
            assert text == "–", key
        else:
            assert_allclose(float(text), value, rtol=1e-3, atol=0, err_msg=key)
    manifest = json.loads((out / "manifest.json").read_text())
    assert {"report.html", "comparison.json", "comparison.csv", *doc["figures"]} <= set(manifest["outputs"])
    table = pd.read_csv(out / "comparison.csv")
    for i, pair in enumerate(doc["pairs"]):
        rows = table[table["pair"] == i].set_index(["quantity", "unit"])
        assert_allclose(rows.loc[("alignment_offset", "s"), "value"], pair["alignment"]["offset_s"])
        assert_allclose(rows.loc[("cycle_time", "s"), "measured"], pair["cycle_time"]["measured_s"])
    return doc


def test_one_pair_end_to_end(tmp_path, capsys):
    meas = write_measured(tmp_path / "analyze")
    sim = write_simulated(tmp_path / "simulate", lag_s=2.0)
    out = tmp_path / "report"
    assert main(["compare", "--measured", str(meas), "--simulated", str(sim), "--out", str(out)]) == 0
    doc = check_report(out)
    (pair,) = doc["pairs"]
    assert pair["alignment"]["method"] == "first-peak"  # the default for a simulation not seeded from the video
    assert abs(pair["alignment"]["offset_s"] - 2.0) <= 1 / FPS
    assert_allclose(pair["alignment"]["offset_revolutions"], pair["alignment"]["offset_s"] * 5 / 60)
    assert pair["simulated"]["model"] == "parabolic"
    assert pair["grid"]["half_window_s"] == pytest.approx(5.0, abs=1 / FPS)  # from the measured summary
    assert abs(pair["cycle_time"]["measured_s"] - 12.0) <= 1 / FPS
    assert abs(pair["cycle_time"]["difference_s"]) <= 1 / FPS
    aligned = pd.read_csv(out / "aligned_0_simulate.csv")
    assert len(aligned) == pair["grid"]["n_samples"]
    assert sorted(doc["figures"]) == ["concentration_0_analyze.png", "residuals_0_analyze.png",
                                      "variance_0_analyze.png"]


def test_series_of_three_pairs_by_label_with_manual_offsets(tmp_path):
    labels = ["oil-0.10", "oil-0.15", "oil-0.27"]
    meas = [write_measured(tmp_path / f"m{i}", label=lab, period_s=12.0 - i) for i, lab in enumerate(labels)]
    # simulated folders given in another order: pairing follows the labels
    sims = [write_simulated(tmp_path / f"s{i}", label=lab, period_s=12.0 - i, lag_s=1.0)
            for i, lab in reversed(list(enumerate(labels)))]
    out = tmp_path / "series"
    argv = ["compare", "--measured", *map(str, meas), "--simulated", *map(str, sims), "--out", str(out),
            "--offset", "1.0", "--dpi", "40"]
    assert main(argv) == 0
    doc = check_report(out)
    assert [p["simulated"]["label"] for p in doc["pairs"]] == labels[::-1]
    assert [p["measured"]["label"] for p in doc["pairs"]] == labels[::-1]
    for p, period in zip(doc["pairs"], (10.0, 11.0, 12.0)):
        assert p["alignment"]["method"] == "manual" and p["alignment"]["offset_s"] == 1.0
        assert abs(p["cycle_time"]["simulated_s"] - period) <= 1 / FPS
    assert {"variance_grid.png", "simulated_variance.png"} <= set(doc["figures"])


def test_both_models_against_one_measurement(tmp_path):
    meas = write_measured(tmp_path / "oil-0.15")
    a = write_simulated(tmp_path / "par", label="oil-0.15", model="parabolic")
    b = write_simulated(tmp_path / "moc", label="oil-0.15", model="characteristics", scale=0.5)
    out = tmp_path / "both"
    assert main(["compare", "--measured", str(meas), "--simulated", str(a), str(b), "--out", str(out),
                 "--dpi", "40", "--align", "first-peak"]) == 0
    doc = check_report(out)
    assert [p["simulated"]["model"] for p in doc["pairs"]] == ["parabolic", "characteristics"]
    assert all(p["alignment"]["method"] == "first-peak" for p in doc["pairs"])
    assert sorted(doc["figures"]) == ["concentration_0_oil-0.15.png", "residuals_0_oil-0.15.png",
                                      "variance_0_oil-0.15.png"]


def _fails(argv, capsys, *needles):
    code = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1, err
    for needle in needles:
        assert needle in err[0]
    return err[0]


def test_measured_folder_without_concentration_csv(tmp_path, capsys):
    bad = tmp_path / "not-analyzed"
    bad.mkdir()
    sim = write_simulated(tmp_path / "sim")
    out = tmp_path / "out"
    _fails(["compare", "--measured", str(bad), "--simulated", str(sim), "--out", str(out)], capsys,
           str(bad), "concentration.csv")
    assert not out.exists()


def test_simulated_folder_missing_or_without_series(tmp_path, capsys):
    meas = write_measured(tmp_path / "m")
    out = tmp_path / "out"
    _fails(["compare", "--measured", str(meas), "--simulated", str(tmp_path / "nowhere"), "--out", str(out)],
           capsys, str(tmp_path / "nowhere"), "does not exist")
    _fails(["compare", "--measured", str(meas), "--simulated", str(meas), "--out", str(out)],
           capsys, str(meas), "series.csv")
    assert not out.exists()


def test_no_overlap_after_alignment(tmp_path, capsys):
    meas = write_measured(tmp_path / "m")
    sim = write_simulated(tmp_path / "s")
    out = tmp_path / "out"
    _fails(["compare", "--measured", str(meas), "--simulated", str(sim), "--out", str(out),
            "--offset", "1000"], capsys, str(sim), str(meas), "do not overlap")
    assert not out.exists()


def test_different_pairing_counts(tmp_path, capsys):
    m1, m2 = write_measured(tmp_path / "m1"), write_measured(tmp_path / "m2")
    sim = write_simulated(tmp_path / "s")
    out = tmp_path / "out"
    _fails(["compare", "--measured", str(m1), str(m2), "--simulated", str(sim), "--out", str(out)],
           capsys, "2 measured", "1 simulated", str(m1), str(m2), str(sim))
    assert not out.exists()


def test_label_pairing_errors_name_the_folder(tmp_path, capsys):
    m1 = write_measured(tmp_path / "m1", label="oil-0.10")
    s1 = write_simulated(tmp_path / "s1", label="oil-0.99")
    out = tmp_path / "out"
    base = ["compare", "--measured", str(m1), "--simulated", str(s1), "--out", str(out)]
    _fails([*base, "--pair", "label"], capsys, str(s1), "oil-0.99")
    m3 = write_measured(tmp_path / "m3", label="oil-0.15")
    _fails(["compare", "--measured", str(m1), str(m3), "--simulated", str(s1), "--simulated-labels",
            "oil-0.10", "--out", str(out), "--pair", "label"], capsys, str(m3), "'oil-0.15'",
           "has no simulated run")
    m2 = write_measured(tmp_path / "m2", label="oil-0.10")
    _fails(["compare", "--measured", str(m1), str(m2), "--simulated", str(s1), "--out", str(out),
            "--pair", "label"], capsys, "not unique", "oil-0.10")
    _fails([*base, "--labels", "a", "b"], capsys, "--labels gives 2 label(s) for 1 folder(s)")
    assert not out.exists()


def test_bad_options_and_files(tmp_path, capsys):
    meas = write_measured(tmp_path / "m")
    sim = write_simulated(tmp_path / "s")
    out = tmp_path / "out"
    base = ["compare", "--measured", str(meas), "--simulated", str(sim), "--out", str(out)]
    _fails([*base, "--align", "xcorr", "--offset", "1"], capsys, "either --align xcorr or --offset")
    _fails([*base, "--offset", "1", "2"], capsys, "--offset gives 2 values for 1 pairs")
    _fails([*base, "--dpi", "5"], capsys, "--dpi")
    for option, value in (("--max-lag", "-1"), ("--dt", "0"), ("--half-window", "nan"),
                          ("--min-peak-separation", "-2"), ("--rpm", "0"), ("--peak-widths", "0"),
                          ("--blend-fraction", "1.5")):
        _fails([*base, option, value], capsys, option, value)
    _fails(["compare", "--measured", str(meas), "--out", str(out)], capsys, "--simulated")
    (sim / "summary.json").write_text("{not json")
    _fails(base, capsys, str(sim / "summary.json"), "not valid JSON")
    (sim / "summary.json").write_text("{}")
    pd.DataFrame({"t": [0, 1, 2], "c": [0, 1, 0]}).to_csv(sim / "series.csv", index=False)
    _fails(base, capsys, str(sim / "series.csv"), "time_s, concentration")
    assert not out.exists()


@pytest.mark.slow
def test_simulate_option_runs_the_model_for_each_measured_run(tmp_path, capsys):
    meas = write_measured(tmp_path / "oil-0.15", duration_s=40.0)
    out = tmp_path / "out"
    assert main(["compare", "--measured", str(meas), "--simulate", "parabolic", "--simulate-tracers", "300",
                 "--out", str(out), "--dpi", "40"]) == 0
    doc = check_report(out)
    (pair,) = doc["pairs"]
    assert pair["simulated"]["model"] == "parabolic"
    assert "--preset oil-0.15" in pair["simulated"]["source"] and "--rpm 5.0" in pair["simulated"]["source"]
    assert "--direct-tracers 300" in pair["simulated"]["source"]
    series = pd.read_csv(out / "simulated_0_oil-0.15_parabolic_series.csv")
    summary = json.loads((out / "simulated_0_oil-0.15_parabolic_summary.json").read_text())
    assert summary["preset"] == "oil-0.15" and summary["parameters"]["rpm"] == pytest.approx(5.0)
    assert summary["transport"] == "direct" and summary["direct_transport"]["n_tracers"] == 300
    assert series["time_s"].iloc[-1] >= 40.0


@pytest.mark.slow
def test_simulate_option_and_a_simulate_folder_are_one_prediction(tmp_path, capsys):
    """``compare --simulate`` runs what ``simulate`` runs by default (issue 29): the same series,
    summary, verdict, cycle and blend time and printed table as ``simulate`` at the measured speed
    for the measured record plus 10 s, then ``compare --simulated``; each run keeps its own label."""
    meas = write_measured(tmp_path / "run-a", duration_s=40.0)  # 5.0 rpm in its summary
    route = tmp_path / "route"
    assert main(["compare", "--measured", str(meas), "--simulate", "parabolic", "--presets", "oil-0.15",
                 "--out", str(route), "--dpi", "40"]) == 0
    printed = capsys.readouterr().out
    sim, folders = tmp_path / "sim", tmp_path / "folders"
    assert main(["simulate", "--model", "parabolic", "--preset", "oil-0.15", "--rpm", "5.0", "--duration", "50",
                 "--out", str(sim)]) == 0
    capsys.readouterr()
    assert main(["compare", "--measured", str(meas), "--simulated", str(sim), "--out", str(folders),
                 "--dpi", "40"]) == 0
    assert capsys.readouterr().out == printed
    pd.testing.assert_frame_equal(pd.read_csv(route / "simulated_0_oil-0.15_parabolic_series.csv"),
                                  pd.read_csv(sim / "series.csv"))
    made = json.loads((route / "simulated_0_oil-0.15_parabolic_summary.json").read_text())
    assert made == json.loads((sim / "summary.json").read_text()) and made["transport"] == "direct"
    (a,), (b,) = check_report(route)["pairs"], check_report(folders)["pairs"]
    for key in ("verdict", "cycle_time", "blend_time", "mixed_level", "peak_widths", "alignment"):
        assert a[key] == b[key], key
    assert "blendvision simulate --model parabolic --preset oil-0.15 --duration 50 --rpm 5.0" in a["simulated"]["source"]
    for pair in (a, b):
        assert (pair["simulated"]["label"], pair["measured"]["label"]) == ("oil-0.15", "run-a")
    assert printed.startswith("oil-0.15 (parabolic) vs measured run-a:")


def test_simulate_option_errors(tmp_path, capsys):
    meas = write_measured(tmp_path / "run-a")
    sim = write_simulated(tmp_path / "s")
    out = tmp_path / "out"
    base = ["compare", "--measured", str(meas), "--out", str(out)]
    _fails([*base, "--simulate", "parabolic"], capsys, str(meas), "'run-a' is not a preset", "--presets")
    _fails([*base, "--simulate", "parabolic", "--presets", "oil-9"], capsys, "'oil-9' is not a preset")
    _fails([*base, "--simulate", "parabolic", "--simulated", str(sim)], capsys, "not both")
    _fails([*base, "--simulated", str(sim), "--presets", "oil-0.15"], capsys, "only apply with --simulate")
    _fails([*base, "--simulate", "parabolic", "--presets", "oil-0.15", "oil-0.10"], capsys,
           "--presets gives 2 label(s) for 1 folder(s)")
    assert not out.exists()


def _with_bad_rows(folder: Path) -> Path:
    """Blank two concentration cells and put ``n/a`` in a third (rows 100, 101, 200 -> lines 102, 103, 202)."""
    lines = (folder / "concentration.csv").read_text().splitlines()
    for row in (100, 101, 200):
        cells = lines[row + 1].split(",")
        cells[4] = "n/a" if row == 200 else ""
        lines[row + 1] = ",".join(cells)
    (folder / "concentration.csv").write_text("\n".join(lines) + "\n")
    return folder


def test_nan_or_non_numeric_rows_are_refused_or_dropped_and_reported(tmp_path, capsys):
    clean = write_measured(tmp_path / "clean")
    bad = _with_bad_rows(write_measured(tmp_path / "bad"))
    sim = write_simulated(tmp_path / "s", lag_s=2.0)
    out = tmp_path / "out"
    _fails(["compare", "--measured", str(bad), "--simulated", str(sim), "--out", str(out)], capsys,
           str(bad / "concentration.csv"), "3 row(s)", "line(s) 102, 103, 202", "--drop-invalid-rows")
    assert not out.exists()
    assert main(["compare", "--measured", str(bad), "--simulated", str(sim), "--out", str(out),
                 "--drop-invalid-rows", "--dpi", "30"]) == 0
    capsys.readouterr()
    assert main(["compare", "--measured", str(clean), "--simulated", str(sim), "--out", str(tmp_path / "ref"),
                 "--dpi", "30"]) == 0
    (pair,) = check_report(out)["pairs"]
    (ref,) = json.loads((tmp_path / "ref" / "comparison.json").read_text())["pairs"]
    assert abs(pair["alignment"]["offset_s"] - ref["alignment"]["offset_s"]) <= 1 / FPS
    assert any("3 row(s)" in w and "102, 103, 202" in w and "dropped" in w for w in pair["warnings"])


def test_seeded_simulation_summary_gives_the_shared_clock(tmp_path, capsys):
    meas = write_measured(tmp_path / "m")
    sim = write_simulated(tmp_path / "s", lag_s=2.0)
    summary = json.loads((sim / "summary.json").read_text())
    (sim / "summary.json").write_text(json.dumps({**summary, "seeded_start_s": 2.0}))
    out = tmp_path / "out"
    assert main(["compare", "--measured", str(meas), "--simulated", str(sim), "--out", str(out), "--dpi", "30"]) == 0
    (pair,) = check_report(out)["pairs"]
    assert pair["alignment"]["method"] == "shared clock" and pair["alignment"]["offset_s"] == 2.0
    assert "alignment shared clock, offset 2 s" in capsys.readouterr().out


def test_stdout_verdict_provenance_and_pdf(tmp_path, capsys):
    meas = write_measured(tmp_path / "m")
    manifest = {"command_line": ["blendvision", "analyze", "video.avi", "--rpm", "5"],
                "inputs": [{"path": "video.avi", "size_bytes": 10, "sha256": "ab" * 32}]}
    (meas / "manifest.json").write_text(json.dumps(manifest))
    sim = write_simulated(tmp_path / "s", lag_s=2.0)
    out = tmp_path / "out"
    argv = ["compare", "--measured", str(meas), "--simulated", str(sim), "--out", str(out), "--dpi", "30"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    doc = check_report(out)
    for needle in ("quantity", "± U", "cycle time (s)", "blend time (s)", "mixed level", "variance decay rate",
                   "pass"):
        assert needle in printed
    page = (out / "report.html").read_text(encoding="utf-8")
    # the verdict comes first: its table, with every row's number keyed to comparison.json
    assert page.index('id="verdict"') < page.index('data-key="pairs.0.verdict.0.measured"') < page.index("<h2>Summary")
    for j, row in enumerate(doc["pairs"][0]["verdict"]):
        assert f'data-key="pairs.0.verdict.{j}.measured"' in page and f"<b>{row['status']}</b>" in page
    digest = hashlib.sha256((meas / "concentration.csv").read_bytes()).hexdigest()
    assert digest in page and "blendvision analyze video.avi --rpm 5" in page and "ab" * 32 in page
    assert doc["inputs"][0]["command_line"] == manifest["command_line"]
    assert [f["name"] for f in doc["inputs"][0]["files"]] == ["concentration.csv", "summary.json", "manifest.json"]
    pdf_out = tmp_path / "pdf"
    assert main([*argv[:-4], "--out", str(pdf_out), "--format", "pdf", "--dpi", "30"]) == 0
    data = (pdf_out / "report.pdf").read_bytes()
    assert data.startswith(b"%PDF") and not (pdf_out / "report.html").exists()
    assert data.count(b"/Type /Page\n") + data.count(b"/Type /Page ") + data.count(b"/Type/Page") >= 4


def test_tolerance_options(tmp_path, capsys):
    meas = write_measured(tmp_path / "m")
    sim = write_simulated(tmp_path / "s", lag_s=2.0)
    out = tmp_path / "out"
    base = ["compare", "--measured", str(meas), "--simulated", str(sim), "--out", str(out), "--dpi", "30"]
    _fails([*base, "--tol-cycle-time", "-1"], capsys, "--tol-cycle-time")
    assert main([*base, "--tol-blend-time", "0.4"]) == 0
    (pair,) = json.loads((out / "comparison.json").read_text())["pairs"]
    assert {r["quantity"]: r["tolerance"] for r in pair["verdict"]}["blend time"] == 0.4


def test_the_library_call_takes_the_new_options_and_refuses_what_the_cli_refuses(tmp_path):
    """compare_runs / CompareRunsOptions carry the verdict options of the CLI (same checks, same files)."""
    import blendvision as bv
    from blendvision.schema import validate_summary

    meas = write_measured(tmp_path / "m")
    sim = write_simulated(tmp_path / "s", lag_s=2.0)
    with pytest.raises(ValueError, match="--tol-cycle-time"):
        bv.CompareRunsOptions(cycle_time_tolerance=-0.1)
    with pytest.raises(ValueError, match="--format"):
        bv.CompareRunsOptions(format="docx")
    with pytest.raises(ValueError, match="--align auto or --offset"):
        bv.CompareRunsOptions(align="auto", offsets_s=(1.0,))
    c = bv.compare_runs([str(meas)], [str(sim)], options=bv.CompareRunsOptions(blend_time_tolerance=0.4,
                                                                                format="pdf", dpi=30))
    (pair,) = c.summary.pairs
    assert pair["alignment"]["method"] == "first-peak"
    assert {r["quantity"]: r["tolerance"] for r in pair["verdict"]}["blend time"] == 0.4
    assert "cycle time (s)" in c.report_text()
    doc = c.summary.to_dict()
    validate_summary(doc)
    assert doc["warnings"] == [f"pair 0 (s vs measured m): {w}" for w in pair["warnings"]]
    out = c.save(tmp_path / "api")
    assert (out / "report.pdf").read_bytes().startswith(b"%PDF") and not (out / "report.html").exists()
    saved = json.loads((out / "comparison.json").read_text())
    assert saved["command_line"] == ["blendvision.compare (Python API)"]
    assert saved["inputs"][0]["files"][0]["sha256"] == hashlib.sha256(
        (meas / "concentration.csv").read_bytes()).hexdigest()


def test_the_library_call_refuses_nan_rows_of_an_analysis_result_too(tmp_path):
    """A measured table handed over in memory is held to the same rule as concentration.csv."""
    import dataclasses

    import blendvision as bv
    from blendvision.pipelines.compare import valid_rows

    table = pd.read_csv(write_measured(tmp_path / "m") / "concentration.csv")
    table.loc[[5, 9], "concentration"] = np.nan
    with pytest.raises(ValueError, match=r"2 row\(s\).*line\(s\) 7, 11.*--drop-invalid-rows"):
        valid_rows(table, source="x.csv")
    kept, notes = valid_rows(table, source="x.csv", drop_invalid=True)
    assert len(kept) == len(table) - 2 and "dropped" in notes[0]

    @dataclasses.dataclass
    class Result:  # what compare_runs reads of an Analysis: table and summary
        table: pd.DataFrame
        summary: object
        source: str = "videos/in memory.avi"

    from blendvision.results import Summary

    run = Result(table, Summary(details={"rpm": 5.0}))
    sim = write_simulated(tmp_path / "s")
    with pytest.raises(ValueError, match="in memory"):
        bv.compare_runs([run], [str(sim)])
    c = bv.compare_runs([run], [str(sim)], options=bv.CompareRunsOptions(drop_invalid_rows=True))
    assert any("2 row(s)" in w and "dropped" in w for w in c.summary.pairs[0]["warnings"])
    assert c.summary.pairs[0]["measured"]["label"] == "in memory.avi"  # labelled by its own video's name
