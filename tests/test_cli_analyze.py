"""``blendvision analyze`` end to end on lossless videos with a known marker count."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from blendvision import cli, metrics
from blendvision.window import AnalysisWindow

SIZE = (64, 36)  # width, height (non-square)
FPS = 30.0
RECT = ((10, 5), (49, 5), (49, 24), (10, 24))  # on pixel centres: 40 x 20 = 800 pixels
POLYGON = " ".join(f"{x},{y}" for x, y in RECT)
AREA = 800
# four pulses (apex every 10 frames = 1/3 s), then mixed at 5 %
PULSE = [0, 0, 0, 0, 0, 0, 0.1, 0.25, 0.4, 0.25]
TRUE_C = np.r_[np.tile(PULSE, 4), np.full(20, 0.05)]
HALF = 5


def render(count: int, rng, *, window: AnalysisWindow) -> np.ndarray:
    """White grains 120-240, exactly ``count`` marker pixels (10-55) in the window, 30 outside."""
    w, h = window.frame_size
    gray = rng.integers(120, 241, size=(h, w)).astype(np.uint8)
    flat = gray.ravel()
    inside = np.flatnonzero(window.mask().ravel())
    outside = np.flatnonzero(~window.mask().ravel())
    flat[rng.choice(inside, count, replace=False)] = rng.integers(10, 56, count)
    flat[rng.choice(outside, 30, replace=False)] = rng.integers(10, 56, 30)
    return gray


def write_video(path, concentration, *, seed=0, flip=False):
    """FFV1 AVI (lossless) whose window holds round(c * AREA) marker pixels per frame."""
    window = AnalysisWindow(RECT, SIZE)
    rng = np.random.default_rng(seed)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), FPS, SIZE, True)
    assert writer.isOpened()
    for c in concentration:
        gray = render(int(round(c * AREA)), rng, window=window)
        if flip:
            gray = gray[::-1]
        writer.write(cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR))
    writer.release()
    return path


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    return write_video(tmp_path_factory.mktemp("v") / "run.avi", TRUE_C)


def brute_force_blend_time(t, c, h, threshold):
    """Independent reading of the criterion: first centre after which every window variance < threshold."""
    var = [np.var(c[i - h : i + h + 1], ddof=1) for i in range(h, len(c) - h)]
    centres = np.arange(h, len(c) - h)
    above = [i for i, v in zip(centres, var) if v >= threshold]
    return t[above[-1] + 1] if above else t[h]


def run_cli(argv, capsys):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_analyze_reproduces_the_true_concentration_and_metrics(video, tmp_path, capsys):
    out = tmp_path / "res"
    code, stdout, err = run_cli(
        ["analyze", str(video), "--polygon", POLYGON, "--half-window", str(HALF), "--rpm", "4.6",
         "--out", str(out)], capsys)
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == [
        "concentration.csv", "concentration.png", "manifest.json", "quality.csv", "summary.json",
        "variance.png", "window.json"]
    df = pd.read_csv(out / "concentration.csv")
    assert list(df.columns) == ["frame", "time_s", "marker_px", "window_px", "concentration",
                                "variance", "rsd"]
    assert_array_equal(df["frame"], np.arange(TRUE_C.size))
    assert_allclose(df["time_s"], np.arange(TRUE_C.size) / FPS, atol=1e-6)
    assert_array_equal(df["marker_px"], np.round(TRUE_C * AREA).astype(int))
    assert_array_equal(df["window_px"], AREA)
    assert_allclose(df["concentration"], TRUE_C, rtol=0, atol=1e-15)
    assert_allclose(df["variance"], metrics.running_variance(TRUE_C, HALF), atol=1e-15)
    assert df["variance"].isna().sum() == 2 * HALF

    s = json.loads((out / "summary.json").read_text())
    assert s["fps"] == FPS and s["frames_read"] == TRUE_C.size and s["frames_unreadable"] == 0
    assert s["threshold"] == 70
    assert s["half_window"]["samples"] == HALF
    assert_allclose(s["half_window"]["seconds"], HALF / FPS)
    assert_allclose(s["mixed_level"], 0.05)
    threshold = metrics.DEFAULT_BLEND_FRACTION * 0.05 * 0.95
    assert_allclose(s["blend_time"]["threshold"], threshold)
    # the last pulse sample (frame 39) lies in every window centred before frame 45
    assert_allclose(s["blend_time"]["time_s"], 45 / FPS, atol=1e-6)
    assert_allclose(s["blend_time"]["time_s"],
                    brute_force_blend_time(df["time_s"].to_numpy(), TRUE_C, HALF, threshold))
    assert_allclose(s["blend_time"]["revolutions"], 45 / FPS * 4.6 / 60, atol=1e-6)
    assert f"{100 * metrics.DEFAULT_BLEND_FRACTION:.3g} %" in s["blend_time"]["criterion"]
    assert s["rsd_blend_time"]["threshold"] == 0.05
    assert len(s["peaks"]) == 4
    assert_allclose([p["time_s"] for p in s["peaks"]], (np.arange(4) * 10 + 8) / FPS, atol=1e-6)
    # the dominant period: the autocorrelation lags refined between samples, here within 0.05 frame of 10
    assert_allclose(s["cycle_time_s"], 10 / FPS, atol=0.05 / FPS)
    assert_allclose(s["cycle_time_apex_s"], 10 / FPS, atol=1e-6)
    assert_allclose(s["drum"]["period_s"], 60 / 4.6)
    assert json.loads((out / "window.json").read_text()) == AnalysisWindow(RECT, SIZE).to_json()
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["parameters"]["half_window"] == HALF
    assert manifest["inputs"][0]["size_bytes"] == video.stat().st_size
    assert "Blend time 1.5 s" in stdout and "cycle time 0.33 s (dominant period)" in stdout
    assert len(stdout.strip().splitlines()) == 1


def test_default_out_is_next_to_the_video_and_window_file_and_seconds(tmp_path, capsys):
    video = write_video(tmp_path / "clip.avi", TRUE_C)
    (tmp_path / "w.json").write_text(json.dumps(AnalysisWindow(RECT, SIZE).to_json()))
    code, _, err = run_cli(["analyze", str(video), "--window", str(tmp_path / "w.json"),
                            "--half-window-s", str(HALF / FPS), "--blend-variance", "1e-3"],
                           capsys)
    assert code == 0, err
    s = json.loads((tmp_path / "clip_analysis" / "summary.json").read_text())
    assert s["half_window"]["samples"] == HALF
    assert s["blend_time"]["threshold"] == 1e-3
    assert "absolute" in s["blend_time"]["criterion"]


def test_flipped_video_with_flip_option_matches_truth(tmp_path, capsys):
    video = write_video(tmp_path / "flipped.avi", TRUE_C, flip=True)
    out = tmp_path / "res"
    code, _, err = run_cli(["analyze", str(video), "--polygon", POLYGON, "--flip", "vertical",
                            "--half-window", "3", "--out", str(out)], capsys)
    assert code == 0, err
    df = pd.read_csv(out / "concentration.csv")
    assert_array_equal(df["marker_px"], np.round(TRUE_C * AREA).astype(int))


def test_frame_range_by_frame_and_time(video, tmp_path, capsys):
    out = tmp_path / "res"
    code, _, err = run_cli(["analyze", str(video), "--polygon", POLYGON, "--start", "10",
                            "--stop", "50", "--step", "2", "--half-window", "3",
                            "--out", str(out)], capsys)
    assert code == 0, err
    df = pd.read_csv(out / "concentration.csv")
    assert_array_equal(df["frame"], np.arange(10, 50, 2))
    assert_allclose(df["concentration"], TRUE_C[10:50:2])
    s = json.loads((out / "summary.json").read_text())
    assert s["half_window"] == {"samples": 3, "frames": 6, "seconds": pytest.approx(6 / FPS),
                                "revolutions": None}


# ------------------------------------------------------------------ bad input

def assert_one_line_failure(argv, capsys, out, code=2, match=""):
    got, stdout, err = run_cli(argv, capsys)
    assert got == code, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert match in lines[0]
    assert not out.exists()
    assert not list(out.parent.glob(f".{out.name}.partial-*"))
    return lines[0]


def test_missing_file(tmp_path, capsys):
    out = tmp_path / "res"
    assert_one_line_failure(["analyze", str(tmp_path / "nope.avi"), "--polygon", POLYGON,
                             "--out", str(out)], capsys, out, match="nope.avi")


def test_not_a_video(tmp_path, capsys):
    bogus = tmp_path / "notes.avi"
    bogus.write_text("this is not a video\n" * 50)
    out = tmp_path / "res"
    assert_one_line_failure(["analyze", str(bogus), "--polygon", POLYGON, "--out", str(out)],
                            capsys, out, match="notes.avi")


def test_video_with_no_frames(tmp_path, capsys):
    empty = write_video(tmp_path / "empty.avi", [])
    out = tmp_path / "res"
    assert_one_line_failure(["analyze", str(empty), "--polygon", POLYGON, "--out", str(out)],
                            capsys, out, match="empty.avi")


def test_truncated_video_is_analysed_as_far_as_it_decodes(tmp_path, capsys):
    full = write_video(tmp_path / "full.avi", TRUE_C)
    data = full.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: int(len(data) * 0.7)])
    out = tmp_path / "res"
    code, stdout, err = run_cli(["analyze", str(cut), "--polygon", POLYGON, "--half-window",
                                 "3", "--out", str(out)], capsys)
    assert code == 0, err
    s = json.loads((out / "summary.json").read_text())
    df = pd.read_csv(out / "concentration.csv")
    assert 7 <= len(df) < TRUE_C.size
    assert_allclose(df["concentration"], TRUE_C[df["frame"].to_numpy()])
    assert s["truncated"] or s["frames_unreadable"] > 0
    assert "could not be decoded" in stdout


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--polygon", "0,0 100,0 0,10"], "outside the 64x36 frame"),
        (["--polygon", "1,1 5,5 9,9"], "zero area"),
        (["--band", "5,10,60,10", "--offset", "2", "--thickness", "40"], "outside the 64x36"),
        (["--band", "5,10,60,10", "--offset", "2"], "--band needs --thickness"),
        (["--polygon", POLYGON, "--offset", "2"], "--offset only apply to --band"),
        (["--polygon", POLYGON, "--threshold", "300"], "--threshold must be"),
        (["--polygon", POLYGON, "--threshold=-1"], "--threshold must be"),
        (["--polygon", POLYGON, "--threshold", "70.5"], "--threshold must be"),
        (["--polygon", POLYGON, "--half-window", "0"], "argument --half-window: expected a whole number >= 1"),
        (["--polygon", POLYGON, "--half-window-rev", "1"], "needs --rpm"),
        (["--polygon", POLYGON, "--rpm", "-3"], "argument --rpm: expected a positive number"),
        (["--polygon", POLYGON, "--blend-fraction", "2"], "--blend-fraction"),
        (["--polygon", POLYGON, "--rotate", "45"], "invalid choice"),
        (["--polygon", POLYGON, "--frobnicate"], "unrecognized option --frobnicate"),
        (["--polygon", "1,2,3"], "--polygon expects"),
        ([], "one of the arguments --window --polygon --band --auto-window is required"),
    ],
)
def test_bad_options(video, tmp_path, capsys, extra, match):
    out = tmp_path / "res"
    assert_one_line_failure(["analyze", str(video), *extra, "--out", str(out)], capsys, out,
                            match=match)


def test_no_markers_at_all_is_an_analysis_failure(video, tmp_path, capsys):
    out = tmp_path / "res"
    assert_one_line_failure(["analyze", str(video), "--polygon", POLYGON, "--threshold", "5",
                             "--half-window", "3", "--out", str(out)], capsys, out, code=1,
                            match="no marker pixels")


def test_turned_png_folder_with_fps_and_rotate_matches_truth(tmp_path, capsys):
    """Frames stored turned clockwise; --rotate 90 (counter-clockwise) restores them."""
    window = AnalysisWindow(RECT, SIZE)
    rng = np.random.default_rng(2)
    folder = tmp_path / "frames"
    folder.mkdir()
    for i, c in enumerate(TRUE_C[:30]):
        gray = render(int(round(c * AREA)), rng, window=window)
        cv2.imwrite(str(folder / f"f{i}.png"), np.rot90(gray, k=-1))
    out = tmp_path / "res"
    code, _, err = run_cli(["analyze", str(folder), "--fps", "25", "--rotate", "90",
                            "--polygon", POLYGON, "--half-window", "2", "--out", str(out)], capsys)
    assert code == 0, err
    df = pd.read_csv(out / "concentration.csv")
    assert_array_equal(df["marker_px"], np.round(TRUE_C[:30] * AREA).astype(int))
    assert_allclose(df["time_s"], np.arange(30) / 25)
    s = json.loads((out / "summary.json").read_text())
    assert s["source_kind"] == "images" and s["timestamp_source"] == "index/fps"
    assert s["frame_size"] == list(SIZE)


def _png_folder(folder, n=30, *, size_from=None):
    """``frame_0000.png`` ... of the pulse series; from frame ``size_from`` on, 8 px wider."""
    window = AnalysisWindow(RECT, SIZE)
    rng = np.random.default_rng(3)
    folder.mkdir()
    for i, c in enumerate(TRUE_C[:n]):
        gray = render(int(round(c * AREA)), rng, window=window)
        if size_from is not None and i >= size_from:
            gray = np.pad(gray, ((0, 0), (0, 8)), constant_values=200)
        cv2.imwrite(str(folder / f"frame_{i:04d}.png"), gray)
    return folder


def test_a_frame_number_carried_by_two_files_exits_2_naming_both(tmp_path, capsys):
    folder = _png_folder(tmp_path / "frames")
    (folder / "frame_5.jpg").write_bytes((folder / "frame_0005.png").read_bytes())
    out = tmp_path / "res"
    line = assert_one_line_failure(["analyze", str(folder), "--fps", "30", "--polygon", POLYGON,
                                    "--half-window", "2", "--out", str(out)], capsys, out,
                                   match="carry the same frame number 5")
    assert str(folder / "frame_5.jpg") in line and str(folder / "frame_0005.png") in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frames"]  # nothing written anywhere


def test_a_frame_of_another_size_exits_2_naming_the_file_and_both_sizes(tmp_path, capsys):
    folder = _png_folder(tmp_path / "frames", size_from=12)
    out = tmp_path / "res"
    argv = ["analyze", str(folder), "--fps", "30", "--polygon", POLYGON, "--half-window", "2"]
    line = assert_one_line_failure([*argv, "--out", str(out)], capsys, out,
                                   match="the frame size changes from 64x36 to 72x36 at frame 12")
    assert line.startswith(f"blendvision analyze: error: {folder / 'frame_0012.png'}: ")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frames"]
    code, _, err = run_cli([*argv, "--stop", "12", "--out", str(out)], capsys)  # the first part alone
    assert code == 0, err
    s = json.loads((out / "summary.json").read_text())
    assert (s["frames_read"], s["frames_unreadable"], s["frames_missing"], s["gaps"]) == (12, 0, 0, [])
    assert_array_equal(pd.read_csv(out / "concentration.csv")["marker_px"],
                       np.round(TRUE_C[:12] * AREA).astype(int))


def test_synthetic_drum_video_gives_its_truth_and_cycle_time(tmp_path, capsys):
    """blendvision.synthetic's drum scene (band window file), lossless FFV1."""
    from blendvision import synthetic

    scene = synthetic.DrumScene(frame_size=(320, 200), fps=15.0, duration_s=40.0, seed=1)
    frames = list(synthetic.render_frames(scene))
    truth = synthetic.true_concentration(frames, scene.window(), fps=scene.fps)
    video = tmp_path / "drum.avi"
    with synthetic.VideoFileWriter(video, fps=scene.fps, frame_size=scene.frame_size) as writer:
        for frame in frames:
            writer.write(frame)
    (tmp_path / "w.json").write_text(json.dumps(scene.window_json()))
    out = tmp_path / "res"
    code, _, err = run_cli(["analyze", str(video), "--window", str(tmp_path / "w.json"),
                            "--half-window", "30", "--rpm", str(scene.rpm), "--out", str(out)],
                           capsys)
    assert code == 0, err
    df = pd.read_csv(out / "concentration.csv")
    assert_array_equal(df["marker_px"], truth["marker_px"])
    assert_allclose(df["concentration"], truth["concentration"], rtol=0, atol=0)
    assert_allclose(df["time_s"], truth["time_s"], atol=1e-6)
    s = json.loads((out / "summary.json").read_text())
    known = synthetic.scene_summary(scene)
    assert s["window"]["area_px"] == known["window_px"]
    assert_allclose(s["cycle_time_s"], known["window_cycle_s"], rtol=0.05)
    assert_allclose(s["mixed_level"], known["mixed_concentration"], rtol=0.1)


