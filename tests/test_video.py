"""Frame sources: videos and image folders, orientation, ranges, timestamps, losses, errors."""

from __future__ import annotations

import itertools

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from blendvision import video
from blendvision.video import FrameRange, FrameSource, Orientation, iter_frames, natural_key, read_frame
from _media import write_video

W, H = 64, 40  # non-square on purpose: a transposed index changes the shape


def numbered(i: int, shape=(H, W)) -> np.ndarray:
    """A gray frame whose pixels encode the frame number and their own position."""
    rows, cols = np.indices(shape)
    return ((i * 7 + rows * 3 + cols) % 200 + 20).astype(np.uint8)




def capture_hiding(prop_hidden):
    """A VideoCapture stand-in whose container does not report ``prop_hidden`` (returns 0)."""
    real = cv2.VideoCapture

    class Capture:
        def __init__(self, *args):
            self._cap = real(*args)

        def get(self, prop):
            return 0.0 if prop == prop_hidden else self._cap.get(prop)

        def __getattr__(self, name):
            return getattr(self._cap, name)

    return Capture


@pytest.fixture
def clip(tmp_path):
    frames = [numbered(i) for i in range(30)]
    return write_video(tmp_path / "clip.avi", frames), frames


# ------------------------------------------------------------------ videos
@pytest.mark.parametrize("threaded", [True, False])
def test_lossless_video_round_trip_with_container_times(clip, threaded):
    path, frames = clip
    with FrameSource(path, threaded=threaded) as src:
        got = list(src)
    assert (src.kind, src.fps, src.frame_size, src.frame_count) == ("video", 25.0, (W, H), 30)
    assert [f.index for f in got] == list(range(30))
    assert_allclose([f.time_s for f in got], np.arange(30) / 25.0, atol=1e-9)
    for f, truth in zip(got, frames):
        assert_array_equal(f.gray, truth)
    assert src.stats == video.SourceStats(frames_read=30, timestamp_source="container")


def test_explicit_fps_overrides_the_container(clip):
    path, _ = clip
    src = FrameSource(path, fps=100.0)
    times = [f.time_s for f in src]
    assert_allclose(times, np.arange(30) / 100.0)
    assert src.stats.timestamp_source == "index/fps"


def test_gray_is_luma_of_colour_frames(tmp_path):
    rng = np.random.default_rng(3)
    bgr = [rng.integers(0, 256, (H, W, 3), dtype=np.uint8) for _ in range(3)]
    path = write_video(tmp_path / "colour.avi", bgr, codec="FFV1", color=True)
    for f, image in zip(iter_frames(path), bgr):
        b, g, r = (image[..., k].astype(float) for k in range(3))
        assert_allclose(f.gray, 0.299 * r + 0.587 * g + 0.114 * b, atol=0.51)


def test_video_without_a_frame_rate_needs_fps(clip, monkeypatch):
    path, _ = clip
    monkeypatch.setattr(video.cv2, "VideoCapture", capture_hiding(cv2.CAP_PROP_FPS))
    with pytest.raises(ValueError, match="--fps"):
        FrameSource(path)
    src = FrameSource(path, fps=10.0)
    assert_allclose([f.time_s for f in src][:3], [0.0, 0.1, 0.2])


def test_container_without_timestamps_uses_index_over_fps(clip, monkeypatch):
    path, _ = clip
    monkeypatch.setattr(video.cv2, "VideoCapture", capture_hiding(cv2.CAP_PROP_POS_MSEC))
    src = FrameSource(path)
    got = list(src)
    assert src.stats.timestamp_source == "index/fps"
    assert_allclose([f.time_s for f in got], np.arange(30) / 25.0)


def test_damaged_frames_are_counted_and_skipped(tmp_path):
    frames = [np.full((48, 64), 5 * i, np.uint8) for i in range(40)]
    path = write_video(tmp_path / "m.avi", frames, codec="MJPG")
    data = bytearray(path.read_bytes())
    soi = [i for i in range(len(data) - 1) if data[i] == 0xFF and data[i + 1] == 0xD8]
    assert len(soi) == 40
    for k in (10, 11, 25):  # wipe the start of three JPEG frames
        data[soi[k] + 2 : soi[k] + 200] = bytes(198)
    bad = tmp_path / "bad.avi"
    bad.write_bytes(bytes(data))
    src = FrameSource(bad)
    got = list(src)
    assert [f.index for f in got] == [i for i in range(40) if i not in (10, 11, 25)]
    assert_allclose([f.gray.mean() for f in got], [5 * f.index for f in got], atol=2)
    s = src.stats
    assert (s.frames_read, s.frames_unreadable, s.unreadable_indices) == (37, 3, (10, 11, 25))
    assert (s.timestamp_gaps, s.truncated, s.frames_missing) == (2, False, 0)


