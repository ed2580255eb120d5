"""``blendvision calibrate`` and ``blendvision seed`` from the command line, end to end."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose

from blendvision.calibration import load_calibration
from blendvision.cli import main
from blendvision.seeding import BedRegion
from blendvision.synthetic import DrumScene, VideoFileWriter, render_frames, write_png
from model.params import EXPERIMENT_DRUM
from model.tracers import TRACER_COLUMNS

R = EXPERIMENT_DRUM.radius_m
ANGLE_DEG = 31.5  # about the failure angle of preset oil-0.00
SCENE = DrumScene(frame_size=(200, 150), fps=10.0, duration_s=5.0, surface_angle_rad=math.radians(ANGLE_DEG))
SAMPLE = Path(__file__).resolve().parents[1] / "sample_frames"


@pytest.fixture(scope="module")
def video(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("video") / "drum.avi"
    with VideoFileWriter(path, fps=SCENE.fps, frame_size=SCENE.frame_size) as writer:
        for gray in render_frames(SCENE):
            writer.write(gray)
    return path


def _points() -> list[str]:
    cx, cy = SCENE.centre_px
    r = SCENE.radius_px
    return ["--point", f"{cx},{cy}:0,0", "--point", f"{cx + r},{cy}:{R},0"]


@pytest.fixture(scope="module")
def calibration(video, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cal") / "cal"
    assert main(["calibrate", str(video), "--frame", "3", *_points(), "-o", str(out)]) == 0
    return out / "calibration.json"


def _fails(argv, capsys, match: str, out: Path) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0], err
    assert not out.exists()


def test_calibrate_points_writes_file_and_figure(calibration):
    out = calibration.parent
    assert sorted(p.name for p in out.iterdir()) == ["calibration.json", "calibration.png", "manifest.json"]
    cal = load_calibration(calibration)
    assert cal.frame_size == SCENE.frame_size and cal.model == "similarity"
    assert_allclose(cal.centre_px, SCENE.centre_px, atol=1e-9)
    assert_allclose(cal.px_per_m, SCENE.radius_px / R, rtol=1e-12)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["parameters"]["frame"] == 3


def test_calibrate_from_bed_corner_and_drum_bottom(video, tmp_path):
    # the dissertation's form on the synthetic scene: the corner where the tilted surface meets the wall
    (_, _), (corner_x, corner_y) = SCENE.surface_px
    cx, cy = SCENE.centre_px
    out = tmp_path / "bed"
    assert main(["calibrate", str(video), "--corner", f"{corner_x},{corner_y}",
                 "--bottom", f"{cx},{cy + SCENE.radius_px}", "--surface-angle-deg", str(ANGLE_DEG),
                 "-o", str(out)]) == 0
    cal = load_calibration(out / "calibration.json")
    assert cal.model == "bed-reference"
    assert_allclose(cal.px_per_m, SCENE.radius_px / R, rtol=1e-6)
    assert_allclose(cal.centre_px, SCENE.centre_px, atol=1e-4)
    assert cal.rms_residual_px < 1e-3  # the corner's row agrees with the fitted circle


def test_seed_writes_tracer_table_in_the_bed(video, calibration, tmp_path):
    out = tmp_path / "seed"
    assert main(["seed", str(video), "--calibration", str(calibration), "--frame", "45",
                 "--surface-angle-deg", str(ANGLE_DEG), "--n-tracers", "40", "--seed", "4", "-o", str(out)]) == 0
    assert {"tracers.csv", "cells.csv", "seed.json", "seeding.png", "manifest.json"} <= {p.name for p in out.iterdir()}
    tracers = pd.read_csv(out / "tracers.csv")
    assert list(tracers.columns) == list(TRACER_COLUMNS) and len(tracers) == 40
    region = BedRegion.from_fill(R, SCENE.fill_fraction, epsilon_rad=math.radians(ANGLE_DEG))
    assert region.contains(tracers.x_m, tracers.y_m).all()
    summary = json.loads((out / "seed.json").read_text())
    assert summary["frame"] == 45 and summary["n_tracers"] == 40 and summary["turned_by_deg"] == 0.0
    cells = pd.read_csv(out / "cells.csv")
    assert cells.n_tracers.sum() == 40 and cells.marker_px.sum() == summary["marker_px_in_bed"]


def test_seed_fits_the_surface_angle_when_not_given(video, calibration, tmp_path):
    out = tmp_path / "auto-angle"
    assert main(["seed", str(video), "--calibration", str(calibration), "--frame", "45",
                 "--n-tracers", "10", "-o", str(out)]) == 0
    summary = json.loads((out / "seed.json").read_text())
    assert summary["bed"]["surface_angle_source"] == "fitted on the frame"
    assert abs(summary["bed"]["surface_angle_deg"] - ANGLE_DEG) < 1.5


def _sliding_frames(folder: Path) -> None:
    """Frames 0-3: a marker blob slides down the bed; frames 4-11: it rests at the bottom."""
    folder.mkdir()
    cx, cy, r = 80.0, 60.0, 50.0
    rows, cols = np.indices((120, 160))
    inside = np.hypot(cols - cx, rows - cy) <= r
    bed = inside & (rows >= cy + 20)
    for k in range(12):
        gray = np.zeros((120, 160), np.uint8)
        gray[inside] = 40
        gray[bed] = 200
        top = cy + 22 + 5 * min(k, 4)  # blob moves 5 rows a frame, then stops
        blob = bed & (rows >= top) & (rows < top + 6) & (np.abs(cols - cx) < 15 + 4 * min(k, 4))
        gray[blob] = 10
        write_png(gray, folder / f"f{k:03d}.png")


def test_seed_auto_frame_picks_the_first_still_frame(tmp_path):
    frames = tmp_path / "frames"
    _sliding_frames(frames)
    cal_dir = tmp_path / "cal"
    assert main(["calibrate", str(frames), "--fps", "25", "--point", "80,60:0,0", "--point",
                 f"130,60:{R},0", "-o", str(cal_dir)]) == 0
    out = tmp_path / "seed"
    assert main(["seed", str(frames), "--fps", "25", "--calibration", str(cal_dir / "calibration.json"),
                 "--auto-frame", "--surface-angle-deg", "0", "--n-tracers", "20", "-o", str(out)]) == 0
    summary = json.loads((out / "seed.json").read_text())
    assert summary["frame"] == 4 and summary["frame_choice"].startswith("auto")
    counts = pd.read_csv(out / "marker_counts.csv")
    assert counts.frame.tolist() == list(range(12))
    assert (counts.marker_px.diff().iloc[1:4] > 0).all() and (counts.marker_px.iloc[4:] == counts.marker_px.iloc[4]).all()


@pytest.mark.slow
def test_seed_then_simulate_end_to_end(tmp_path, calibration, video):
    # the bundled sample once it carries a calibration, else the module's synthetic video
    bundled = sorted(SAMPLE.glob("*.avi")) if (SAMPLE / "calibration.json").is_file() else []
    source, cal = (bundled[0], SAMPLE / "calibration.json") if bundled else (video, calibration)
    # the scene's true surface angle: on frame 45 of the sample the black markers lie on the free
    # surface and read as empty drum, which tilts the fitted surface by about 4 degrees
    scene = json.loads((SAMPLE / "scene.json").read_text())["parameters"]
    angle_deg = math.degrees(scene["surface_angle_rad"]) if bundled else ANGLE_DEG
    rpm = scene["rpm"] if bundled else SCENE.rpm  # the video's drum speed: 9.2 rpm, not oil-0.00's 4.6
    seed_dir, sim_dir = tmp_path / "seed", tmp_path / "sim"
    assert main(["seed", str(source), "--calibration", str(cal), "--frame", "45", "--n-tracers", "30",
                 "--surface-angle-deg", str(angle_deg), "--rpm", str(rpm), "--preset", "oil-0.00",
                 "-o", str(seed_dir)]) == 0
    assert main(["simulate", "--preset", "oil-0.00", "--tracers", str(seed_dir / "tracers.csv"),
                 "--duration", "8", "--half-window", "10", "--paths", "2", "--out", str(sim_dir)]) == 0
    used = pd.read_csv(sim_dir / "tracers.csv")
    seeded = pd.read_csv(seed_dir / "tracers.csv")
    assert_allclose(used[["x_m", "y_m"]].to_numpy(), seeded[["x_m", "y_m"]].to_numpy(), rtol=1e-12)
    summary = json.loads((seed_dir / "seed.json").read_text())
    sim = json.loads((sim_dir / "summary.json").read_text())
    assert summary["marker_px_in_bed"] > 0 and summary["bed"]["surface_angle_deg"] == angle_deg
    assert sim["rpm"] == summary["rpm"] == rpm and sim["tracers"]["seed_rpm"] == rpm  # simulated at the video's speed
    assert_allclose(summary["tracer_surface_angle_deg"], sim["failure_angle_deg"], rtol=1e-9)
    region = BedRegion.from_fill(R, SCENE.fill_fraction, epsilon_rad=math.radians(sim["failure_angle_deg"]))
    assert region.contains(used.x_m, used.y_m).all()


# ------------------------------------------------------------------ bad input: one line, exit 2, no folder

def test_coincident_reference_points(video, tmp_path, capsys):
    out = tmp_path / "x"
    _fails(["calibrate", str(video), "--point", "10,10:0,0", "--point", "10,10:0.05,0", "-o", str(out)],
           capsys, "coincide", out)


def test_calibration_that_maps_the_drum_off_the_frame(video, tmp_path, capsys):
    out = tmp_path / "x"
    _fails(["calibrate", str(video), "--point", "5000,100:0,0", "--point", "5050,100:0.0984,0", "-o", str(out)],
           capsys, "entirely off the 200x150 frame", out)


def test_frame_index_past_the_end(video, calibration, tmp_path, capsys):
    out = tmp_path / "x"
    _fails(["calibrate", str(video), "--frame", "999", *_points(), "-o", str(out)], capsys, "past the end", out)
    _fails(["seed", str(video), "--calibration", str(calibration), "--frame", "999", "-o", str(out)],
           capsys, "past the end", out)


@pytest.mark.parametrize("n", ["0", "-5"])
def test_non_positive_tracer_count(video, calibration, tmp_path, capsys, n):
    out = tmp_path / "x"
    _fails(["seed", str(video), "--calibration", str(calibration), "--frame", "0", "--n-tracers", n,
            "-o", str(out)], capsys, "argument --n-tracers: expected a whole number >= 1", out)


def test_marker_free_frame(tmp_path, capsys):
    frames = tmp_path / "frames"
    frames.mkdir()
    rows, cols = np.indices((120, 160))
    gray = np.where(np.hypot(cols - 80, rows - 60) <= 50, 200, 0).astype(np.uint8)  # black only outside
    write_png(gray, frames / "f0.png")
    cal_dir = tmp_path / "cal"
    assert main(["calibrate", str(frames), "--point", "80,60:0,0", "--point", f"130,60:{R},0",
                 "-o", str(cal_dir)]) == 0
    out = tmp_path / "x"
    _fails(["seed", str(frames), "--calibration", str(cal_dir / "calibration.json"), "--frame", "0",
            "--surface-angle-deg", "0", "-o", str(out)], capsys, "no marker pixels", out)


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--point", "1,2:3"], "--point drum expects 2"),
        (["--point", "1,2"], "PX,PY:XM,YM"),
        (["--point", "1,2:0,0"], "two or more --point"),
        (["--corner", "40"], "needs both --corner and --bottom"),
        (["--corner", "40", "--bottom", "1,2", "--point", "1,2:0,0"], "not both"),
        (["--point", "1,2:0,0", "--point", "9,9:0.01,0", "--drum-radius-m", "-1"], "--drum-radius-m"),
        (["--corner", "40", "--bottom", "1,2", "--fill-fraction", "1.5"], "--fill-fraction"),
        (["--corner", "40", "--bottom", "1,2", "--surface-angle-deg", "95"], "--surface-angle-deg"),
        (["--point", "1,2:0,0", "--point", "9,9:0.01,0", "--frame", "-1"], "--frame must be >= 0"),
    ],
)
def test_calibrate_option_errors(video, tmp_path, capsys, extra, match):
    out = tmp_path / "x"
    _fails(["calibrate", str(video), *extra, "-o", str(out)], capsys, match, out)


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--frame", "0", "--grid-cells", "3"], "--grid-cells"),
        (["--frame", "0", "--surface-angle-deg", "steep"], "--surface-angle-deg"),
        (["--frame", "0", "--target-surface-angle-deg", "100"], "--target-surface-angle-deg"),
        (["--frame", "0", "--fill-fraction", "0"], "--fill-fraction"),
        (["--frame", "-2"], "--frame must be >= 0"),
        (["--auto-frame", "--max-frames", "1"], "--max-frames"),
        (["--frame", "0", "--preset", "oil-0.00", "--fill-fraction", "0.4"], "fills 0.3333"),
    ],
)
def test_seed_option_errors(video, calibration, tmp_path, capsys, extra, match):
    out = tmp_path / "x"
    _fails(["seed", str(video), "--calibration", str(calibration), *extra, "-o", str(out)], capsys, match, out)


def test_seed_missing_calibration_and_wrong_drum(video, calibration, tmp_path, capsys):
    out = tmp_path / "x"
    _fails(["seed", str(video), "--calibration", str(tmp_path / "none.json"), "--frame", "0", "-o", str(out)],
           capsys, "does not exist", out)
    data = json.loads(calibration.read_text())
    data["drum_radius_m"] = 0.2
    other = tmp_path / "other.json"
    other.write_text(json.dumps(data))
    _fails(["seed", str(video), "--calibration", str(other), "--frame", "0", "--preset", "oil-0.00",
            "-o", str(out)], capsys, "radius 0.0984 m but the calibration's is 0.2000 m", out)


def test_seed_auto_frame_that_never_settles_exits_1(tmp_path, capsys):
    frames = tmp_path / "frames"
    frames.mkdir()
    rows, cols = np.indices((120, 160))
    inside = np.hypot(cols - 80, rows - 60) <= 50
    for k in range(8):
        gray = np.where(inside, 200, 0).astype(np.uint8)
        gray[inside & (rows > 85) & (cols < 70 + 10 * (k % 2))] = 10  # flickering marker patch
        write_png(gray, frames / f"f{k}.png")
    cal_dir = tmp_path / "cal"
    assert main(["calibrate", str(frames), "--point", "80,60:0,0", "--point", f"130,60:{R},0",
                 "-o", str(cal_dir)]) == 0
    out = tmp_path / "x"
    assert main(["seed", str(frames), "--fps", "25", "--calibration", str(cal_dir / "calibration.json"),
                 "--auto-frame", "--surface-angle-deg", "0", "-o", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "did not settle" in err[0]
    assert not out.exists()


def test_the_calibration_figure_draws_the_bed_at_the_surface_angle_it_names():
    """Issue 10 item 8: the figure's bed outline and legend use the surface angle of the bed drawn."""
    import math

    import numpy as np

    from blendvision.calibration import fit_calibration
    from blendvision.pipelines.calibrate import calibration_figure
    from blendvision.seeding import BedRegion

    cal = fit_calibration([(100.0, 100.0), (200.0, 100.0)], [(0.0, 0.0), (0.1, 0.0)], drum_radius_m=0.0984,
                          frame_size=(320, 240))
    bed = BedRegion.from_fill(0.0984, 1 / 3, epsilon_rad=math.radians(25.0))
    fig = calibration_figure(np.zeros((240, 320), np.uint8), cal, bed=bed)
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "bed (surface at 25.0 deg)" in labels
    line = next(ln for ln in fig.axes[0].get_lines() if ln.get_label() == "bed (surface at 25.0 deg)")
    outline = bed.outline_m()
    x, y = cal.to_pixel(outline[:, 0], outline[:, 1])
    np.testing.assert_allclose(line.get_xdata(), x)
    np.testing.assert_allclose(line.get_ydata(), y)


