"""The decoder's errors from the one decode (blendvision.ffmpeglog.DecoderTap) and key frames
compared like with like by the abrupt-change test (a clean file's key frames are not garbage)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import numpy as np
import pandas as pd
import pytest

from blendvision import quality as q
from blendvision.ffmpeglog import DecoderTap

needs_ffmpeg = pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="encodes MPEG-4 with ffmpeg")


def test_the_tap_keeps_ffmpegs_lines_and_passes_every_other_line_on(capfd):
    with DecoderTap() as tap:
        assert tap.active
        os.write(2, b"[mpeg4 @ 0x55820fa4e640] ac-tex damaged at 29 15\n")
        os.write(2, b"an ordinary line\n")
        os.write(2, b"    Last message repeated 3 times\n")
        os.write(2, b"[h264 @ 0x5582] concealing 120 DC, 120 AC, 120 MV errors in P frame\n")
        os.write(2, b"progress 10%\r")  # a partial line that is not FFmpeg's goes on at once
    os.write(2, b"[mjpeg @ 0x1] after the tap\n")  # descriptor 2 is restored
    err = capfd.readouterr().err
    assert tap.errors == ["mpeg4: ac-tex damaged at 29 15",
                          "h264: concealing 120 DC, 120 AC, 120 MV errors in P frame"]
    assert len(tap.messages) == 3  # the repeat notice is kept, but is no error of its own
    assert err == "an ordinary line\nprogress 10%\r[mjpeg @ 0x1] after the tap\n"


def _gop_series(n: int, gop: int, rng: np.random.Generator, *, garbage: dict[int, float] | None = None):
    """Split histograms of a clean inter-frame stream: each group of pictures has a look of its own
    (a share of the white pixels one gray class up), which its key frame, quantised afresh, shows
    more strongly than the frames predicted from it; plus per-frame noise. ``garbage``: frames
    with pixels moved to a gray class the scene does not have."""
    bins = q.HISTOGRAM_BINS
    h = np.zeros((n, 2 * bins))
    c = 0.05 + 0.01 * np.sin(np.arange(n) / 15)
    h[:, 2] = c
    look = np.repeat(rng.normal(0.0, 0.004, n // gop + 1), gop)[:n] + 0.012 * (np.arange(n) % gop == 0)
    noise = rng.normal(0, 0.0005, n)
    h[:, bins + 25] = (1 - c) * (0.8 - look + noise)
    h[:, bins + 26] = (1 - c) * (0.2 + look - noise)
    for k, share in (garbage or {}).items():
        h[k, bins + 25] -= share
        h[k, bins + 14] += share
    table = pd.DataFrame({"frame": np.arange(n), "time_s": np.arange(n) / 30.0,
                          "sharpness": 100.0, "brightness": 200.0})
    return table, h


def test_key_frames_of_a_clean_stream_are_compared_like_with_like():
    rng = np.random.default_rng(11)
    n, gop = 360, 12
    table, h = _gop_series(n, gop, rng)
    keys = np.arange(n) % gop == 0
    pooled = q.flag_frames(table, histograms=h)
    assert pooled["abrupt"].to_numpy()[keys].sum() > 5  # every key frame stands out of its past
    flagged = q.flag_frames(table, histograms=h, key_frames=keys)
    assert not flagged["abrupt"].any()
    assert flagged["histogram_change_z"].abs().max() < 5


def test_garbage_is_still_seen_in_predicted_frames_and_in_a_key_frame_unlike_its_group():
    rng = np.random.default_rng(12)
    n, gop = 360, 12
    table, h = _gop_series(n, gop, rng, garbage={100: 0.05, 101: 0.05, 240: 0.05})
    keys = np.arange(n) % gop == 0
    flagged = q.flag_frames(table, histograms=h, key_frames=keys)
    assert flagged.loc[flagged["abrupt"], "frame"].tolist() == [100, 101, 240]  # 240: a key frame


def test_key_frame_flags_must_match_the_frames():
    table, h = _gop_series(40, 12, np.random.default_rng(13))
    with pytest.raises(ValueError, match="key-frame flags"):
        q.flag_frames(table, histograms=h, key_frames=np.zeros(39, bool))


@needs_ffmpeg
def test_a_clean_mpeg4_file_is_decoded_once_and_a_damaged_one_gets_its_errors_placed(tmp_path, monkeypatch):
    """Clean: no ffprobe is started (the decoder's own log said nothing); damaged: the frames the
    one decode reported errors for are placed by ffprobe, the same as its log alone gives."""
    from blendvision import cli, synthetic
    from blendvision.video import decoderlog
    from tests._media import write_video

    scene = synthetic.DrumScene(frame_size=(320, 200), fps=15.0, duration_s=20.0, rpm=8.0, seed=3)
    src = write_video(tmp_path / "src.avi", list(synthetic.render_frames(scene)), fps=scene.fps)
    window = tmp_path / "window.json"
    window.write_text(json.dumps(scene.window_json()))
    clean = tmp_path / "clean.avi"
    subprocess.run(["ffmpeg", "-hide_banner", "-loglevel", "error", "-y", "-i", str(src), "-c:v", "mpeg4",
                    "-vtag", "XVID", "-q:v", "4", "-g", "12", str(clean)], check=True)
    data = bytearray(clean.read_bytes())
    for at in (len(data) // 3, len(data) // 2):
        for i in range(at, at + 3000, 7):
            data[i] ^= 0x5A
    damaged = tmp_path / "damaged.avi"
    damaged.write_bytes(bytes(data))
    started = []
    real = decoderlog.DecoderLog.__init__

    def counting(self, *args, **kwargs):
        started.append(args[0])
        real(self, *args, **kwargs)

    monkeypatch.setattr(decoderlog.DecoderLog, "__init__", counting)
    summaries = {}
    for name, video in (("clean", clean), ("damaged", damaged)):
        out = tmp_path / name
        assert cli.main(["analyze", str(video), "--window", str(window), "--half-window-s", "2",
                         "--out", str(out)]) == 0
        summaries[name] = json.loads((out / "summary.json").read_text())["garbage_frames"]["decoder_errors"]
    assert [str(p) for p in started] == [str(damaged)]
    assert summaries["clean"]["reported_by_decoder"] == 0 and summaries["clean"]["count"] == 0
    errors = summaries["damaged"]
    assert errors["reported_by_decoder"] > 0 and errors["method"] == "ffprobe -show_log"
    alone = decoderlog.DecoderLog(damaged, fps=scene.fps).errors()
    assert errors["frames"] == sorted(alone) and errors["count"] > 0


@needs_ffmpeg
def test_the_command_line_keeps_ffmpegs_console_lines_off_stderr(tmp_path):
    """A bare decode of a damaged file prints FFmpeg's errors; blendvision analyze, in its own
    process, shows only its own lines."""
    import sys

    from blendvision import synthetic
    from tests._media import write_video

    scene = synthetic.DrumScene(frame_size=(320, 200), fps=15.0, duration_s=8.0, rpm=8.0, seed=3)
    src = write_video(tmp_path / "src.avi", list(synthetic.render_frames(scene)), fps=scene.fps)
    video = tmp_path / "v.avi"
    subprocess.run(["ffmpeg", "-hide_banner", "-loglevel", "error", "-y", "-i", str(src), "-c:v", "mpeg4",
                    "-vtag", "XVID", "-q:v", "4", "-g", "12", str(video)], check=True)
    data = bytearray(video.read_bytes())
    for i in range(len(data) // 2, len(data) // 2 + 3000, 7):
        data[i] ^= 0x5A
    video.write_bytes(bytes(data))
    window = tmp_path / "window.json"
    window.write_text(json.dumps(scene.window_json()))
    ffmpeg_line = "^\\[\\w+ @ 0x"
    bare = subprocess.run([sys.executable, "-c", "import cv2, sys\ncap = cv2.VideoCapture(sys.argv[1])\n"
                           "while cap.grab(): pass", str(video)], capture_output=True, text=True)
    assert any(__import__("re").match(ffmpeg_line, line) for line in bare.stderr.splitlines())
    done = subprocess.run([sys.executable, "-m", "blendvision.cli", "analyze", str(video), "--window", str(window),
                           "--half-window-s", "1", "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert not any(__import__("re").match(ffmpeg_line, line) for line in done.stderr.splitlines()), done.stderr
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["garbage_frames"]["decoder_errors"]["reported_by_decoder"] > 0


def test_a_child_that_outlives_the_tap_neither_hangs_it_nor_loses_its_lines(capfd):
    """A worker pool or resource tracker started inside the block inherits the pipe: closing does
    not wait for it, and its later lines still reach the terminal."""
    import sys
    import time

    tap = DecoderTap()
    tap.__enter__()
    child = subprocess.Popen([sys.executable, "-c", "import sys, time\ntime.sleep(1.0)\n"
                              "print('a line of the child', file=sys.stderr)"])
    os.write(2, b"before the end\n")
    t0 = time.monotonic()
    tap.__exit__(None, None, None)
    assert time.monotonic() - t0 < 0.9  # closing did not wait for the child's end
    child.wait(timeout=30)
    time.sleep(0.2)
    err = capfd.readouterr().err
    assert "before the end\n" in err and "a line of the child" in err


def test_the_abrupt_limit_grows_with_the_frames_tested_and_still_flags_garbage():
    """A fixed z over more frames finds more tail events of clean video; the limit grows like the
    largest of n normal deviates, and garbage as strong as the MJPEG bit flips' (z 7.9) is flagged
    up to 10^5 frames."""
    assert q.abrupt_z_limit(5.0, 300) < 5.2 < q.abrupt_z_limit(5.0, 1800) < 6.0 < q.abrupt_z_limit(5.0, 9000) < 6.5
    assert q.abrupt_z_limit(5.0, 10**5) < 7.85
    assert q.abrupt_z_limit(5.0, 10) == 5.0 and q.abrupt_z_limit(8.0, 9000) == 8.0
    rng = np.random.default_rng(14)
    n = 9000
    table = pd.DataFrame({"frame": np.arange(n), "time_s": np.arange(n) / 30.0, "sharpness": 100.0,
                          "brightness": 200.0})
    hist = np.zeros((n, 2 * q.HISTOGRAM_BINS))
    hist[:, 2] = 0.05
    share = 0.5 + rng.normal(0, 0.004, n)
    hist[:, q.HISTOGRAM_BINS + 25], hist[:, q.HISTOGRAM_BINS + 26] = 0.95 * share, 0.95 * (1 - share)
    hist[4000, q.HISTOGRAM_BINS + 25] -= 0.08
    hist[4000, q.HISTOGRAM_BINS + 14] += 0.08  # garbage: a class the scene does not have
    flagged = q.flag_frames(table, histograms=hist)
    assert flagged.loc[flagged["abrupt"], "frame"].tolist() == [4000]


@needs_ffmpeg
def test_analyze_hands_the_streams_key_frames_to_the_garbage_test(tmp_path, monkeypatch):
    """The pipeline passes the container's key frames of an inter-frame stream (GOP 12 here) to
    flag_frames, so they are compared like with like; an intra-only stream passes none."""
    from blendvision import cli, quality, synthetic
    from tests._media import write_video

    scene = synthetic.DrumScene(frame_size=(320, 200), fps=15.0, duration_s=6.0, rpm=8.0, seed=3)
    src = write_video(tmp_path / "src.avi", list(synthetic.render_frames(scene)), fps=scene.fps)
    window = tmp_path / "window.json"
    window.write_text(json.dumps(scene.window_json()))
    inter = tmp_path / "inter.avi"
    subprocess.run(["ffmpeg", "-hide_banner", "-loglevel", "error", "-y", "-i", str(src), "-c:v", "mpeg4",
                    "-vtag", "XVID", "-q:v", "4", "-g", "12", "-bf", "0", str(inter)], check=True)
    seen = []
    real = quality.flag_frames

    def recording(table, **kwargs):
        seen.append(kwargs.get("key_frames"))
        return real(table, **kwargs)

    monkeypatch.setattr(quality, "flag_frames", recording)
    for video in (inter, src):
        assert cli.main(["analyze", str(video), "--window", str(window), "--half-window-s", "1",
                         "--out", str(tmp_path / video.stem)]) == 0
    keys, intra = seen
    assert intra is None  # FFV1: every frame a key frame
    assert keys is not None and np.flatnonzero(keys).tolist() == list(range(0, 90, 12))
