"""Silent wrong values (issue 13, group 3): a frame size that changes mid-stream.

OpenCV's FFmpeg backend decodes every frame of a stream at the first frame's size, so the
frames after a size change come out rescaled (the window then covers other pixels). The
test videos are built by hand (an MJPEG AVI whose JPEG frames have two sizes, as a
``-c copy`` join of two recordings gives) or, where ffmpeg is installed, by ffmpeg's concat.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest
from _integrity import one_line_error
from _media import write_mjpeg_avi, write_video
from test_video_clocks import barcode_frame, read_barcode

from blendvision.video import FrameRange, FrameSource, framesize

ROOT = Path(__file__).resolve().parents[1]

W, H = 160, 96
BIG = (200, 120)


def two_sizes(n_first: int = 30, n_second: int = 30) -> list[np.ndarray]:
    first = [barcode_frame(i) for i in range(n_first)]
    second = [cv2.resize(barcode_frame(i), BIG, interpolation=cv2.INTER_NEAREST)
              for i in range(n_first, n_first + n_second)]
    return first + second


@pytest.fixture(autouse=True)
def fresh_cache():
    framesize._check.cache_clear()
    yield
    framesize._check.cache_clear()


def test_opencv_really_rescales_the_frames_after_the_change(tmp_path):
    path = write_mjpeg_avi(tmp_path / "joined.avi", two_sizes())
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    shapes = []
    while True:
        ok, image = cap.read()
        if not ok:
            break
        shapes.append(image.shape[:2])
    cap.release()
    assert len(shapes) == 60 and set(shapes) == {(H, W)}  # the later 200x120 frames, squeezed


def test_a_size_change_inside_the_range_is_refused_naming_the_frame(tmp_path):
    path = write_mjpeg_avi(tmp_path / "joined.avi", two_sizes())
    with pytest.raises(ValueError) as err:
        FrameSource(path)
    message = str(err.value)
    assert str(path) in message and "160x96 to 200x120 at frame 30 (t = 1.000 s)" in message
    with pytest.raises(ValueError, match="at frame 30"):
        FrameSource(path, frame_range=FrameRange(start_frame=40))  # rescaled frames only
    with pytest.raises(ValueError, match="at frame 30"):
        FrameSource(path, frame_range=FrameRange(stop_frame=31))
    with FrameSource(path, frame_range=FrameRange(stop_frame=30)) as src:  # the frames before it
        codes = [(f.index, read_barcode(f.gray)) for f in src]
    assert codes == [(i, i) for i in range(30)]
    assert src.reader_record()["frame_size_check"] == "image-headers"


def test_one_size_throughout_is_accepted(tmp_path):
    frames = [barcode_frame(i) for i in range(20)]
    path = write_mjpeg_avi(tmp_path / "one.avi", frames)
    with FrameSource(path) as src:
        assert [read_barcode(f.gray) for f in src] == list(range(20))
    assert src.reader_record()["frame_size_check"] == "image-headers"
    ffv1 = write_video(tmp_path / "lossless.avi", frames)  # FFV1 frames hold no size of their own
    assert FrameSource(ffv1).reader_record()["frame_size_check"] == "container"


def test_analyze_refuses_the_joined_file_with_one_line_and_writes_nothing(tmp_path, capsys):
    path = write_mjpeg_avi(tmp_path / "joined.avi", two_sizes())
    window = tmp_path / "window.json"
    window.write_text(json.dumps({"polygon_px": [[4, 4], [150, 4], [150, 60], [4, 60]], "frame_size": [W, H]}))
    line = one_line_error(["analyze", path, "--window", window, "--half-window", "3", "--out", tmp_path / "o"],
                          capsys)
    assert "joined.avi" in line and "at frame 30" in line
    assert not (tmp_path / "o").exists()
    out = tmp_path / "first"
    code = __import__("blendvision.cli", fromlist=["main"]).main(
        ["analyze", str(path), "--window", str(window), "--half-window", "3", "--stop", "30", "--out", str(out)])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames_analysed"] == 30 and summary["reader"]["frame_size_check"] == "image-headers"


def test_jpeg_and_png_headers_are_read_without_decoding():
    jpeg = cv2.imencode(".jpg", np.zeros((37, 53), np.uint8))[1].tobytes()
    assert framesize.jpeg_size(jpeg) == (53, 37)
    # a 20 kB comment segment before the frame header: found past the first HEAD_BYTES read
    comment = b"\xff\xfe" + (2 + 20000).to_bytes(2, "big") + bytes(20000)
    padded = jpeg[:2] + comment + jpeg[2:]
    assert framesize.jpeg_size(padded[:framesize.HEAD_BYTES]) is None
    assert framesize.jpeg_size(padded) == (53, 37)
    png = cv2.imencode(".png", np.zeros((37, 53), np.uint8))[1].tobytes()
    assert framesize.image_size(png) == (53, 37) and framesize.image_size(b"junk" * 10) is None


def test_the_avi_index_gives_the_size_of_every_chunk(tmp_path):
    frames = two_sizes(5, 5)
    path = write_mjpeg_avi(tmp_path / "joined.avi", frames)
    index = __import__("blendvision.video.aviindex", fromlist=["read_index"]).read_index(path)
    sizes = framesize.image_sizes_from_avi(path, index)
    assert sizes == [(i, (W, H)) for i in range(5)] + [(i, BIG) for i in range(5, 10)]


needs_ffmpeg = pytest.mark.skipif(shutil.which("ffmpeg") is None or shutil.which("ffprobe") is None,
                                  reason="joining streams of other codecs needs ffmpeg")


def _joined(tmp_path, codec: list[str], ext: str):
    parts = []
    for k, frames in enumerate((two_sizes()[:30], two_sizes()[30:])):
        src = write_video(tmp_path / f"src{k}.avi", frames, fps=30.0)
        part = tmp_path / f"part{k}.{ext}"
        subprocess.run(["ffmpeg", "-hide_banner", "-loglevel", "error", "-y", "-i", str(src), *codec, "-g", "10",
                        str(part)], check=True)
        parts.append(part)
    listing = tmp_path / "list.txt"
    listing.write_text("".join(f"file '{p}'\n" for p in parts))
    joined = tmp_path / f"joined.{ext}"
    subprocess.run(["ffmpeg", "-hide_banner", "-loglevel", "error", "-y", "-f", "concat", "-safe", "0", "-i",
                    str(listing), "-c", "copy", str(joined)], check=True)
    return joined


@needs_ffmpeg
@pytest.mark.parametrize(("codec", "ext"), [
    (["-c:v", "mpeg4", "-vtag", "XVID", "-q:v", "3"], "avi"),
    (["-c:v", "libx264", "-pix_fmt", "yuv420p", "-bf", "2"], "ts"),
])
def test_inter_codecs_are_checked_on_their_sequence_headers_or_with_ffprobe(tmp_path, codec, ext, monkeypatch):
    joined = _joined(tmp_path, codec, ext)
    with pytest.raises(ValueError, match="160x96 to 200x120 at frame 30 "):
        FrameSource(joined)
    src = FrameSource(joined, frame_range=FrameRange(stop_frame=30))
    assert src.reader_record()["frame_size_check"] == "sequence-headers"  # read, not decoded
    # the same change as ffprobe's decode of the key frames finds
    probed = framesize.ffprobe_keyframe_sizes(joined, 30.0)
    assert probed is not None
    assert framesize._changes(probed, 30.0) == framesize.check_frame_sizes(
        joined, fourcc=b"H264" if ext == "ts" else b"FMP4", fps=30.0).changes
    # headers that cannot be read: ffprobe decodes the key frames
    framesize._check.cache_clear()
    monkeypatch.setattr(framesize._bitstream, "mpeg4_vol_size", lambda data: None)
    monkeypatch.setattr(framesize._bitstream, "h264_sps_size", lambda data: None)
    with pytest.raises(ValueError, match="160x96 to 200x120 at frame 30 "):
        FrameSource(joined)
    assert FrameSource(joined, frame_range=FrameRange(stop_frame=30)).reader_record()[
        "frame_size_check"] == "ffprobe-keyframes"
    # and without ffprobe such a stream cannot be checked: it is read as before, and the record says so
    framesize._check.cache_clear()
    monkeypatch.setattr(framesize.shutil, "which", lambda name: None)
    unchecked = FrameSource(joined)
    assert unchecked.reader_record()["frame_size_check"] == "none"
    framesize._check.cache_clear()


@needs_ffmpeg
@pytest.mark.parametrize(("codec", "size"), [
    (["-c:v", "mpeg4", "-vtag", "XVID"], (200, 120)),
    (["-c:v", "mpeg4", "-vtag", "DIVX", "-vf", "scale=150:98"], (150, 98)),  # not whole macroblocks
    (["-c:v", "libx264", "-pix_fmt", "yuv420p", "-vf", "scale=150:98"], (150, 98)),  # SPS cropping
    (["-c:v", "libx264", "-pix_fmt", "yuv444p", "-vf", "scale=150:98"], (150, 98)),  # high 4:4:4
    (["-c:v", "libx264", "-pix_fmt", "yuv420p", "-flags", "+ildct+ilme", "-x264-params", "interlaced=1",
      "-vf", "scale=200:120"], (200, 120)),  # field coding: frame_mbs_only = 0
])
def test_sequence_headers_state_the_decoded_size(tmp_path, codec, size):
    from blendvision.video import bitstream

    src = write_video(tmp_path / "src.avi", two_sizes()[30:40], fps=30.0)
    out = tmp_path / "v.avi"
    subprocess.run(["ffmpeg", "-hide_banner", "-loglevel", "error", "-y", "-i", str(src), *codec, str(out)], check=True)
    read = bitstream.h264_sps_size if "libx264" in codec else bitstream.mpeg4_vol_size
    index = __import__("blendvision.video.aviindex", fromlist=["read_index"]).read_index(out)
    sizes = framesize.header_sizes_from_avi(out, index, read)
    decoded = cv2.VideoCapture(str(out)).read()[1].shape[:2][::-1]
    assert sizes and {s for _, s in sizes} == {size} == {tuple(decoded)}
    assert bitstream.h264_sps_size(b"\x00\x00\x01\x67\x64") is None  # a truncated SPS: not read


# ------------------------------------------------------------------ garbage frames (bit flips)

DAMAGED = (40, 41, 120, 251)  # runs of one and two frames


def _flip_scan_bits(data: bytearray, offset: int, length: int, rng: np.random.Generator) -> None:
    """Flip a few bits at the start of the entropy-coded scan of the JPEG at ``offset`` (headers intact)."""
    jpeg = bytes(data[offset:offset + length])
    sos = jpeg.index(b"\xff\xda")
    start = offset + sos + 2 + int.from_bytes(jpeg[sos + 2:sos + 4], "big")
    for pos in start + 16 + rng.choice(64, size=3, replace=False):
        data[pos] ^= 1 << int(rng.integers(8))


@pytest.fixture(scope="module")
def drum_clips(tmp_path_factory):
    """A rotating drum with markers (synthetic, 300 frames at 15 fps) as MJPEG AVI: clean, and with
    bit flips in the scans of the DAMAGED frames."""
    from blendvision import synthetic
    from blendvision.video import aviindex

    folder = tmp_path_factory.mktemp("garbage")
    scene = synthetic.DrumScene(frame_size=(320, 200), fps=15.0, duration_s=20.0, rpm=8.0, seed=3)
    frames = list(synthetic.render_frames(scene))
    clean = write_video(folder / "clean.avi", frames, fps=scene.fps, codec="MJPG")
    index = aviindex.read_index(clean)
    data = bytearray(clean.read_bytes())
    rng = np.random.default_rng(5)
    for k in DAMAGED:
        _flip_scan_bits(data, int(index.offsets[k]) + 8, int(index.sizes[k]), rng)
    damaged = folder / "flipped.avi"
    damaged.write_bytes(bytes(data))
    # and a destroyed stretch before frame 120 (chunk headers gone from frame 100 on): FFmpeg's
    # packet count, and so its timestamps, fall behind the true index after it
    start = int(index.offsets[100])
    data[start:start + len(data) // 50] = rng.integers(0, 256, len(data) // 50, dtype=np.uint8).tobytes()
    (folder / "flipped_and_cut.avi").write_bytes(bytes(data))
    window = folder / "window.json"
    window.write_text(json.dumps(scene.window_json()))
    return {"clean": clean, "damaged": damaged, "window": window, "frames": frames, "scene": scene,
            "cut": folder / "flipped_and_cut.avi", "index": index}


def _analyze(clip, window, out, *extra, decoders="1", monkeypatch):
    from blendvision import cli, video

    monkeypatch.setenv(video.DECODERS_ENV, decoders)
    assert cli.main(["analyze", str(clip), "--window", str(window), "--half-window-s", "2", "--out", str(out),
                     *extra]) == 0
    return json.loads((out / "summary.json").read_text())


def test_bit_flipped_frames_really_decode_to_garbage(drum_clips):
    with FrameSource(drum_clips["damaged"]) as src:
        decoded = {f.index: f.gray for f in src}
    assert sorted(decoded) == list(range(300))  # FFmpeg conceals the damage: every frame "decodes"
    clean, mask = drum_clips["frames"], drum_clips["scene"].window().mask()
    for k in range(300):
        error = np.abs(decoded[k].astype(int) - clean[k].astype(int))[mask].mean()
        assert (error > 10) if k in DAMAGED else (error < 5), (k, error)  # garbage vs JPEG's own loss


needs_ffprobe = pytest.mark.skipif(shutil.which("ffprobe") is None, reason="FFmpeg's decoder log is read by ffprobe")


@needs_ffprobe
def test_garbage_frames_are_flagged_counted_and_left_out_the_same_for_one_and_two_decoders(
        drum_clips, tmp_path, monkeypatch):
    outputs = []
    for decoders in ("1", "2"):
        out = tmp_path / f"d{decoders}"
        _analyze(drum_clips["damaged"], drum_clips["window"], out, decoders=decoders, monkeypatch=monkeypatch)
        outputs.append([(out / name).read_bytes() for name in ("concentration.csv", "summary.json", "quality.csv")])
    assert outputs[0] == outputs[1]
    summary = json.loads(outputs[0][1])
    garbage = summary["garbage_frames"]
    assert garbage["frames"] == list(DAMAGED) and garbage["excluded"] and garbage["count"] == len(DAMAGED)
    # the decoder's log names the frames it concealed (40, 41 are copies of 39: their histogram
    # is a clean frame's); the histogram test finds the frame the decoder did not notice (251)
    assert garbage["decoder_errors"]["frames"] == [40, 41, 120]
    assert garbage["decoder_errors"]["method"] == "ffprobe -show_log"
    assert "error" in garbage["decoder_errors"]["messages"]["40"][0]
    assert garbage["abrupt"]["frames"] == [120, 251]
    assert summary["frames_garbage"] == len(DAMAGED)
    assert [(g["first_frame"], g["last_frame"], g["kind"]) for g in summary["gaps"]] == [
        (40, 41, "garbage"), (120, 120, "garbage"), (251, 251, "garbage")]
    assert summary["frames_analysed"] + summary["frames_garbage"] == 300
    import pandas as pd

    table = pd.read_csv(tmp_path / "d1" / "concentration.csv")
    assert set(table["frame"]).isdisjoint(DAMAGED) and len(table) == 300 - len(DAMAGED)
    quality = pd.read_csv(tmp_path / "d1" / "quality.csv")
    assert quality.loc[quality["garbage"], "frame"].tolist() == list(DAMAGED)
    from blendvision.schema import validate_summary

    validate_summary(summary)


@needs_ffprobe
def test_decoder_errors_keep_their_true_frame_after_a_destroyed_stretch(drum_clips):
    from blendvision.video import aviindex
    from blendvision.video.decoderlog import DecoderLog

    lost = np.flatnonzero(aviindex.damaged_entries(drum_clips["cut"], drum_clips["index"]))
    assert lost.size > 5 and lost[0] == 100 and lost[-1] < 120  # the stretch ends before frame 120
    errors = DecoderLog(drum_clips["cut"], fps=15.0).errors()
    assert sorted(errors) == [40, 41, 120]  # 120 by the AVI index, not by the (shifted) packet count
    # a range that stops early reads only that far (ffprobe -read_intervals)
    assert sorted(DecoderLog(drum_clips["damaged"], fps=15.0, stop_frame=100).errors()) == [40, 41]


def test_without_ffprobe_the_histogram_test_still_flags_what_it_sees(drum_clips, tmp_path, monkeypatch):
    from blendvision.video import decoderlog

    monkeypatch.setattr(decoderlog.shutil, "which", lambda name: None)
    summary = _analyze(drum_clips["damaged"], drum_clips["window"], tmp_path / "n", monkeypatch=monkeypatch)
    garbage = summary["garbage_frames"]
    errors = garbage.pop("decoder_errors")
    # the one decode's own log still says that the decoder met errors; without ffprobe they
    # cannot be placed on frames (a warning says so)
    assert errors.pop("reported_by_decoder") > 0
    assert errors == {"method": "none", "mode": "always", "file_damaged": True, "count": 0,
                      "frames": [], "propagated": 0, "messages": {}}
    assert garbage["frames"] == [120, 251] and summary["frames_garbage"] == 2  # 40, 41 (frozen copies) missed


def test_a_clean_rotating_drum_has_no_garbage_frames(drum_clips, tmp_path, monkeypatch):
    summary = _analyze(drum_clips["clean"], drum_clips["window"], tmp_path / "c", monkeypatch=monkeypatch)
    assert summary["garbage_frames"]["count"] == 0 and summary["frames_garbage"] == 0 and summary["gaps"] == []
    assert summary["garbage_frames"]["decoder_errors"]["file_damaged"] is False
    assert summary["frames_analysed"] == 300
    import pandas as pd

    quality = pd.read_csv(tmp_path / "c" / "quality.csv")
    # the drum's own motion moves the histogram from frame to frame, but never abruptly
    assert quality["histogram_change_z"].max() < 5 and not quality["garbage"].any()


def test_a_bad_decoder_log_mode_exits_2_naming_the_option(drum_clips, tmp_path, capsys):
    from blendvision import cli
    from blendvision.pipelines.analyze import AnalyzeOptions

    with pytest.raises(ValueError, match="--decoder-log"):
        AnalyzeOptions(decoder_log="sometimes")
    out = tmp_path / "bad"
    assert cli.main(["analyze", str(drum_clips["clean"]), "--window", str(drum_clips["window"]),
                     "--decoder-log", "sometimes", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--decoder-log" in err[0] and not out.exists()


@needs_ffprobe
def test_decoder_log_modes(drum_clips, tmp_path, monkeypatch):
    clean = _analyze(drum_clips["clean"], drum_clips["window"], tmp_path / "c", monkeypatch=monkeypatch)
    logged = clean["garbage_frames"]["decoder_errors"]
    # a clean file: its decoder errors are read from the one decode (no ffprobe, no second decode)
    assert logged["method"] == "decoder's own log during the decode" and logged["count"] == 0
    assert logged["mode"] == "always" and logged["reported_by_decoder"] == 0
    # auto: a clean file is decoded once (no log); a damaged one gets the log after the analysis
    auto = _analyze(drum_clips["clean"], drum_clips["window"], tmp_path / "a", "--decoder-log", "auto",
                    monkeypatch=monkeypatch)["garbage_frames"]["decoder_errors"]
    assert auto["method"] == "none" and auto["file_damaged"] is False
    damaged = _analyze(drum_clips["damaged"], drum_clips["window"], tmp_path / "d", "--decoder-log", "auto",
                       monkeypatch=monkeypatch)["garbage_frames"]
    assert damaged["decoder_errors"]["method"] == "ffprobe -show_log" and damaged["frames"] == [40, 41, 120, 251]
    never = _analyze(drum_clips["damaged"], drum_clips["window"], tmp_path / "n", "--no-decoder-log",
                     monkeypatch=monkeypatch)["garbage_frames"]
    assert never["decoder_errors"]["method"] == "none" and never["frames"] == [120, 251]


@needs_ffprobe
def test_keep_garbage_frames_keeps_them_in_the_series_and_still_lists_them(drum_clips, tmp_path, monkeypatch):
    summary = _analyze(drum_clips["damaged"], drum_clips["window"], tmp_path / "k", "--keep-garbage-frames",
                       monkeypatch=monkeypatch)
    assert summary["frames_analysed"] == 300 and summary["frames_garbage"] == 0 and summary["gaps"] == []
    assert summary["garbage_frames"]["frames"] == list(DAMAGED) and not summary["garbage_frames"]["excluded"]


def test_abrupt_change_separates_garbage_from_motion_marker_spikes_and_steps():
    from blendvision import quality as q

    n, bins = 60, q.HISTOGRAM_BINS
    c = 0.05 + 0.3 * np.arange(n) / n  # markers coming into the window, gradually

    def split(c, white_bin=25, extra=None):
        h = np.zeros((len(c), 2 * bins))
        h[:, 2] = c  # marker pixels: gray 16-23
        h[np.arange(len(c)), bins + np.broadcast_to(white_bin, len(c))] = 1 - c
        if extra is not None:  # garbage: pixels at gray levels the scene does not have
            for k, share in extra.items():
                h[k, bins + white_bin] -= share
                h[k, bins + 14] += share
        return h

    assert np.all(np.abs(q.abrupt_change(split(c))) < 1e-12)
    spike = c.copy()
    spike[[10, 30, 31]] += 0.25  # a cluster of markers passing in one or two frames: not garbage
    assert np.all(np.abs(q.abrupt_change(split(spike))) < 1e-12)
    damaged = {10: 0.1, 30: 0.1, 31: 0.08, 0: 0.1, n - 1: 0.1}  # one frame, two frames, both ends
    change = q.abrupt_change(split(c, extra=damaged))
    assert sorted(np.flatnonzero(change > 0.05)) == sorted(damaged) and np.nanmax(np.delete(change, list(damaged))) < 0.01
    drift = split(c)  # the light dims gradually: the white pixels move from class 25 to 24
    t = np.arange(n) / n
    drift[:, bins + 24], drift[:, bins + 25] = t * (1 - c), (1 - t) * (1 - c)
    assert q.abrupt_change(drift).max() < 1e-3  # (<= 0 on the way from B to A)
    stepped = split(c, white_bin=np.where(np.arange(n) < 40, 25, 27))  # the light changed for good
    assert np.all(q.abrupt_change(stepped) < 1e-12)
    # a gap in the frame numbers (a new scene after it): no frame is flagged across it
    frames = np.r_[0:30, 100:130]
    jump = split(c, white_bin=np.where(np.arange(n) < 30, 25, 20))
    assert np.all(q.abrupt_change(jump, frames=frames) < 1e-12)
    assert np.isnan(q.abrupt_change(split(c)[:2])).all()



@needs_ffmpeg
def test_mjpeg_in_another_container_is_checked_from_the_demuxers_packets(tmp_path):
    avi = write_mjpeg_avi(tmp_path / "joined.avi", two_sizes())
    mkv = tmp_path / "joined.mkv"
    subprocess.run(["ffmpeg", "-hide_banner", "-loglevel", "error", "-y", "-i", str(avi), "-c", "copy", str(mkv)],
                   check=True)
    check = framesize.check_frame_sizes(mkv, fourcc=b"MJPG", fps=30.0)
    assert check.method == "image-headers"
    assert [(c.frame, c.previous, c.size) for c in check.changes] == [(30, (W, H), BIG)]
    with pytest.raises(ValueError, match="at frame 30"):
        FrameSource(mkv)


def test_dv_frames_state_their_line_standard_in_the_dif_header():
    header = bytearray(80 * 6)  # header DIF block (section type 0), then the VAUX block's source pack
    assert framesize.dv_size(header) == (720, 480)  # DSF 0: 525 lines / 60 fields
    header[3] |= 0x80
    assert framesize.dv_size(header) == (720, 576)  # DSF 1: 625 / 50
    header[80 * 5 + 48 + 3] = 0x14  # DVCPRO HD signal type: not a standard-definition size
    assert framesize.dv_size(header) is None
    assert framesize.dv_size(b"\x60" + bytes(600)) is None  # not a header block


@needs_ffmpeg
def test_a_dv_file_joined_from_ntsc_and_pal_parts_is_refused(tmp_path):
    parts = []
    for name, size, rate, pix in (("ntsc", "720x480", "30000/1001", "yuv411p"), ("pal", "720x576", "25", "yuv420p")):
        part = tmp_path / f"{name}.avi"
        subprocess.run(["ffmpeg", "-hide_banner", "-loglevel", "error", "-y", "-f", "lavfi", "-i",
                        f"testsrc=size={size}:rate={rate}", "-frames:v", "12", "-c:v", "dvvideo", "-pix_fmt", pix,
                        str(part)], check=True)
        parts.append(part)
    assert FrameSource(parts[0]).reader_record()["frame_size_check"] == "image-headers"
    listing = tmp_path / "list.txt"
    listing.write_text("".join(f"file '{p}'\n" for p in parts))
    joined = tmp_path / "joined.avi"
    subprocess.run(["ffmpeg", "-hide_banner", "-loglevel", "error", "-y", "-f", "concat", "-safe", "0", "-i",
                    str(listing), "-c", "copy", str(joined)], check=True)
    with pytest.raises(ValueError, match="720x480 to 720x576 at frame 12 "):
        FrameSource(joined)


@needs_ffprobe
def test_an_error_in_an_inter_frame_stream_taints_the_frames_up_to_the_next_key_frame(drum_clips, tmp_path,
                                                                                      monkeypatch):
    from pathlib import Path

    from blendvision.video import aviindex

    frames, scene = drum_clips["frames"], drum_clips["scene"]
    clean = Path(write_video(tmp_path / "xvid.avi", frames, fps=scene.fps, codec="XVID"))
    index = aviindex.read_index(clean)
    keys = np.flatnonzero(index.keyframe)
    assert 12 <= np.diff(keys).min()  # inter frames between the key frames
    data = bytearray(clean.read_bytes())
    rng = np.random.default_rng(1)
    for k in (40, 121):  # P frames
        offset, size = int(index.offsets[k]) + 8, int(index.sizes[k])
        for pos in offset + 20 + rng.choice(size - 30, 3, replace=False):
            data[pos] ^= 1 << int(rng.integers(8))
    damaged = tmp_path / "xvid_flipped.avi"
    damaged.write_bytes(bytes(data))
    mask = scene.window().mask()

    def window_error(path):
        with FrameSource(path) as src:
            return {f.index: np.abs(f.gray.astype(int) - frames[f.index].astype(int))[mask].mean() for f in src}

    bad, ref = window_error(damaged), window_error(clean)
    spoiled = sorted(k for k in bad if bad[k] > 2 * ref[k] + 2)  # visibly wrong in the window
    expected = [*range(40, int(keys[keys > 40][0])), *range(121, int(keys[keys > 121][0]))]
    assert spoiled == expected  # the damage runs on to the next key frame
    summary = _analyze(damaged, drum_clips["window"], tmp_path / "o", monkeypatch=monkeypatch)
    garbage = summary["garbage_frames"]
    assert garbage["decoder_errors"]["frames"] == [40, 121]  # what FFmpeg logs ...
    assert garbage["frames"] == expected and garbage["decoder_errors"]["propagated"] == len(expected) - 2


@pytest.mark.parametrize("pread", [True, False], ids=["pread", "seek-read"])
def test_damaged_entries_flags_exactly_the_chunks_whose_header_is_gone(tmp_path, monkeypatch, pread):
    """A chunk whose id or size field was overwritten, and the chunks cut off by a truncation,
    are damaged; every other indexed chunk is not (with os.pread, and without it, as on Windows)."""
    import os

    from blendvision.video import aviindex

    if not pread:
        monkeypatch.delattr(os, "pread", raising=False)

    source = ROOT / "sample_frames" / "drum.avi"
    index = aviindex.read_index(source)
    assert index is not None and not aviindex.damaged_entries(source, index).any()
    data = bytearray(source.read_bytes())
    o = index.offsets.tolist()
    data[o[7] + 2:o[7] + 4] = b"xx"  # the id "00dc" -> "00xx"
    data[o[300] + 4] ^= 0x01  # the size field, one bit
    data[o[301] + 7] = 0x7F  # the size field's high byte
    cut = o[-3] + 8 + int(index.sizes[-3]) - 1  # the third-last chunk loses its last byte
    damaged = tmp_path / "damaged.avi"
    damaged.write_bytes(bytes(data[:cut]))
    bad = np.flatnonzero(aviindex.damaged_entries(damaged, index))
    assert bad.tolist() == [7, 300, 301, index.frame_count - 3, index.frame_count - 2, index.frame_count - 1]


@pytest.mark.parametrize("side", [1, 4, 7])
def test_abrupt_change_in_blocks_is_the_whole_runs(monkeypatch, side):
    """The abrupt-change test works through long runs in blocks (bounded temporaries): the
    result is the same, to the bit, whatever the block size, at every block boundary."""
    from blendvision import quality

    rng = np.random.default_rng(side)
    h = rng.dirichlet(np.ones(2 * quality.HISTOGRAM_BINS), 157)
    h[60] = rng.dirichlet(np.ones(2 * quality.HISTOGRAM_BINS))  # a garbage-like frame
    monkeypatch.setattr(quality, "_CHANGE_BLOCK_FRAMES", 10**6)
    whole = quality.abrupt_change(h)
    for block in (1, 2, 5, 13, 64, 150):
        monkeypatch.setattr(quality, "_CHANGE_BLOCK_FRAMES", block)
        assert np.array_equal(quality.abrupt_change(h), whole, equal_nan=True)
