"""Decoding machinery behind :class:`blendvision.video.FrameSource` (private).

* :func:`probe_video`: what a video file is (frame count, rate, timestamps, pixel format,
  intra-only codec) from its first frames;
* :class:`Counters`, :func:`note_skipped`, :func:`note_end`: the thread-safe tally of read
  and lost frames (decoder skips seen in the timestamps, a stream ending early);
* :func:`decoder_count`: how many parallel decoders (argument, environment, default);
* :func:`prefetch` and :func:`ordered_chunks`: decoding in background threads, one decoder
  running ahead of the consumer, or several decoders taking alternate chunks of frames that
  are handed on in order. Queues are bounded, so memory does not grow with the video.

OpenCV releases the GIL while it decodes, so these threads use a second core.
"""

from __future__ import annotations

import logging
import math
import os
import threading
from collections.abc import Callable, Generator, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from queue import Empty, Full, Queue
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from blendvision.defaults import DECODERS, DECODERS_ENV, decoder_count  # noqa: F401  (their home: defaults)
from blendvision.video.options import FrameRange
import blendvision.video.aviindex as _aviindex

log = logging.getLogger(__name__)

#: Codecs (CAP_PROP_FOURCC) whose frames are all key frames, so seeking is exact.
INTRA_FOURCCS = {b"FFV1", b"MJPG", b"MPNG", b"PNG ", b"Y800", b"GREY", b"HFYU", b"FFVH", b"RGBA",
                 b"\x00\x00\x00\x00", b"DIB ", b"DVSD", b"DV25", b"AVRN", b"MJPA"}
#: Codecs whose decoders hold frames back for reordering (B-frames); in an AVI, which has no
#: presentation times, FFmpeg then times each frame by the packet count at its output, which is
#: ahead by the decoder's delay.
DELAYED_FOURCCS = {b"H264", b"X264", b"AVC1", b"DAVC", b"HEVC", b"HEV1", b"HVC1", b"X265"}
#: Pixel formats (CAP_PROP_CODEC_PIXEL_FORMAT tags) worth trying without conversion to BGR.
NATIVE_TAGS = {b"Y800", b"GREY", b"Y8  ", b"BGRA"}
#: Container frame rates outside [MIN_CONTAINER_FPS, MAX_CONTAINER_FPS] are taken as a broken
#: header and need ``--fps``: no camera used for drum blending records below one frame per
#: two seconds (a revolution at 1-60 rpm would hold a handful of frames) or above 10^4 fps.
MIN_CONTAINER_FPS = 0.5
MAX_CONTAINER_FPS = 1.0e4
#: Frames decoded both ways (BGR -> gray and luma plane) when the luma relation is checked.
LUMA_PROBE_FRAMES = 3
#: Share of probe pixels on which the luma relation must give exactly the BGR path's gray.
LUMA_AGREEMENT = 0.98

PixelPath = Literal["bgr", "native", "luma-full", "luma-limited"]


def luma_tables() -> dict[str, NDArray[np.uint8]]:
    """Gray level of each 8-bit luma value Y, as OpenCV's BGR path followed by BGR2GRAY gives it.

    With BT.601 weights for both the YUV -> RGB matrix (swscale's default) and the gray
    conversion (0.299 R + 0.587 G + 0.114 B), the chroma terms cancel and gray is a function
    of Y alone: ``Y`` for full-range (JPEG, 0-255) streams, and ``(Y - 16) * 255 / 219``
    for limited-range (16-235) ones, where swscale's fixed-point output rounds down
    (measured: exact on every level of MPEG-4, H.264 and DV test streams), clipped to
    0..255. Which one applies is checked per file (:func:`luma_relation`).
    """
    y = np.arange(256, dtype=np.int64)
    limited = np.clip((y - 16) * 255 // 219, 0, 255)
    return {"luma-full": y.astype(np.uint8), "luma-limited": limited.astype(np.uint8)}


def to_gray(image: NDArray) -> NDArray[np.uint8]:
    """Luma of a BGR/BGRA/gray image of uint8 or uint16 (16-bit is scaled to 8-bit).

    16-bit containers are scaled by the bit depth their data really use (10, 12, 14 or
    16 bits, :func:`blendvision.markers.bit_depth`), not always by 65535.
    """
    if image.dtype == np.uint16:
        from blendvision.markers import to_uint8

        image = to_uint8(image)
    elif image.dtype != np.uint8:
        raise ValueError(f"frames of dtype {image.dtype} are not supported; use 8- or 16-bit images")
    if image.ndim == 2:
        return image
    channels = image.shape[2]
    if channels == 1:
        return np.asarray(image[:, :, 0], dtype=np.uint8)
    if channels == 3:
        return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
    if channels == 4:
        return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY), dtype=np.uint8)
    raise ValueError(f"frames with {channels} channels are not supported (use 1, 3 or 4)")


