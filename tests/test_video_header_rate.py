"""A frame rate of 0 in an AVI header is refused with a line naming --fps, never read as 25 fps."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from _media import write_mjpeg_avi

from blendvision import cli
from blendvision.video import aviindex


def _zero_rate(path):
    data = bytearray(path.read_bytes())
    at = data.index(b"strh") + 8
    struct.pack_into("<II", data, at + 20, 1, 0)  # dwScale 1, dwRate 0
    path.write_bytes(bytes(data))
    return path


@pytest.fixture
def frames():
    rng = np.random.default_rng(0)
    return [rng.integers(0, 255, (48, 64), dtype=np.uint8) for _ in range(12)]


def test_the_header_rate_is_read_from_the_file(tmp_path, frames):
    path = write_mjpeg_avi(tmp_path / "a.avi", frames, fps=30)
    assert aviindex.header_rate(path) == 30.0
    assert aviindex.header_rate(_zero_rate(path)) == 0.0
    other = tmp_path / "b.png"
    other.write_bytes(b"\x89PNG....")
    assert aviindex.header_rate(other) is None


def test_a_zero_header_rate_asks_for_fps(tmp_path, frames, capsys):
    path = _zero_rate(write_mjpeg_avi(tmp_path / "a.avi", frames, fps=30))
    out = tmp_path / "out"
    assert cli.main(["analyze", str(path), "--polygon", "5,5 60,5 60,40 5,40", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--fps" in err[0] and "a.avi" in err[0] and "0" in err[0]
    assert not out.exists()
    assert cli.main(["analyze", str(path), "--polygon", "5,5 60,5 60,40 5,40", "--fps", "30",
                     "--out", str(out)]) == 0