# ------------------------------------------------- issue 29: a fit that maps no drum, the drum speed of a seed

def _exit_1(argv, capsys, match: str, out: Path) -> None:
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and all(m in err[0] for m in match.split(" | ")), err
    assert not out.exists()


def test_calibrate_refuses_a_drum_axis_outside_the_frame(video, tmp_path, capsys):
    # the bed corner given left of the drum bottom turns the drum upside down: its axis below the frame
    (corner_x, _), _ = SCENE.surface_px
    cx, cy = SCENE.centre_px
    argv = ["calibrate", str(video), "--corner", f"{corner_x}", "--bottom", f"{cx},{cy + SCENE.radius_px}"]
    out = tmp_path / "x"
    _exit_1([*argv, "-o", str(out)], capsys, "outside the 200x150 frame | --axis-outside-frame", out)
    # a camera that sees only part of the drum says so
    assert main([*argv, "--axis-outside-frame", "-o", str(out)]) == 0
    assert load_calibration(out / "calibration.json").centre_px[1] > SCENE.frame_size[1]
    # the corner the fit puts on the wall is below the frame too: said, on stderr and in the file
    warnings = json.loads((out / "calibration.json").read_text())["warnings"]
    assert len(warnings) == 1 and "lie outside the 200x150 frame" in warnings[0]
    assert capsys.readouterr().err.strip().splitlines() == [f"warning: {warnings[0]}"]


