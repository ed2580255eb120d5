"""The grain-scale bed mask (blendvision.grainmask) on drums rendered at grain scale.

tests/_grain_drum.py draws every grain as a shaded disc in linear light (then sRGB-encoded, blurred
and noisy, as a camera records it), with the dark end wall showing between the grains and above a
bumpy surface: the view of a DEM drum through its end wall. Its truth is exact: the marker grains
by count (centres in the window) and, per pixel, the area of marker and of any grain.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from _grain_drum import GrainDrum, area_truth, count_in_window
from _media import write_video
from matplotlib.path import Path as MplPath

from blendvision import cli
from blendvision import grainmask as gm


def _bed_region(drum: GrainDrum, margin_px: float) -> np.ndarray:
    w, h = drum.size
    yy, xx = np.mgrid[0:h, 0:w]
    cx, cy = drum.centre
    nx, ny = drum.surface_normal()
    depth = (xx - cx) * nx + (yy - cy) * ny - drum.fill_depth_px
    return (depth > margin_px) & (np.hypot(xx - cx, yy - cy) < drum.radius_px - margin_px)


@pytest.mark.parametrize("grain_px, blur, radius_fraction", [
    (6, 0.8, 0.47), (9, 0.8, 0.47), (12, 1.2, 0.47), (16, 1.0, 0.47),
    (9, 0.8, 0.5), (12, 1.2, 0.5), (16, 1.0, 0.5), (20, 1.0, 0.5),
])
def test_the_grain_size_is_read_from_the_texture(grain_px, blur, radius_fraction):
    drum = GrainDrum(size=(720, 480), radius_px=220, grain_px=grain_px, fill_depth_px=40, blur_sigma_px=blur,
                     radius_fraction=radius_fraction)
    frame = drum.frame(1.0, np.random.default_rng(1))
    d = gm.grain_size_px(frame, _bed_region(drum, 10), threshold=70)
    assert d == pytest.approx(grain_px, rel=0.1)


def test_no_texture_no_grain_size():
    flat = np.full((200, 200), 180, np.uint8)
    assert gm.estimate_grain_px(flat, np.ones_like(flat, bool), threshold=70) is None
    assert gm.grain_size_px(flat, np.zeros_like(flat, bool), threshold=70) is None


@pytest.mark.parametrize("grain_px, blur", [
    (9, 0.8), (12, 0.8), (16, 1.0), (20, 1.0),
    pytest.param(12, 1.2, marks=pytest.mark.xfail(reason="a known limit: blur of a tenth of a grain shrinks a "
                                                  "marker's dark core below the half-grain core (-13 %)")),
])
def test_marker_share_of_the_grains_deep_in_the_bed(grain_px, blur):
    """Touching grains (a DEM's, real beads'): the marker share of the grain area within 10 %
    of the exact one, where gray <= 70 alone is off (gaps counted, dark rims given to the light)."""
    drum = GrainDrum(size=(720, 480), radius_px=220, grain_px=grain_px, fill_depth_px=40, blur_sigma_px=blur,
                     marker_fraction=0.1, radius_fraction=0.5)
    lattice = drum.lattice()
    region = _bed_region(drum, 2 * grain_px)
    got, exact = [], []
    for t in (0.0, 3.0, 7.0, 11.0):
        frame = drum.frame(t, np.random.default_rng(1), lattice)
        bed = frame[region]
        scale = gm.GrainScale(float(grain_px), "given", dark_gray=float(np.median(bed[bed <= 70])),
                              light_gray=float(np.median(bed[bed > 80])))
        marker, grain = scale.split(frame, frame <= 70)
        assert np.all(marker <= grain + 1e-6) and np.all(grain <= 1 + 1e-6) and np.all(marker >= 0)
        true_marker, true_grain = area_truth(drum, t, lattice)
        got.append(marker[region].sum() / grain[region].sum())
        exact.append(true_marker[region].sum() / true_grain[region].sum())
    assert np.mean(got) == pytest.approx(np.mean(exact), rel=0.1)


def test_gaps_are_neither_marker_nor_grain():
    """A light grain's lattice with dark gaps and no marker at all: nothing is marker, the gaps
    leave the grain area."""
    drum = GrainDrum(size=(360, 240), radius_px=110, grain_px=12, fill_depth_px=20, marker_fraction=0.0,
                     blur_sigma_px=0.6)
    frame = drum.frame(0.0, np.random.default_rng(0))
    region = _bed_region(drum, 24)
    assert np.count_nonzero((frame <= 70) & region) > 0.005 * region.sum()  # the gaps are dark
    scale = gm.GrainScale(12.0, dark_gray=22.0, light_gray=205.0)
    marker, grain = scale.split(frame, frame <= 70)
    assert marker[region].sum() == 0
    _, true_grain = area_truth(drum, 0.0)
    assert grain[region].sum() == pytest.approx(true_grain[region].sum(), rel=0.05)


def test_a_marker_among_light_grains_at_the_surface_is_kept_and_the_open_drum_is_not():
    drum = GrainDrum(size=(360, 240), radius_px=110, grain_px=12, fill_depth_px=20, marker_fraction=0.0,
                     blur_sigma_px=0.6)
    frame = drum.frame(0.0, np.random.default_rng(0)).copy()
    h, w = frame.shape
    cx0, cy0 = drum.centre
    nx0, ny0 = drum.surface_normal()
    # the surface line's row per column, 2 px above it (as BedSplit.first_bed_rows gives it)
    first = cy0 + (drum.fill_depth_px - (np.arange(w) - cx0) * nx0) / ny0 - 2
    scale = gm.GrainScale(12.0, dark_gray=22.0, light_gray=205.0)
    _, grain = scale.split(frame, frame <= 70, first)
    w_, h_ = drum.size
    yy_, xx_ = np.mgrid[0:h_, 0:w_]
    cx_, cy_ = drum.centre
    nx_, ny_ = drum.surface_normal()
    above = (xx_ - cx_) * nx_ + (yy_ - cy_) * ny_ - drum.fill_depth_px < -drum.grain_px  # above the bumps
    open_drum = above & (np.hypot(xx_ - cx_, yy_ - cy_) < drum.radius_px - 2)
    assert grain[open_drum].sum() == 0
    # paint one surface grain dark: it becomes marker, and stays in the grain area
    pts, _, _ = drum.grains_at(0.0)
    cx, cy = drum.centre
    nx, ny = drum.surface_normal()
    depth = (pts[:, 0] - cx) * nx + (pts[:, 1] - cy) * ny - drum.fill_depth_px
    top = np.flatnonzero((depth > 0) & (depth < 0.5 * drum.grain_px) & (np.abs(pts[:, 0] - cx) < 30))[0]
    x, y = pts[top]
    yy, xx = np.mgrid[0:h, 0:w]
    disc = np.hypot(xx - x, yy - y) < 0.45 * drum.grain_px
    frame[disc] = 30
    marker, grain = scale.split(frame, frame <= 70, first)
    assert marker[disc].sum() > 0.9 * disc.sum()
    assert np.all((grain - marker)[disc] < 0.05)  # never counted as light grain


def test_grain_scale_rejects_nonsense():
    with pytest.raises(ValueError, match="grain size"):
        gm.GrainScale(0.0)
    with pytest.raises(ValueError, match="light gray"):
        gm.GrainScale(9.0, dark_gray=100.0, light_gray=50.0)


@pytest.fixture(scope="module")
def rendered_video(tmp_path_factory):
    """4 s of a rendered DEM-like drum with a flowing layer, lossless, and its truth."""
    drum = GrainDrum(size=(480, 320), radius_px=140, grain_px=8, fill_depth_px=37, layer_px=30,
                     surface_speed_px_s=260, rpm=4.6, fps=30, seed=3)
    path = tmp_path_factory.mktemp("grain") / "drum.avi"
    write_video(path, drum.frames(120), fps=30, codec="FFV1")
    return drum, path


def _surface_band(drum: GrainDrum, thickness_px: float) -> str:
    cx, cy = drum.centre
    nx, ny = drum.surface_normal()
    bx, by = cx + drum.fill_depth_px * nx, cy + drum.fill_depth_px * ny
    tx, ty = ny, -nx
    half = 0.8 * math.sqrt(drum.radius_px ** 2 - drum.fill_depth_px ** 2)
    return f"{bx - half * tx:.2f},{by - half * ty:.2f},{bx + half * tx:.2f},{by + half * ty:.2f}"


def test_a_band_touching_the_surface_reads_the_marker_share_by_count(rendered_video, tmp_path):
    """The issue's case: a band from the surface down reads the grains' marker share (by count)
    within 10 %, where the dark gaps and notches once put it far off."""
    drum, path = rendered_video
    out = tmp_path / "on"
    band = ["--band", _surface_band(drum, 40), "--offset", "0", "--thickness", "40", "--span", "0.1,0.9"]
    assert cli.main(["analyze", str(path), *band, "--rpm", "4.6", "--half-window-s", "1", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    record = summary["markers"]["grain_mask"]
    assert record["applied"] and record["grain_px"] == pytest.approx(8, rel=0.1)
    table = pd.read_csv(out / "concentration.csv")
    window = json.loads((out / "window.json").read_text())
    poly = MplPath(np.asarray(window["polygon_px"]))
    lattice = drum.lattice()
    truth = []
    for f in table["frame"]:
        m, n = count_in_window(drum, f / drum.fps, lambda x, y: poly.contains_points(np.c_[x, y]), lattice)
        truth.append(m / n)
    assert table["concentration"].mean() == pytest.approx(np.mean(truth), rel=0.1)
    assert np.corrcoef(table["concentration"], truth)[0, 1] > 0.6  # 4 s, a few hundred grains
    # without it the same band reads something else, and says so
    off = tmp_path / "off"
    assert cli.main(["analyze", str(path), *band, "--rpm", "4.6", "--half-window-s", "1", "--no-grain-mask",
                     "--out", str(off)]) == 0
    off_summary = json.loads((off / "summary.json").read_text())
    assert "grain_mask" not in off_summary["markers"]
    assert pd.read_csv(off / "concentration.csv")["concentration"].mean() != pytest.approx(
        table["concentration"].mean(), rel=0.02)