def open_capture(
    path: str | os.PathLike, *, native: bool = False, threads: int | None = None
) -> cv2.VideoCapture:
    """An opened FFmpeg capture of ``path``.

    ``native`` skips OpenCV's conversion to BGR; ``threads`` sets FFmpeg's own decoding
    threads (``CAP_PROP_N_THREADS``; None keeps OpenCV's default, one per core for codecs
    with frame threading such as FFV1).
    """
    params = [] if threads is None else [cv2.CAP_PROP_N_THREADS, int(threads)]
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG, params)
    if not cap.isOpened():
        cap.release()
        raise ValueError(f"{path} is not a readable video (OpenCV/FFmpeg cannot open it)")
    if native:
        cap.set(cv2.CAP_PROP_CONVERT_RGB, 0)
    return cap


@dataclass(frozen=True)
class VideoProbe:
    """What :func:`probe_video` found: ``frame_count`` (None if the container does not say),
    ``fps``, ``timestamp_source``, ``native`` (frames can be read without conversion to BGR),
    ``intra_only`` (every frame a key frame: exact seeks), ``size`` = (width, height),
    ``pixel_path`` (how gray is obtained: "bgr" = OpenCV's BGR then BGR2GRAY, "native" = the
    decoder's own gray/BGRA pixels, "luma-full"/"luma-limited" = the decoder's luma plane
    mapped through ``luma_lut``), ``fourcc`` (the codec tag, 4 bytes)."""

    frame_count: int | None
    fps: float
    timestamp_source: Literal["container", "index/fps"]
    native: bool
    intra_only: bool
    size: tuple[int, int]
    pixel_path: PixelPath = "bgr"
    luma_lut: NDArray[np.uint8] | None = None
    container_fps: float = 0.0
    first_counter: int = 0
    fourcc: bytes = b""


def _native_is_exact(path: Path, cap: cv2.VideoCapture, reference: NDArray) -> bool:
    """Can frames be taken in the decoder's own pixel format with the same gray?

    Gray and packed-BGR streams (e.g. lossless FFV1/PNG/raw) can skip OpenCV's conversion
    to BGR (``CAP_PROP_CONVERT_RGB = 0``), which costs as much as a third of the decoding
    time; the luma is then computed from the native pixels. Only used when the first
    frame gives exactly the same gray both ways; YUV streams always go through BGR.
    """
    tag = int(cap.get(cv2.CAP_PROP_CODEC_PIXEL_FORMAT)) & 0xFFFFFFFF
    if tag.to_bytes(4, "little") not in NATIVE_TAGS:
        return False
    native = open_capture(path, native=True)
    try:
        ok, image = native.read()
    finally:
        native.release()
    return bool(ok) and image is not None and image.shape[:2] == reference.shape[:2] and (
        np.array_equal(to_gray(image), to_gray(reference))
    )