def test_out_below_a_file_is_refused_before_the_analysis(video, tmp_path, capsys, monkeypatch):
    from blendvision.pipelines import analyze

    def must_not_run(*args, **kwargs):
        raise AssertionError("the video was analysed although --out cannot be written")

    monkeypatch.setattr(analyze, "analyze_video", must_not_run)
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    out = blocker / "res"
    assert cli.main(["analyze", str(video), "--polygon", POLYGON, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is a file, not a folder" in err[0] and "Traceback" not in err[0]


def test_a_series_shorter_than_the_running_window_is_analysed_with_a_warning(video, tmp_path, capsys):
    """Issue 10 item 8: variance left empty and a warning, not a refusal."""
    out = tmp_path / "short"
    code, stdout, err = run_cli(["analyze", str(video), "--polygon", POLYGON, "--half-window", "100",
                                 "--out", str(out)], capsys)
    assert code == 0, err
    assert "longer than the 60 analysed frames" in err
    df = pd.read_csv(out / "concentration.csv")
    assert df["variance"].isna().all() and df["rsd"].isna().all()
    assert df["concentration"].notna().all()
    s = json.loads((out / "summary.json").read_text())
    assert s["blend_time"]["time_s"] is None and s["rsd_blend_time"]["time_s"] is None
    assert len(s["warnings"]) == 1 and "longer than the 60 analysed frames" in s["warnings"][0]
    assert "never" not in stdout and "not reached" in stdout