def test_truncated_video_reports_lost_frames(clip, tmp_path):
    path, frames = clip
    data = path.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: len(data) // 2])
    src = FrameSource(cut)
    got = list(src)
    s = src.stats
    assert 0 < len(got) < 30
    assert s.truncated and s.frames_missing == 30 - len(got)
    assert s.frames_read + s.frames_missing + s.frames_unreadable == 30
    for f in got:
        assert_array_equal(f.gray, frames[f.index])


def test_truncation_inside_a_range_counts_only_that_range(clip, tmp_path):
    path, _ = clip
    data = path.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: len(data) // 2])
    n = len(list(FrameSource(cut)))
    src = FrameSource(cut, frame_range=FrameRange(stop_frame=n + 3))
    list(src)
    assert src.stats.frames_missing == 3


def test_not_a_video_missing_file_and_empty_video(tmp_path):
    junk = tmp_path / "notes.avi"
    junk.write_text("this is not a video\n" * 50)
    with pytest.raises(ValueError, match="notes.avi"):
        FrameSource(junk)
    with pytest.raises(FileNotFoundError, match="nowhere.avi"):
        FrameSource(tmp_path / "nowhere.avi")
    empty = tmp_path / "empty.avi"
    w = cv2.VideoWriter(str(empty), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"MJPG"), 25, (W, H), False)
    w.release()
    with pytest.raises(ValueError, match="no decodable video frames"):
        FrameSource(empty)


def test_early_exit_stops_the_decoding_thread(clip):
    path, _ = clip
    with FrameSource(path) as src:
        for f in src:
            if f.index == 3:
                break
    assert src.stats.frames_read == 4
    assert all(t.name != "blendvision-decode" for t in __import__("threading").enumerate())


def test_read_frame(clip):
    path, frames = clip
    f = read_frame(path, 17)
    assert f.index == 17
    assert_array_equal(f.gray, frames[17])
    with pytest.raises(ValueError, match="past the end"):
        read_frame(path, 30)
    with pytest.raises(ValueError, match="index"):
        read_frame(path, -1)


# ------------------------------------------------------------------ image folders
def test_folder_natural_sort_time_and_formats(tmp_path):
    names = ["f1.png", "f2.tif", "f10.png", "f9.jpg", "f11.png"]  # natural order: 1 2 9 10 11
    order = [1, 2, 9, 10, 11]
    for name in names:
        i = int(name[1:].split(".")[0])
        gray = np.full((H, W), 10 * i, np.uint8)
        if name.endswith(".tif"):
            cv2.imwrite(str(tmp_path / name), cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR))
        else:
            cv2.imwrite(str(tmp_path / name), gray)
    (tmp_path / "notes.txt").write_text("ignored")
    src = FrameSource(tmp_path, fps=5)
    got = list(src)
    # the numbers 1, 2, 9, 10, 11 say that frames 3..8 are missing: they leave a gap, no shift
    assert src.kind == "images" and src.frame_count == 11
    assert [f.index for f in got] == [0, 1, 8, 9, 10]
    assert_allclose([f.time_s for f in got], np.array([0, 1, 8, 9, 10]) / 5)
    assert_allclose([f.gray.mean() for f in got], [10 * i for i in order], atol=1.5)  # jpg is lossy
    assert src.stats.timestamp_source == "index/fps" and src.stats.clock == "file-numbers"
    assert [(g.first_frame, g.last_frame, g.kind) for g in src.stats.gaps] == [(2, 7, "missing")]
    glob_src = FrameSource(tmp_path / "f1*.png", fps=5)  # f1, f10, f11
    assert_allclose([f.gray.mean() for f in glob_src], [10, 100, 110])
    assert [f.index for f in glob_src] == [0, 9, 10]
    unnumbered = tmp_path / "plain"
    unnumbered.mkdir()
    for name in ("a.png", "b.png", "c.png"):
        cv2.imwrite(str(unnumbered / name), np.zeros((H, W), np.uint8))
    plain = FrameSource(unnumbered, fps=5)
    assert [f.index for f in plain] == [0, 1, 2] and plain.stats.clock == "index/fps"


def test_natural_key():
    assert sorted(["a10", "a9", "a1", "A2"], key=natural_key) == ["a1", "A2", "a9", "a10"]