def luma_relation(path: Path) -> tuple[PixelPath, NDArray[np.uint8] | None]:
    """Which luma -> gray relation gives exactly the BGR path's gray for this file, if any.

    Decodes the first ``LUMA_PROBE_FRAMES`` frames with OpenCV's BGR output and with a
    second capture that returns the luma plane
    (``CAP_PROP_CONVERT_RGB = 0`` gives one 8-bit channel, the Y plane, for planar YUV
    streams), and tries each table of :func:`luma_tables`. A table is used when it gives the
    same gray as ``cvtColor(BGR2GRAY)`` on at least ``LUMA_AGREEMENT`` of the pixels and never
    differs by more than one level (colourful footage, whose clipped RGB breaks the chroma
    cancellation, may differ at a few pixels; footage where it fails stays on the BGR path).
    Returns ("bgr", None) when no table qualifies.
    """
    cap, luma = open_capture(path), open_capture(path, native=True)
    try:
        pairs = []
        for _ in range(LUMA_PROBE_FRAMES):
            ok_bgr, bgr = cap.read()
            ok_y, y = luma.read()
            if not (ok_bgr and ok_y) or bgr is None or y is None:
                break
            if y.ndim == 3 and y.shape[2] == 1:
                y = y[:, :, 0]
            if y.ndim != 2 or y.dtype != np.uint8 or y.shape != bgr.shape[:2]:
                return "bgr", None
            pairs.append((to_gray(bgr), y))
    finally:
        cap.release()
        luma.release()
    if not pairs:
        return "bgr", None
    best: tuple[float, PixelPath, NDArray[np.uint8] | None] = (0.0, "bgr", None)
    for name, table in luma_tables().items():
        agree, total, worst = 0, 0, 0
        for gray, y in pairs:
            diff = cv2.absdiff(cv2.LUT(y, table), gray)
            agree += int(np.count_nonzero(diff == 0))
            total += diff.size
            worst = max(worst, int(diff.max()))
        share = agree / total
        if worst <= 1 and share >= LUMA_AGREEMENT and share > best[0]:
            best = (share, name, table)  # type: ignore[assignment]
    return best[1], best[2]


def probe_video(path: Path, user_fps: float | None) -> VideoProbe:
    """Open ``path``, decode its first two frames and describe it (:class:`VideoProbe`).

    ``user_fps`` (already checked) overrides the container's rate and timestamps. Raises
    ValueError if the file cannot be opened, has no decodable frame, or states no rate
    and ``user_fps`` is None.
    """
    cap = open_capture(path)
    try:
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        container_fps = cap.get(cv2.CAP_PROP_FPS)
        if not cap.grab():
            raise ValueError(f"{path} has no decodable video frames")
        t0 = cap.get(cv2.CAP_PROP_POS_MSEC)
        ok, image = cap.retrieve()
        if not ok or image is None:
            raise ValueError(f"{path} has no decodable video frames")
        t1 = cap.get(cv2.CAP_PROP_POS_MSEC) if cap.grab() else None
        native = _native_is_exact(path, cap, image)
        fourcc = int(cap.get(cv2.CAP_PROP_FOURCC)) & 0xFFFFFFFF
        intra_only = fourcc.to_bytes(4, "little").upper() in INTRA_FOURCCS
        delayed = fourcc.to_bytes(4, "little").upper() in DELAYED_FOURCCS
        pixel_path: PixelPath = "native" if native else "bgr"
        lut = None
        if not native and image.ndim == 3:
            pixel_path, lut = luma_relation(path)
    finally:
        cap.release()
    timestamps: Literal["container", "index/fps"] = "index/fps"
    plausible = math.isfinite(container_fps) and MIN_CONTAINER_FPS <= container_fps <= MAX_CONTAINER_FPS
    has_times = t1 is None or (math.isfinite(t0) and math.isfinite(t1) and t1 > t0)
    stated = _aviindex.header_rate(path) if Path(path).is_file() else None
    if user_fps is None and stated is not None and not stated > 0:
        raise ValueError(f"{path} states a frame rate of 0 in its AVI header (the decoder would assume "
                         f"{container_fps:g} fps); give the true rate with --fps")
    if user_fps is not None:
        fps = user_fps
    elif plausible:
        fps = float(container_fps)
        timestamps = "container" if has_times else "index/fps"
    elif math.isfinite(container_fps) and container_fps > 0:
        raise ValueError(
            f"{path} states an implausible frame rate of {container_fps:g} fps (outside "
            f"{MIN_CONTAINER_FPS:g}..{MAX_CONTAINER_FPS:g}); give the true rate with --fps"
        )
    else:
        raise ValueError(f"{path} does not state its frame rate; give it with --fps")
    height, width = image.shape[:2]
    return VideoProbe(frame_count=count if count > 0 else None, fps=fps, timestamp_source=timestamps,
                      native=native or lut is not None, intra_only=intra_only, size=(width, height),
                      pixel_path=pixel_path, luma_lut=lut,
                      container_fps=float(container_fps) if plausible and has_times else 0.0,
                      first_counter=(round(t0 / 1000.0 * container_fps)
                                     if delayed and plausible and math.isfinite(t0) else 0),
                      fourcc=fourcc.to_bytes(4, "little"))


