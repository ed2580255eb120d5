"""FFmpeg's decoder errors, frame by frame (private; used by the analyze pipeline).

A packet with bit flips often still "decodes": FFmpeg conceals the damage (MJPEG leaves the
rest of the picture as it was in the reused buffer, MPEG-4 and H.264 copy blocks from the
reference) and OpenCV hands the frame on without a sign of trouble. The decoder does log an
error for it (``error dc``, ``error y=12 x=18``, ``concealing 120 DC, 120 AC, 120 MV errors``),
but to the process's stderr, where it cannot be told apart between threads and frames.

:class:`DecoderLog` therefore runs ``ffprobe`` (when it is on ``PATH``) over the stream in a
subprocess, single-threaded so every message belongs to the frame being decoded, with
``-show_log 16`` (errors), which attaches the decoder's messages to the frame they came with.
The frame's index is the position of its packet in the AVI index (AVI files, so a damaged
file keeps the true indices) or its timestamp x fps (other containers). It runs beside the
analysis (started before the frames are read, collected after), and the result is the same
for any number of decoders of the analysis itself.

That is a second decode of the whole file. :class:`DecoderTap` makes it unnecessary for a
clean file: OpenCV's FFmpeg writes its decoder errors (log level "error") to file descriptor 2
during the one decode that produces the frames; the tap reads them there, frame order
unknown (FFmpeg's frame threads), and passes every other line through to the terminal. Only
when the decoder did report errors (or the file shows other damage) does ffprobe run, to place
each message on its frame.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import subprocess
import threading
from pathlib import Path

import blendvision.video.aviindex as _aviindex
from blendvision.ffmpeglog import ADDRESS as _ADDRESS, DecoderTap  # noqa: F401  (DecoderTap: its home is ffmpeglog)

log = logging.getLogger(__name__)

#: FFmpeg's log level of the messages taken (AV_LOG_ERROR).
ERROR_LEVEL = 16


class DecoderLog:
    """``ffprobe``'s decoder errors for the video ``path``, frame by frame.

    ``DecoderLog(path, fps=..., stop_frame=...)`` starts ffprobe at once (reading the frames
    before ``stop_frame``, or all) (``method`` is "ffprobe -show_log",
    or "none" without ffprobe or for a frame folder); :meth:`errors` waits for it and returns
    {frame index: [messages]}. :meth:`close` stops it early (also on errors and signals).
    """

    def __init__(self, path: str | os.PathLike, *, fps: float, stop_frame: int | None = None) -> None:
        self.path = Path(path)
        self.fps = float(fps)
        self._proc: subprocess.Popen | None = None
        self._out: list[str] = []
        self._thread: threading.Thread | None = None
        exe = shutil.which("ffprobe")
        self.method = "none" if exe is None or not self.path.is_file() else "ffprobe -show_log"
        if exe is None or not self.path.is_file():
            return
        # frames up to ``stop_frame`` only (a short range of a long file need not wait for all of
        # it); a damaged AVI's packet times lag the true index, so its end is reached late, not early
        until = [] if stop_frame is None else ["-read_intervals", f"%{(stop_frame + 1) / self.fps:.6f}"]
        cmd = [exe, "-v", "quiet", "-threads", "1", "-show_log", str(ERROR_LEVEL), "-select_streams", "v:0",
               *until, "-show_entries", "frame=best_effort_timestamp_time,pkt_pos:log=message:stream=start_time",
               "-of", "json", str(self.path)]
        self._proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        self._thread = threading.Thread(target=self._read, name="blendvision-decoder-log", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        assert self._proc is not None
        out, _ = self._proc.communicate()  # reads to the end, waits, closes the pipe
        self._out.append(out or "")

    def close(self) -> None:
        """Stop ffprobe if it still runs."""
        if self._proc is not None and self._proc.poll() is None:
            self._proc.kill()
        if self._thread is not None:
            self._thread.join()

    def errors(self) -> dict[int, list[str]]:
        """{frame index: the decoder's error messages} (empty when nothing was logged or no ffprobe)."""
        if self._proc is None or self._thread is None:
            return {}
        self._thread.join()
        try:
            report = json.loads(self._out[0] if self._out else "{}")
        except json.JSONDecodeError:
            log.warning("%s: ffprobe's decoder log could not be read; decoder errors not checked", self.path)
            self.method = "none (ffprobe failed)"
            return {}
        frames = report.get("frames", [])
        streams = report.get("streams") or [{}]
        try:
            start = float(streams[0].get("start_time", 0.0))
        except (TypeError, ValueError):
            start = 0.0
        start = start if start == start else 0.0
        by_offset = self._avi_offsets()
        out: dict[int, list[str]] = {}
        for frame in frames:
            messages = [_ADDRESS.sub(r"\1: ", str(entry.get("message", ""))).strip() for entry in frame.get("logs", [])]
            if not messages:
                continue
            index = self._index(frame, by_offset, start)
            if index is not None:
                out.setdefault(index, []).extend(m for m in messages if m)
        return out

    def _avi_offsets(self) -> dict[int, int] | None:
        """{chunk header offset: frame index} of an AVI file's index (None: no AVI index)."""
        index = _aviindex.read_index(self.path) if _aviindex.is_avi(self.path) else None
        if index is None:
            return None
        return {int(offset): k for k, offset in enumerate(index.offsets.tolist())}

    def _index(self, frame: dict, by_offset: dict[int, int] | None, start: float) -> int | None:
        if by_offset is not None:
            try:
                pos = int(frame.get("pkt_pos", -1))
            except (TypeError, ValueError):
                pos = -1
            # ffprobe's pkt_pos of an AVI frame is its chunk's payload, 8 bytes after the header
            # the index lists; a packet at no indexed chunk is data of a damaged stretch (the
            # reader drops it too)
            return by_offset.get(pos - 8)
        try:
            t = float(frame.get("best_effort_timestamp_time", "nan"))
        except (TypeError, ValueError):
            return None
        return round((t - start) * self.fps) if t == t else None