def test_folder_needs_fps_and_frames(tmp_path):
    cv2.imwrite(str(tmp_path / "0.png"), numbered(0))
    with pytest.raises(ValueError, match="--fps"):
        FrameSource(tmp_path)
    with pytest.raises(ValueError, match="fps"):
        FrameSource(tmp_path, fps=0)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match="holds no frames"):
        FrameSource(empty, fps=5)
    with pytest.raises(FileNotFoundError, match="no files match"):
        FrameSource(tmp_path / "*.tiff", fps=5)
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "0.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match="none of the 1 image files"):
        FrameSource(bad, fps=5)


def test_corrupt_images_are_counted_unreadable(tmp_path):
    for i in range(6):
        cv2.imwrite(str(tmp_path / f"frame_{i}.png"), numbered(i))
    (tmp_path / "frame_2.png").write_bytes(b"\x89PNG broken")
    (tmp_path / "frame_4.png").write_bytes(b"")
    src = FrameSource(tmp_path, fps=10)
    got = list(src)
    assert [f.index for f in got] == [0, 1, 3, 5]
    assert_array_equal(got[2].gray, numbered(3))
    assert (src.stats.frames_unreadable, src.stats.unreadable_indices) == (2, (2, 4))
    assert [(g.first_frame, g.frames, g.kind) for g in src.stats.gaps] == [(2, 1, "undecodable"),
                                                                           (4, 1, "undecodable")]


@pytest.mark.parametrize("other", ["frame_5.jpg", "frame_0005.tif"])
def test_two_files_with_one_frame_number_are_refused_naming_both(tmp_path, other):
    """Which one is frame 5 is not known: no silent switch to the files' order, no frame counted twice."""
    for i in range(8):
        cv2.imwrite(str(tmp_path / f"frame_{i:04d}.png"), numbered(i))
    cv2.imwrite(str(tmp_path / other), numbered(5))
    with pytest.raises(ValueError, match="same frame number 5") as err:
        FrameSource(tmp_path, fps=10)
    message = str(err.value)
    assert str(tmp_path / "frame_0005.png") in message and str(tmp_path / other) in message
    assert "more" not in message


def test_a_glob_over_two_runs_repeats_every_number_and_is_refused(tmp_path):
    for run in ("run1", "run2"):
        (tmp_path / run).mkdir()
        for i in range(3):
            cv2.imwrite(str(tmp_path / run / f"frame_{i:04d}.png"), numbered(i))
    with pytest.raises(ValueError, match=r"run1/frame_0000.png and .*run2/frame_0000.png carry the same "
                                         r"frame number 0 .*; 2 more file\(s\) repeat a number"):
        FrameSource(tmp_path / "run*" / "*.png", fps=10)


def test_a_frame_of_another_size_is_refused_naming_the_file_and_both_sizes(tmp_path):
    """Another size is refused, as in a video (docs/guarantees.md), not counted unreadable."""
    for i in range(8):
        cv2.imwrite(str(tmp_path / f"frame_{i:04d}.png"), numbered(i, (H, W + 1) if i >= 4 else (H, W)))
    src = FrameSource(tmp_path, fps=10)
    with pytest.raises(ValueError) as err:
        list(src)
    assert str(err.value).startswith(
        f"{tmp_path / 'frame_0004.png'}: the frame size changes from {W}x{H} to {W + 1}x{H} at frame 4 "
        f"(t = 0.400 s); the selected frames of a folder must all have the size of the first one "
        f"({tmp_path / 'frame_0000.png'})")
    # each size on its own: the check is against the first selected frame
    before = FrameSource(tmp_path, fps=10, frame_range=FrameRange(stop_frame=4))
    assert [f.index for f in before] == [0, 1, 2, 3] and before.frame_size == (W, H)
    after = FrameSource(tmp_path, fps=10, frame_range=FrameRange(start_s=0.4))
    assert [f.index for f in after] == [4, 5, 6, 7] and after.frame_size == (W + 1, H)
    assert after.stats.frames_unreadable == 0 and after.stats.gaps == ()
    with pytest.raises(ValueError, match=f"frame_0004.png: the frame size changes from {W}x{H} to {W + 1}x{H}"):
        list(FrameSource(tmp_path, fps=10, frame_range=FrameRange(start_frame=2, step=2)))


def test_sixteen_bit_and_bgra_images(tmp_path):
    g = numbered(1)
    cv2.imwrite(str(tmp_path / "a.png"), g.astype(np.uint16) * 257)
    cv2.imwrite(str(tmp_path / "b.png"), cv2.cvtColor(g, cv2.COLOR_GRAY2BGRA))
    got = list(FrameSource(tmp_path, fps=1))
    assert_array_equal(got[0].gray, g)
    assert_array_equal(got[1].gray, g)


