"""Folders (or glob patterns) of still frames as a frame source.

The files are taken in natural order (``frame2`` before ``frame10``); a file that cannot be
read is an unreadable frame. When every file name carries a frame number (the last run of
digits in the name), a frame's index is its number minus the first one, so a missing file
leaves a gap in the indices (reported, with its place) instead of shifting every later
frame; two files with the same number are refused (ValueError naming both). A selected
frame whose size differs from the first selected frame's is refused too (ValueError naming
the file and both sizes), as in a video. Used by :class:`blendvision.video.FrameSource`,
which turns the images into gray ``Frame`` s.
"""

from __future__ import annotations

import glob as _glob
import logging
import os
import re
from collections.abc import Callable, Iterator
from pathlib import Path

import cv2
from numpy.typing import NDArray

from blendvision.video.framesize import SizeChange
from blendvision.video.options import FrameRange

log = logging.getLogger(__name__)

IMAGE_EXTENSIONS = (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".bmp")


def natural_key(text: str) -> tuple:
    """Sort key that orders embedded numbers by value: frame2 < frame10."""
    return tuple(int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", text))


def is_image_source(path: str | os.PathLike) -> bool:
    """True for a folder, or for a glob pattern that is not itself an existing file."""
    p = Path(path)
    return p.is_dir() or (not p.exists() and _glob.has_magic(str(path)))


def list_images(path: str | os.PathLike) -> list[Path]:
    """Image files of a folder (by extension) or of a glob pattern, in natural order."""
    p = Path(path)
    if p.is_dir():
        files = [q for q in p.iterdir() if q.is_file() and q.suffix.lower() in IMAGE_EXTENSIONS]
        if not files:
            raise ValueError(
                f"folder {path} holds no frames (files ending in {', '.join(IMAGE_EXTENSIONS)})"
            )
    else:
        files = [Path(q) for q in _glob.glob(str(path)) if Path(q).is_file()]
        if not files:
            raise FileNotFoundError(f"no files match the pattern {path}")
    return sorted(files, key=lambda q: natural_key(str(q)))


def frame_numbers(files: list[Path]) -> list[int] | None:
    """The frame number in each file name (its last run of digits), or None when a name has
    none or the numbers do not rise in the files' order (then the files are indexed by
    their order).

    Raises ValueError, naming two of them, when files carry the same number
    (``frame_0005.png`` and ``frame_5.jpg``, or ``frame_0005.png`` and ``frame_0005.tif``):
    which of them is frame 5 is not known, and reading both would count the frame twice.
    """
    numbers = []
    for file in files:
        digits = re.findall(r"\d+", file.stem)
        if not digits:
            return None
        numbers.append(int(digits[-1]))
    holder: dict[int, Path] = {}
    repeats = []
    for file, number in zip(files, numbers):
        if number in holder:
            repeats.append((holder[number], file, number))
        holder.setdefault(number, file)
    if repeats:
        first, second, number = repeats[0]
        more = f"; {len(repeats) - 1} more file(s) repeat a number" if len(repeats) > 1 else ""
        raise ValueError(f"{first} and {second} carry the same frame number {number} (the last number "
                         f"in a file name){more}: keep one file per frame")
    if numbers != sorted(numbers):
        return None
    return numbers


def first_selected(files: list[Path], *, fps: float, frame_range: FrameRange,
                   indices: list[int] | None = None) -> int:
    """The position of the first file whose frame lies in ``frame_range`` (0 when none does)."""
    for position in range(len(files)):
        index = position if indices is None else indices[position]
        if frame_range.past_stop(index, index / fps):
            break
        if not frame_range.before_start(index, index / fps):
            return position
    return 0


def probe_images(files: list[Path], path: str | os.PathLike, *, first: int = 0) -> tuple[Path, tuple[int, int]]:
    """The first readable image from position ``first`` on (then from the start) and its
    (width, height); ValueError if none can be read."""
    for file in files[first:] + files[:first]:
        image = cv2.imread(str(file), cv2.IMREAD_UNCHANGED)
        if image is not None:
            return file, (image.shape[1], image.shape[0])
    raise ValueError(f"{path}: none of the {len(files)} image files can be read")


def iter_images(
    files: list[Path],
    *,
    fps: float,
    frame_range: FrameRange,
    size: tuple[int, int],
    on_unreadable: Callable[[int], None],
    indices: list[int] | None = None,
    on_missing: Callable[[int, int], None] | None = None,
    size_from: Path | None = None,
) -> Iterator[tuple[int, float, NDArray]]:
    """(index, time_s = index / fps, image as stored) of the selected files.

    ``indices``: each file's frame index (default: its position). Indices skipped between
    two files (inside the selected range) are passed to ``on_missing(lo, hi)`` (half-open).
    A file that cannot be read is passed to ``on_unreadable(index)`` and skipped.

    Raises ValueError naming the file, both sizes and the frame when an image is not
    ``size`` = (width, height), the size of the first selected frame (read from
    ``size_from``): one window and one set of marker counts need one frame size, as for a
    video whose frame size changes.
    """
    first = None
    expected: int | None = None
    for position, file in enumerate(files):
        index = position if indices is None else indices[position]
        time_s = index / fps
        if frame_range.past_stop(index, time_s):
            stop = frame_range.stop_index(fps)
            if on_missing is not None and expected is not None and stop is not None and stop > expected:
                on_missing(expected, stop)
            break
        if frame_range.before_start(index, time_s):
            continue
        lo = frame_range.first_index(fps) if expected is None else expected
        if on_missing is not None and index > lo and indices is not None:
            log.warning("frames %d..%d are missing from the numbered files", lo, index - 1)
            on_missing(lo, index)
        expected = index + 1
        first = index if first is None else first
        if (index - first) % frame_range.step:
            continue
        image = cv2.imread(str(file), cv2.IMREAD_UNCHANGED)
        if image is None:
            log.warning("unreadable frame %d: %s", index, file)
            on_unreadable(index)
            continue
        if (image.shape[1], image.shape[0]) != size:
            change = SizeChange(frame=index, time_s=time_s, previous=size, size=(image.shape[1], image.shape[0]))
            raise ValueError(
                f"{file}: the frame size changes from {change.describe()}; the selected frames of a folder "
                f"must all have the size of the first one{f' ({size_from})' if size_from else ''}. Read each "
                f"part on its own (a frame range that stops at frame {index}) or take the file out")
        yield index, time_s, image