def test_calibrate_refuses_points_that_fit_no_one_drum(video, tmp_path, capsys):
    # the rim point above the axis given the drum coordinates of the one below it: rms residual 58 % of r
    cx, cy = SCENE.centre_px
    r = SCENE.radius_px
    out = tmp_path / "x"
    _exit_1(["calibrate", str(video), "--point", f"{cx},{cy}:0,0", "--point", f"{cx + r},{cy}:{R},0",
             "--point", f"{cx},{cy - r}:0,{-R}", "-o", str(out)], capsys, "fit no one drum | 57.7 %", out)


def test_calibrate_warns_of_a_loose_fit_and_writes_the_warning(video, calibration, tmp_path, capsys):
    # one of four rim points 0.15 r off: rms residual 4.4 % of the radius, between the 2 % warned and 10 % refused
    cx, cy = SCENE.centre_px
    r = SCENE.radius_px
    out = tmp_path / "loose"
    assert main(["calibrate", str(video), "--point", f"{cx},{cy}:0,0", "--point", f"{cx + r},{cy}:{R},0",
                 "--point", f"{cx},{cy - r}:0,{R}", "--point", f"{cx - r},{cy + 0.15 * r}:{-R},0",
                 "-o", str(out)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("warning: rms residual") and "4.45 % of the drum radius" in err[0]
    written = json.loads((out / "calibration.json").read_text())
    assert written["warnings"] == [err[0].removeprefix("warning: ")]
    assert load_calibration(out / "calibration.json").rms_residual_px == written["rms_residual_px"]
    assert json.loads(calibration.read_text())["warnings"] == []  # an exact fit warns of nothing


def _in_sample_folder(tmp_path, monkeypatch) -> None:
    (tmp_path / "sample_frames").symlink_to(SAMPLE)
    monkeypatch.chdir(tmp_path)


def test_the_calibrate_help_example_runs_on_the_sample_and_gives_its_calibration(tmp_path, monkeypatch):
    import shlex

    from blendvision.commands import calibrate

    _in_sample_folder(tmp_path, monkeypatch)
    assert main(shlex.split(calibrate.EXAMPLE)[1:]) == 0
    made = json.loads(Path("results/calibration/calibration.json").read_text())
    shipped = load_calibration(SAMPLE / "calibration.json")
    assert made["warnings"] == []
    assert_allclose(made["centre_px"], shipped.centre_px, atol=0.1)
    assert_allclose(made["px_per_m"], shipped.px_per_m, rtol=1e-3)
    # the example it replaces (a corner left of the bottom, a 79 px residual) is refused
    assert main(["calibrate", "sample_frames/drum.avi", "--corner", "52,140", "--bottom", "144,182",
                 "--fill-fraction", "0.333", "-o", "results/old"]) == 1
    assert not Path("results/old").exists()


def test_the_seed_help_example_runs_on_the_sample_and_records_the_drum_speed(tmp_path, monkeypatch, capsys):
    import shlex

    from blendvision.commands import seed
    from model.params import resolve_setup
    from model.stability import slope_stability

    _in_sample_folder(tmp_path, monkeypatch)
    assert main(shlex.split(seed.EXAMPLE)[1:]) == 0
    assert capsys.readouterr().err == ""
    summary = json.loads(Path("results/seed/seed.json").read_text())
    rpm = json.loads((SAMPLE / "scene.json").read_text())["parameters"]["rpm"]
    assert summary["rpm"] == rpm == 9.2 and summary["video"] == "sample_frames/drum.avi"
    assert summary["warnings"] == []
    # --preset's failure angle is the one simulate will use: at the video's speed, not the preset's 4.6 rpm
    at_video = slope_stability(*resolve_setup("oil-0.00", rpm=rpm)).epsilon_rad
    at_preset = slope_stability(*resolve_setup("oil-0.00")).epsilon_rad
    assert abs(math.degrees(at_video - at_preset)) > 0.1
    assert_allclose(summary["tracer_surface_angle_deg"], math.degrees(at_video), rtol=1e-12)


def test_seed_without_the_drum_speed_records_null_and_warns(video, calibration, tmp_path, capsys):
    from blendvision.pipelines.seed import NO_RPM_WARNING

    out = tmp_path / "seed"
    assert main(["seed", str(video), "--calibration", str(calibration), "--frame", "45",
                 "--surface-angle-deg", str(ANGLE_DEG), "--n-tracers", "10", "-o", str(out)]) == 0
    assert capsys.readouterr().err.strip().splitlines() == [f"warning: {NO_RPM_WARNING}"]
    summary = json.loads((out / "seed.json").read_text())
    assert summary["rpm"] is None and summary["video"] == str(video)
    assert summary["warnings"] == [NO_RPM_WARNING]


def test_seed_refuses_a_drum_speed_that_is_not_one(video, calibration, tmp_path, capsys):
    from blendvision.pipelines.seed import SeedOptions

    out = tmp_path / "x"
    _fails(["seed", str(video), "--calibration", str(calibration), "--frame", "0", "--rpm", "0", "-o", str(out)],
           capsys, "argument --rpm", out)
    with pytest.raises(ValueError, match="--rpm must be a drum speed > 0"):
        SeedOptions(frame=0, rpm=math.nan)