def test_float_images_are_refused(tmp_path):
    cv2.imwrite(str(tmp_path / "a.tiff"), numbered(1).astype(np.float32))
    with pytest.raises(ValueError, match="float32"):
        list(FrameSource(tmp_path, fps=1))


# ------------------------------------------------------------------ orientation
NUMPY_ORIENT = {
    "none": lambda a: a,
    "vertical": np.flipud,
    "horizontal": np.fliplr,
    "both": lambda a: np.flipud(np.fliplr(a)),
}


@pytest.mark.parametrize("flip,rotate", list(itertools.product(NUMPY_ORIENT, (0, 90, 180, 270))))
def test_orientation_matches_numpy_flip_then_rot90(flip, rotate):
    image = numbered(0)
    expected = np.rot90(NUMPY_ORIENT[flip](image), k=rotate // 90)  # counter-clockwise
    o = Orientation(flip=flip, rotate_deg=rotate)
    assert_array_equal(o.apply(image), expected)
    assert o.oriented_size((W, H)) == (expected.shape[1], expected.shape[0])


def test_vertical_flip_moves_a_pixel_to_the_mirrored_row():
    image = np.zeros((H, W), np.uint8)
    image[2, 5] = 255
    out = Orientation(flip="vertical").apply(image)
    assert out[H - 1 - 2, 5] == 255 and out.sum() == 255
    out = Orientation(rotate_deg=90).apply(image)  # ccw: column 5 becomes row W-1-5
    assert out.shape == (W, H) and out[W - 1 - 5, 2] == 255


@pytest.mark.parametrize("flip,rotate", list(itertools.product(NUMPY_ORIENT, (0, 90, 180, 270))))
def test_roi_crop_before_orientation_equals_crop_after(tmp_path, flip, rotate):
    frames = [numbered(i) for i in range(3)]
    path = write_video(tmp_path / "c.avi", frames)
    o = Orientation(flip=flip, rotate_deg=rotate)
    ow, oh = o.oriented_size((W, H))
    roi = (3, 5, ow - 7, oh - 2)
    for f, raw in zip(FrameSource(path, orientation=o, roi=roi), frames):
        full = o.apply(raw)
        assert f.origin_px == (3, 5)
        assert_array_equal(f.gray, full[5 : oh - 2, 3 : ow - 7])


def test_orientation_and_roi_errors(clip):
    with pytest.raises(ValueError, match="flip='upside'"):
        Orientation(flip="upside")
    with pytest.raises(ValueError, match="rotate_deg=45"):
        Orientation(rotate_deg=45)
    path, _ = clip
    with pytest.raises(ValueError, match="roi"):
        FrameSource(path, roi=(0, 0, W + 1, 10))
    with pytest.raises(ValueError, match="roi"):
        FrameSource(path, roi=(10, 5, 10, 8))


# ------------------------------------------------------------------ frame ranges
@pytest.mark.parametrize(
    "rng,expected",
    [
        (FrameRange(start_frame=5, stop_frame=20, step=4), [5, 9, 13, 17]),
        (FrameRange(start_s=0.4, stop_s=0.6), [10, 11, 12, 13, 14]),
        (FrameRange(start_frame=28), [28, 29]),
        (FrameRange(stop_s=0.1, step=2), [0, 2]),
        (FrameRange(start_s=0.3, stop_frame=12, step=3), [8, 11]),  # 0.3 s at 25 fps = frame 7.5
    ],
)
def test_frame_ranges_on_video_and_folder(clip, tmp_path, rng, expected):
    path, frames = clip
    got = list(FrameSource(path, frame_range=rng))
    assert [f.index for f in got] == expected
    for f in got:
        assert_array_equal(f.gray, frames[f.index])
    folder = tmp_path / "frames"
    folder.mkdir()
    for i, f in enumerate(frames):
        cv2.imwrite(str(folder / f"{i}.png"), f)
    assert [f.index for f in FrameSource(folder, fps=25, frame_range=rng)] == expected


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(start_frame=-1), "start_frame"),
        (dict(stop_frame=2.5), "stop_frame"),
        (dict(step=0), "step"),
        (dict(start_s=-1.0), "start_s"),
        (dict(stop_s=float("nan")), "stop_s"),
        (dict(start_frame=1, start_s=1.0), "not both"),
        (dict(stop_frame=1, stop_s=1.0), "not both"),
        (dict(start_frame=5, stop_frame=5), "greater than start_frame"),
        (dict(start_s=2.0, stop_s=1.0), "greater than start_s"),
    ],
)
def test_frame_range_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FrameRange(**kwargs)