#: A container is taken as constant-rate when every timestamp lies within this fraction of a
#: frame interval of the 1/fps grid (and no two share a grid point).
CFR_TOLERANCE = 0.1


@dataclass(frozen=True)
class PacketScan:
    """Every frame's presentation time (s, sorted) and key-frame flag, from the container."""

    times_s: NDArray[np.float64]
    keyframe: NDArray[np.bool_]

    def grid_indices(self, fps: float) -> NDArray[np.int64] | None:
        """Frame indices ``round(t * fps)`` when the times sit on the 1/fps grid, else None (VFR)."""
        scaled = self.times_s * fps
        indices = np.round(scaled).astype(np.int64)
        on_grid = np.all(np.abs(scaled - indices) <= CFR_TOLERANCE)
        return indices if on_grid and np.all(np.diff(indices) > 0) else None


def scan_packets(path: str | os.PathLike) -> PacketScan | None:
    """Read the container's packets without decoding them (OpenCV's raw mode,
    ``CAP_PROP_FORMAT = -1``): presentation times and key-frame flags
    (``CAP_PROP_LRF_HAS_KEY_FRAME``), sorted by time. None if the file gives no packet times."""
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG, [cv2.CAP_PROP_FORMAT, -1])
    times: list[float] = []
    keys: list[bool] = []
    try:
        while cap.grab():
            times.append(cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0)
            keys.append(bool(cap.get(cv2.CAP_PROP_LRF_HAS_KEY_FRAME)))
    finally:
        cap.release()
    if not times or not np.all(np.isfinite(times)):
        return None
    t = np.asarray(times)
    order = np.argsort(t, kind="stable")
    t, k = t[order], np.asarray(keys, dtype=bool)[order]
    if np.any(np.diff(t) <= 0):
        return None
    return PacketScan(times_s=t, keyframe=k)


@dataclass(frozen=True)
class Gap:
    """A run of frames of the source that is not in the output, where it happened.

    ``first_frame`` .. ``last_frame`` (inclusive) are true frame indices; ``start_s`` and
    ``end_s`` their times (``index / fps``); ``frames`` their number; ``kind``:
    "undecodable" (the frames exist, in the index or the timestamps, but gave no picture),
    "garbage" (decoded but rejected, see :mod:`blendvision.video`), "missing" (image files
    absent from a numbered frame folder) or "truncated" (the stream ended before the frame
    count its container states).
    """

    first_frame: int
    last_frame: int
    start_s: float
    end_s: float
    kind: str

    @property
    def frames(self) -> int:
        return self.last_frame - self.first_frame + 1

    def to_json(self) -> dict[str, int | float | str]:
        return {"first_frame": self.first_frame, "last_frame": self.last_frame, "frames": self.frames,
                "start_s": self.start_s, "end_s": self.end_s, "kind": self.kind}


def merge_runs(runs: Sequence[tuple[int, int, str]], fps: float) -> tuple[Gap, ...]:
    """Gaps from half-open runs ``(lo, hi, kind)``; runs of one kind that touch or overlap
    (a gap split between two decoders' chunks) become one gap, so the list is the same for
    any decoder count."""
    gaps: list[list] = []
    for lo, hi, kind in sorted(runs):
        if gaps and gaps[-1][2] == kind and lo <= gaps[-1][1]:
            gaps[-1][1] = max(gaps[-1][1], hi)
        else:
            gaps.append([lo, hi, kind])
    return tuple(Gap(lo, hi - 1, lo / fps, (hi - 1) / fps, kind) for lo, hi, kind in gaps)


