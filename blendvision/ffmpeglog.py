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
    bar's carriage-return update, is not held back). Closing restores descriptor 2 and waits
    until everything written before it is read. A child process started inside the block
    (a worker pool, a resource tracker) inherits the pipe as its standard error: the thread
    then passes its lines through to the original standard error until the child closes it.
    :attr:`active` is False when descriptor 2 cannot be redirected (nothing is captured then).
    """

    #: How long closing waits for the thread to read what was written before it, s.
    DRAIN_TIMEOUT_S = 10.0

    def __init__(self) -> None:
        self.messages: list[str] = []
        self.active = False
        self._saved: int | None = None
        self._write_end: int | None = None
        self._thread: threading.Thread | None = None
        self._drained = threading.Event()
        self._sentinel = b"\x00blendvision-tap-" + os.urandom(8).hex().encode() + b"\n"

    def __enter__(self) -> DecoderTap:
        try:
            sys.stderr.flush()
            saved = os.dup(2)
        except (OSError, ValueError):
            return self
        try:
            read_end, write_end = os.pipe()
            out = os.dup(saved)  # the thread's own: it may outlive the block (children)
        except OSError:
            os.close(saved)
            return self
        os.dup2(write_end, 2)
        self._saved, self._write_end, self.active = saved, write_end, True
        self._thread = threading.Thread(target=self._pump, args=(read_end, out),
                                        name="blendvision-decoder-tap", daemon=True)
        self._thread.start()
        return self

    def _pump(self, read_end: int, out: int) -> None:
        pending = b""
        capturing = True
        try:
            while chunk := os.read(read_end, 65536):
                if not capturing:  # after the block: a child's lines, passed through
                    os.write(out, chunk)
                    continue
                data = pending + chunk
                at = data.find(self._sentinel)
                if at >= 0:  # the block's end: what came before is read in full
                    before, after = data[:at], data[at + len(self._sentinel):]
                    *lines, last = before.split(b"\n")
                    for line in lines:
                        self._route(line + b"\n", out)
                    if last:
                        self._route(last, out)
                    if after:
                        os.write(out, after)
                    pending, capturing = b"", False
                    self._drained.set()
                    continue
                *lines, pending = data.split(b"\n")
                for line in lines:
                    self._route(line + b"\n", out)
                if pending and not pending.startswith((b"[", b" ", b"\x00")):
                    os.write(out, pending)  # not FFmpeg's: on to the terminal now
                    pending = b""
            if pending:
                self._route(pending, out)
        except OSError:
            pass
        finally:
            self._drained.set()
            os.close(read_end)
            os.close(out)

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
        os.dup2(self._saved, 2)  # descriptor 2 is the terminal's again
        os.close(self._saved)
        self._saved = None
        if self._write_end is not None:  # everything before this line has been read once it is
            os.write(self._write_end, self._sentinel)
            os.close(self._write_end)
            self._write_end = None
        self._drained.wait(self.DRAIN_TIMEOUT_S)

    @property
    def errors(self) -> list[str]:
        """The decoder's messages (repeat notices left out)."""
        return [m for m in self.messages if not m.startswith("Last message repeated")]


def ffmpeg_logs_to_stderr() -> bool:
    """Whether FFmpeg's messages reach descriptor 2 (OpenCV's own log callback not chosen)."""
    return "OPENCV_FFMPEG_LOGLEVEL" not in os.environ and "OPENCV_FFMPEG_DEBUG" not in os.environ
