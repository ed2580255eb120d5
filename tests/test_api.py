"""The library API and the CLI give the same files; every summary follows the shared schema.

Each command runs once through ``blendvision.cli.main`` and once through its library call
(``analyze_video``, ``measure_flow``, ``seed_from_video``, ``simulate_preset``, ``compare_runs``)
+ ``save``; CSV and JSON files must be byte-identical, apart from the timestamps of
``manifest.json`` and the ``created`` time and command line of ``comparison.json``.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import pytest

import blendvision as bv
from blendvision import cli
from blendvision.defaults import SUMMARY_SCHEMA_VERSION
from blendvision.metrics import RunningWindow
from blendvision.schema import summary_schema, validate_summary
from model.simulation import SimulateOptions, simulate_preset

ROOT = Path(__file__).resolve().parent.parent
VIDEO = ROOT / "sample_frames" / "drum.avi"
WINDOW = ROOT / "sample_frames" / "window.json"
CALIBRATION = ROOT / "sample_frames" / "calibration.json"

#: Keys of manifest.json that differ between two runs of the same thing.
RUN_KEYS = {"command_line", "start_time", "end_time", "elapsed_s", "parameters"}


def _cli(argv: list[str]) -> None:
    assert cli.main(argv) == 0, argv


def _without_run(text: str, folder: Path) -> str:
    """``text`` with the run's ``created`` time and command line (from its comparison.json) replaced."""
    doc = json.loads((folder / "comparison.json").read_text())
    for value in (doc["created"], json.dumps(doc["command_line"], indent=2).replace("\n", "\n  "),
                  html.escape(" ".join(doc["command_line"]))):
        text = text.replace(value, "RUN")
    return text