def test_dropped_frames_before_the_start_are_not_counted(tmp_path):
    frames = [np.full((48, 64), 5 * i, np.uint8) for i in range(20)]
    path = write_video(tmp_path / "m.avi", frames, codec="MJPG")
    data = bytearray(path.read_bytes())
    soi = [i for i in range(len(data) - 1) if data[i] == 0xFF and data[i + 1] == 0xD8]
    data[soi[3] + 2 : soi[3] + 200] = bytes(198)
    bad = tmp_path / "bad.avi"
    bad.write_bytes(bytes(data))
    src = FrameSource(bad, frame_range=FrameRange(start_frame=8))
    assert [f.index for f in src] == list(range(8, 20))
    assert src.stats.frames_unreadable == 0


# ------------------------------------------------------------------ parallel decoding
@pytest.fixture
def damaged(tmp_path):
    """An MJPG clip of 40 frames with frames 10, 11 and 25 damaged, and a truncated copy."""
    frames = [np.full((48, 64), 5 * i, np.uint8) for i in range(40)]
    path = write_video(tmp_path / "m.avi", frames, codec="MJPG")
    data = bytearray(path.read_bytes())
    cut = tmp_path / "cut.avi"
    cut.write_bytes(bytes(data[: len(data) // 2]))
    soi = [i for i in range(len(data) - 1) if data[i] == 0xFF and data[i + 1] == 0xD8]
    for k in (10, 11, 25):
        data[soi[k] + 2 : soi[k] + 200] = bytes(198)
    bad = tmp_path / "bad.avi"
    bad.write_bytes(bytes(data))
    return path, bad, cut


@pytest.mark.parametrize("which", [0, 1, 2])
@pytest.mark.parametrize(
    "rng",
    [FrameRange(), FrameRange(start_frame=7, stop_frame=33), FrameRange(start_s=0.3, stop_s=1.02)],
)
def test_parallel_chunks_equal_sequential_decoding(damaged, monkeypatch, which, rng):
    monkeypatch.setattr(video, "CHUNK_FRAMES", 4)  # many chunk boundaries, some inside gaps
    path = damaged[which]
    par = FrameSource(path, roi=(0, 0, 40, 30), frame_range=rng)
    assert par._chunk_plan() is not None
    seq = FrameSource(path, roi=(0, 0, 40, 30), frame_range=rng, threaded=False)
    assert seq._chunk_plan() is None
    a = [(f.index, f.time_s, f.gray.tobytes()) for f in par]
    b = [(f.index, f.time_s, f.gray.tobytes()) for f in seq]
    assert a == b and len(a) >= 1
    assert par.stats == seq.stats


def test_parallel_path_needs_roi_key_frames_and_step_one(damaged, monkeypatch, tmp_path):
    monkeypatch.setattr(video, "CHUNK_FRAMES", 4)
    path = damaged[0]
    assert FrameSource(path)._chunk_plan() is None  # whole frames: sequential (queue memory)
    assert FrameSource(path, roi=(0, 0, 8, 8), frame_range=FrameRange(step=2))._chunk_plan() is None
    inter = write_video(tmp_path / "p.avi", [numbered(i) for i in range(40)], codec="mp4v")
    assert FrameSource(inter, roi=(0, 0, 8, 8))._chunk_plan() is not None  # AVI index: key frames known
    inter_mp4 = write_video(tmp_path / "p.mp4", [numbered(i) for i in range(40)], codec="mp4v")
    assert FrameSource(inter_mp4, roi=(0, 0, 8, 8))._chunk_plan() is not None  # packet scan: key frames


def test_parallel_early_exit_and_worker_errors(damaged, monkeypatch):
    monkeypatch.setattr(video, "CHUNK_FRAMES", 4)
    path = damaged[0]
    with FrameSource(path, roi=(0, 0, 8, 8)) as src:
        for f in src:
            if f.index == 9:
                break
    assert all(t.name != "blendvision-decode" for t in __import__("threading").enumerate())

    def broken(self, cap, lo, hi, *, crop=False):
        raise RuntimeError("decoder exploded")
        yield

    monkeypatch.setattr(FrameSource, "_span", broken)
    with pytest.raises(RuntimeError, match="decoder exploded"):
        list(FrameSource(path, roi=(0, 0, 8, 8)))