@dataclass
class Counters:
    """Frames read and lost while reading a source; updated from the decoding threads."""

    max_listed: int = 100
    frames_read: int = 0
    frames_unreadable: int = 0
    unreadable_indices: list[int] = field(default_factory=list)
    gap_runs: list[tuple[int, int, str]] = field(default_factory=list)
    truncated: bool = False
    frames_missing: int = 0
    frames_garbage: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def unreadable(self, first: int, count: int = 1) -> None:
        """``count`` frames from ``first`` could not be decoded (also recorded as a gap)."""
        with self.lock:
            self.gap_runs.append((first, first + count, "undecodable"))
            self.frames_unreadable += count
            room = self.max_listed - len(self.unreadable_indices)
            self.unreadable_indices.extend(range(first, first + min(count, max(room, 0))))
            self.unreadable_indices.sort()

    def garbage(self, index: int | None) -> None:
        """A decoded frame rejected as garbage (``index`` None: not a frame of the index)."""
        with self.lock:
            self.frames_garbage += 1
            if index is not None:
                self.gap_runs.append((index, index + 1, "garbage"))

    def gap(self, lo: int, hi: int, kind: str = "undecodable") -> None:
        with self.lock:
            self.gap_runs.append((lo, hi, kind))
            if kind == "missing":  # files absent from a numbered folder: counted where listed
                self.frames_missing += hi - lo

    def gap_count(self) -> int:
        """Runs of undecodable frames; runs that touch (split between decoders) count once."""
        return sum(1 for lo, hi, kind in self.gap_runs_merged() if kind == "undecodable")

    def gap_runs_merged(self) -> list[tuple[int, int, str]]:
        return [(g.first_frame, g.last_frame + 1, g.kind) for g in merge_runs(self.gap_runs, 1.0)]

    def missing(self, count: int, first: int | None = None) -> None:
        with self.lock:
            self.truncated = True
            self.frames_missing += count
            if first is not None:
                self.gap_runs.append((first, first + count, "truncated"))


@dataclass(frozen=True)
class LossContext:
    """What lost frames are judged against: the source's path, selected range, rate and
    container frame count (None if unknown)."""

    path: Path
    frame_range: FrameRange
    fps: float
    frame_count: int | None


def note_skipped(counters: Counters, ctx: LossContext, expected: int, index: int) -> None:
    """Frames ``expected .. index-1`` are in the timestamps but were not decoded.

    Only the part inside the selected range counts.
    """
    stop = ctx.frame_range.stop_index(ctx.fps)
    lo = max(expected, ctx.frame_range.first_index(ctx.fps))
    hi = index if stop is None else min(index, stop)
    if hi > lo:
        log.warning("%s: frames %d..%d could not be decoded", ctx.path, lo, hi - 1)
        counters.unreadable(lo, hi - lo)


def note_end(counters: Counters, ctx: LossContext, expected: int, stop: int | None = None, *,
             warn: bool = True) -> None:
    """The stream ended before frame ``expected`` (and before ``stop``, if given).

    ``warn=False`` counts without a warning: a parallel decoder's chunk knows only its own
    part of the loss, so the reader warns once, from the merged gaps (:func:`warn_truncated`).
    """
    if ctx.frame_count is None:
        return
    stop = ctx.frame_count if stop is None else min(stop, ctx.frame_count)
    range_stop = ctx.frame_range.stop_index(ctx.fps)
    if range_stop is not None:
        stop = min(stop, range_stop)
    start = max(expected, ctx.frame_range.first_index(ctx.fps))
    if stop > start:
        counters.missing(stop - start, start)
        if warn:
            log.warning(
                "%s ends after %d of the %d frames its container reports: %d frames missing",
                ctx.path, expected, ctx.frame_count, stop - start,
            )