def assert_same_outputs(cli_dir: Path, api_dir: Path) -> None:
    """The same files; CSV/JSON byte-identical (manifest/comparison without their run times)."""
    names = sorted(p.name for p in cli_dir.iterdir())
    assert names == sorted(p.name for p in api_dir.iterdir())
    for name in names:
        a, b = cli_dir / name, api_dir / name
        if name == "manifest.json":
            ma, mb = json.loads(a.read_text()), json.loads(b.read_text())
            assert {k: v for k, v in ma.items() if k not in RUN_KEYS} == \
                   {k: v for k, v in mb.items() if k not in RUN_KEYS}
            assert ma["parameters"]["options"] == mb["parameters"]["options"]
        elif name in ("comparison.json", "report.html"):
            # comparison.json and the report state their run's time and command line, as manifest.json does
            assert _without_run(a.read_text(), cli_dir) == _without_run(b.read_text(), api_dir), name
        elif name.endswith((".csv", ".json")):
            assert a.read_bytes() == b.read_bytes(), name


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, tuple[Path, Path]]:
    """Every pipeline through the CLI and through the API: {command: (cli_dir, api_dir)}."""
    root = tmp_path_factory.mktemp("api")
    out: dict[str, tuple[Path, Path]] = {}

    _cli(["analyze", str(VIDEO), "--window", str(WINDOW), "--stop", "450", "--half-window-s", "2",
          "--rpm", "4.6", "--out", str(root / "analyze_cli")])
    bv.analyze_video(str(VIDEO), str(WINDOW), options=bv.AnalyzeOptions(
        stop_frame=450, running_window=RunningWindow(seconds=2.0), rpm=4.6)).save(root / "analyze_api")
    out["analyze"] = (root / "analyze_cli", root / "analyze_api")

    # marker classification options (issue 14): the same rule through flags and through MarkerOptions
    _cli(["analyze", str(VIDEO), "--window", str(WINDOW), "--stop", "200", "--half-window-s", "2",
          "--auto-threshold", "--reject-gaps", "--grain-px", "5", "--background-px", "40",
          "--out", str(root / "analyze_markers_cli")])
    bv.analyze_video(str(VIDEO), str(WINDOW), options=bv.AnalyzeOptions(
        stop_frame=200, running_window=RunningWindow(seconds=2.0),
        markers=bv.MarkerOptions(auto_threshold=True, reject_gaps=True, grain_px=5.0, background_px=40.0),
    )).save(root / "analyze_markers_api")
    out["analyze_markers"] = (root / "analyze_markers_cli", root / "analyze_markers_api")

    _cli(["flow", str(VIDEO), "--frames", "0:20", "--out", str(root / "flow_cli")])
    bv.measure_flow(str(VIDEO), options=bv.FlowOptions(start_frame=0, stop_frame=20)).save(root / "flow_api")
    out["flow"] = (root / "flow_cli", root / "flow_api")

    _cli(["seed", str(VIDEO), "--calibration", str(CALIBRATION), "--frame", "0", "--rpm", "9.2",
          "--out", str(root / "seed_cli")])
    bv.seed_from_video(str(VIDEO), str(CALIBRATION), options=bv.SeedOptions(frame=0, rpm=9.2)).save(root / "seed_api")
    out["seed"] = (root / "seed_cli", root / "seed_api")

    _cli(["simulate", "--preset", "oil-0.15", "--n-tracers", "300", "--duration", "20", "--rpm", "4.6",
          "--out", str(root / "simulate_cli")])
    simulate_preset("oil-0.15", rpm=4.6, options=SimulateOptions(n_tracers=300, duration_s=20.0)).save(
        root / "simulate_api")
    out["simulate"] = (root / "simulate_cli", root / "simulate_api")

    # the bed's corner at the wall: the upper end of the sample's 33 deg surface (scene.json surface_px)
    _cli(["calibrate", str(VIDEO), "--corner", "225.84", "--bottom", "143.5,181.9", "--surface-angle-deg", "33",
          "-o", str(root / "calibrate_cli")])
    bv.calibrate_frame(str(VIDEO), options=bv.CalibrateOptions(corner_px=(225.84,), bottom_px=(143.5, 181.9),
                                                               surface_angle_deg=33.0)).save(root / "calibrate_api")
    out["calibrate"] = (root / "calibrate_cli", root / "calibrate_api")

    _cli(["compare", "--measured", str(root / "analyze_cli"), "--simulated", str(root / "simulate_cli"),
          "--out", str(root / "compare_cli")])
    bv.compare_runs([str(root / "analyze_cli")], [str(root / "simulate_cli")]).save(root / "compare_api")
    out["compare"] = (root / "compare_cli", root / "compare_api")
    return out


@pytest.mark.slow
@pytest.mark.parametrize("command", ["analyze", "analyze_markers", "flow", "seed", "simulate", "calibrate",
                                     "compare"])
def test_cli_and_api_write_identical_files(runs, command):
    assert_same_outputs(*runs[command])


SUMMARY_FILE = {"analyze": "summary.json", "flow": "summary.json", "seed": "seed.json",
                "simulate": "summary.json", "compare": "comparison.json"}


@pytest.mark.slow
@pytest.mark.parametrize("command", sorted(SUMMARY_FILE))
def test_every_summary_follows_the_schema(runs, command):
    doc = json.loads((runs[command][0] / SUMMARY_FILE[command]).read_text())
    validate_summary(doc)
    major = summary_schema()["properties"]["schema_version"]["pattern"][1:].split("\\")[0]
    assert doc["command"] == command and doc["schema_version"] == SUMMARY_SCHEMA_VERSION
    assert SUMMARY_SCHEMA_VERSION.split(".")[0] == major
    assert isinstance(doc["warnings"], list)


def test_synth_scene_follows_the_schema(tmp_path):
    _cli(["synth", str(tmp_path / "s"), "--duration", "1", "--frame-size", "288x192", "--format", "png"])
    validate_summary(json.loads((tmp_path / "s" / "scene.json").read_text()))


