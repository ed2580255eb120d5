"""FFmpeg's console log, read off this process's standard error (a leaf: standard library only).

FFmpeg's default log callback writes each message to the C ``stderr`` (file descriptor 2) as
``[codec @ 0x55f1...] message``. OpenCV leaves that callback in place at level "error" unless
``OPENCV_FFMPEG_LOGLEVEL`` or ``OPENCV_FFMPEG_DEBUG`` is set (then OpenCV prints to standard
output itself, :func:`ffmpeg_logs_to_stderr` is False and nothing can be read here).

:class:`DecoderTap` reads those lines while it is open: the analyze pipeline takes the decoder's
errors from the one decode that produces the frames (:mod:`blendvision.video.decoderlog`), and
the command line keeps them off the terminal, so a failing command still prints one line.
"""

from __future__ import annotations

import os
import re
import sys
import threading
from types import TracebackType

#: The decoder context's address in a message ("[mjpeg @ 0x55f1...] error dc"): differs per run.
ADDRESS = re.compile(r"^\[([\w:.,-]+) @ 0x[0-9a-fA-F]+\]\s*")
#: A line of FFmpeg's default log callback: "[codec @ 0x55f1...] message", or its repeat notice.
_FFMPEG_LINE = re.compile(rb"^(\[[\w:.,-]+ @ 0x[0-9a-fA-F]+\] |\s+Last message repeated \d+ times)")


class DecoderTap:
    """FFmpeg's log lines written to this process's standard error while the tap is open.

    ``with DecoderTap() as tap: <decode>`` points file descriptor 2 at a pipe; a thread reads
    it, keeps the lines of FFmpeg's log (:data:`_FFMPEG_LINE`; with OpenCV's default log level
    these are the decoder's errors) in :attr:`messages`, and writes everything else on to the
    original standard error at once (a partial line that cannot be FFmpeg's, such as a progress
    bar's carriage-return update, is not held back). Closing restores descriptor 2.
    :attr:`active` is False when descriptor 2 cannot be redirected (nothing is captured then).
    """

    def __init__(self) -> None:
        self.messages: list[str] = []
        self.active = False
        self._saved: int | None = None
        self._thread: threading.Thread | None = None

    def __enter__(self) -> DecoderTap:
        try:
            sys.stderr.flush()
            saved = os.dup(2)
        except (OSError, ValueError):
            return self
        try:
            read_end, write_end = os.pipe()
        except OSError:
            os.close(saved)
            return self
        os.dup2(write_end, 2)
        os.close(write_end)
        self._saved, self.active = saved, True
        self._thread = threading.Thread(target=self._pump, args=(read_end, saved),
                                        name="blendvision-decoder-tap", daemon=True)
        self._thread.start()
        return self

    def _pump(self, read_end: int, out: int) -> None:
        pending = b""
        try:
            while chunk := os.read(read_end, 65536):
                *lines, pending = (pending + chunk).split(b"\n")
                for line in lines:
                    self._route(line + b"\n", out)
                if pending and not pending.startswith((b"[", b" ")):
                    os.write(out, pending)  # not FFmpeg's: on to the terminal now
                    pending = b""
            if pending:
                self._route(pending, out)
        finally:
            os.close(read_end)

    def _route(self, line: bytes, out: int) -> None:
        if _FFMPEG_LINE.match(line):
            text = ADDRESS.sub(r"\1: ", line.decode("utf-8", "replace")).strip()
            if text:
                self.messages.append(text)
        else:
            os.write(out, line)

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self._saved is None:
            return
        try:
            sys.stderr.flush()
        except (OSError, ValueError):
            pass
        os.dup2(self._saved, 2)  # closes the pipe's last write end: the reader sees its end
        if self._thread is not None:
            self._thread.join()
        os.close(self._saved)
        self._saved = None

    @property
    def errors(self) -> list[str]:
        """The decoder's messages (repeat notices left out)."""
        return [m for m in self.messages if not m.startswith("Last message repeated")]




def ffmpeg_logs_to_stderr() -> bool:
    """Whether FFmpeg's messages reach descriptor 2 (OpenCV's own log callback not chosen)."""
    return "OPENCV_FFMPEG_LOGLEVEL" not in os.environ and "OPENCV_FFMPEG_DEBUG" not in os.environ