def warn_truncated(counters: Counters, ctx: LossContext) -> None:
    """One warning for a stream that ended early, from the merged gaps (what the summary says)."""
    if not counters.truncated or ctx.frame_count is None:
        return
    first = min((lo for lo, _, kind in counters.gap_runs_merged() if kind == "truncated"), default=None)
    if first is not None:
        log.warning("%s ends after %d of the %d frames its container reports: %d frames missing",
                    ctx.path, first, ctx.frame_count, counters.frames_missing)


_DONE = object()
_CHUNK_END = object()


def put(queue: Queue, item, stop: threading.Event) -> bool:
    """Put ``item`` unless ``stop`` is set first; True if it was put."""
    while not stop.is_set():
        try:
            queue.put(item, timeout=0.05)
            return True
        except Full:
            continue
    return False


def prefetch(items: Generator, stop: threading.Event, *, maxsize: int) -> Generator:
    """Run the iterator ``items`` in a background thread, at most ``maxsize`` items ahead.

    The producer's exceptions are re-raised in the consumer. Closing the returned
    generator (or setting ``stop``) stops the producer, which then closes ``items`` in its
    own thread (so a ``cv2.VideoCapture`` is released by the thread that used it).
    """
    queue: Queue = Queue(maxsize=maxsize)
    failure: list[BaseException] = []

    def work() -> None:
        try:
            for item in items:
                if not put(queue, item, stop):
                    break
        except BaseException as exc:  # handed to the consumer
            failure.append(exc)
        finally:
            items.close()
            put(queue, _DONE, stop)

    thread = threading.Thread(target=work, name="blendvision-decode", daemon=True)
    thread.start()
    try:
        while True:
            try:
                item = queue.get(timeout=0.5)
            except Empty:
                if thread.is_alive():
                    continue
                break  # the producer was stopped from outside (FrameSource.close)
            if item is _DONE:
                break
            yield item
    finally:
        stop.set()
        thread.join()
    if failure:
        raise failure[0]


#: Frames a parallel decoder hands over at a time (fewer queue operations per frame).
BATCH_FRAMES = 16


def ordered_chunks(
    chunks: Sequence[tuple[int, int]],
    decode: Callable[[cv2.VideoCapture, int, int], Iterator],
    open_decoder: Callable[[], cv2.VideoCapture],
    stop: threading.Event,
    *,
    decoders: int,
    queue_size: int,
) -> Generator:
    """Decode ``chunks`` = [(lo, hi), ...] with ``decoders`` threads and yield in chunk order.

    Decoder ``w`` opens its own capture (``open_decoder()``) and runs ``decode(cap, lo, hi)``
    on chunks ``w, w + decoders, ...``; its items reach the consumer in batches of up to
    ``BATCH_FRAMES``, and its queue holds at most about ``queue_size`` items. A decoder's
    exception is re-raised in the consumer (after the items it decoded before it); closing
    the generator (or setting ``stop``) stops the decoders, which release their captures
    themselves.
    """
    queues: list[Queue] = [Queue(maxsize=math.ceil(queue_size / BATCH_FRAMES) + 1) for _ in range(decoders)]
    failure: list[BaseException] = []

    def work(worker: int) -> None:
        queue = queues[worker]
        cap = None
        batch: list = []
        try:
            cap = open_decoder()
            for lo, hi in chunks[worker::decoders]:
                for item in decode(cap, lo, hi):
                    batch.append(item)
                    if len(batch) == BATCH_FRAMES:
                        if not put(queue, batch, stop):
                            return
                        batch = []
                if batch and not put(queue, batch, stop):
                    return
                batch = []
                if not put(queue, _CHUNK_END, stop):
                    return
        except BaseException as exc:  # handed to the consumer
            failure.append(exc)
        finally:
            if cap is not None:
                cap.release()
            if batch:
                put(queue, batch, stop)
            put(queue, _DONE, stop)

    threads = [threading.Thread(target=work, args=(w,), name="blendvision-decode", daemon=True)
               for w in range(decoders)]
    for t in threads:
        t.start()
    try:
        for c in range(len(chunks)):
            queue = queues[c % decoders]
            while (item := queue.get()) is not _CHUNK_END:
                if item is _DONE:
                    if failure:
                        raise failure[0]
                    return
                yield from item
    finally:
        stop.set()
        for t in threads:
            t.join()