def test_the_schema_names_one_key_for_drum_speed_and_running_window(runs):
    """analyze and simulate write the drum speed as ``rpm`` and the window as ``half_window.seconds``."""
    for command in ("analyze", "simulate"):
        doc = json.loads((runs[command][0] / "summary.json").read_text())
        assert doc["rpm"] == pytest.approx(4.6)
        assert doc["half_window"]["seconds"] > 0


def test_the_schema_rejects_what_it_must():
    import jsonschema

    good = {"schema_version": "1.0", "command": "flow", "warnings": [], "video": "v", "fps": 30.0, "drum": {},
            "surface": {}, "rpm": 4.6, "omega_rad_s": 0.48, "delta0_px": 3.0, "an extra key": [1, 2]}
    validate_summary(good)  # additional keys are allowed (other branches add theirs)
    for change in ({"schema_version": "2.0"}, {"command": "dance"}, {"warnings": ["two\nlines"]},
                   {"rpm": -1.0}, {"rpm": None}):
        with pytest.raises(jsonschema.ValidationError):
            validate_summary({**good, **change})
    bad = dict(good)
    del bad["warnings"]
    with pytest.raises(jsonschema.ValidationError):
        validate_summary(bad)


def test_results_are_frozen_and_own_their_figures(runs):
    import dataclasses

    from matplotlib.figure import Figure

    a = bv.analyze_video(str(VIDEO), str(WINDOW), options=bv.AnalyzeOptions(
        stop_frame=120, running_window=RunningWindow(frames=20)))
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.table = None  # type: ignore[misc]
    figs = a.figures()
    assert set(figs) == {"concentration.png", "variance.png"}
    assert all(isinstance(f, Figure) for f in figs.values())
    assert a.summary.half_window_s == pytest.approx(20 / a.summary["fps"])
    assert json.loads(a.summary.to_json()) == a.summary.to_dict()


def test_options_are_checked_once_with_the_flag_named():
    with pytest.raises(ValueError, match="--threshold"):
        bv.AnalyzeOptions(threshold_gray=300)
    with pytest.raises(ValueError, match="--rpm"):
        bv.AnalyzeOptions(rpm=-1.0)
    with pytest.raises(ValueError, match="needs --rpm"):
        bv.AnalyzeOptions(running_window=RunningWindow(revolutions=1.0))
    with pytest.raises(ValueError, match="one running-window length"):
        RunningWindow(seconds=1.0, frames=3)
    with pytest.raises(ValueError, match="--n-tracers"):
        SimulateOptions(n_tracers=0)
    with pytest.raises(ValueError, match="--dpi"):
        bv.CompareRunsOptions(dpi=3)
    with pytest.raises(ValueError, match="--method"):
        bv.FlowOptions(method="lucas-kanade")


def test_compare_accepts_results_as_well_as_folders(runs):
    root = runs["analyze"][0].parent
    a = bv.analyze_video(str(VIDEO), str(WINDOW), options=bv.AnalyzeOptions(
        stop_frame=450, running_window=RunningWindow(seconds=2.0), rpm=4.6))
    s = simulate_preset("oil-0.15", rpm=4.6, options=SimulateOptions(n_tracers=300, duration_s=20.0))
    from_results = bv.compare_runs([a], [s])
    from_folders = bv.compare_runs([str(root / "analyze_cli")], [str(root / "simulate_cli")])
    m1, m2 = from_results.summary.pairs[0], from_folders.summary.pairs[0]
    assert m1["cycle_time"] == m2["cycle_time"] and m1["blend_time"] == m2["blend_time"]


def test_every_lazy_name_resolves_and_import_blendvision_stays_cheap():
    import subprocess
    import sys

    for name in bv.__all__:
        assert getattr(bv, name) is not None, name
    code = ("import sys, blendvision; heavy = [m for m in ('numpy', 'pandas', 'cv2', 'scipy', 'matplotlib') "
            "if m in sys.modules]; print(heavy)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == "[]", done.stdout + done.stderr
