"""The per-frame bed mask (BedSplit) against its first implementation, kept here as the oracle.

:meth:`blendvision.markers.BedSplit.bed` was rewritten for speed (closed-form line fit,
integer comparison, only the window's part of the mask built); the masks must stay
identical, pixel for pixel, on real and synthetic frames.
"""

from __future__ import annotations

import math
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np
import pytest
import pandas as pd

from blendvision import markers as mk

ROOT = Path(__file__).resolve().parents[1]


def _exact_line(x: np.ndarray, y: np.ndarray) -> tuple[Fraction, Fraction]:
    n, xs, ys = len(x), [int(v) for v in x], [int(v) for v in y]
    sx, sy = sum(xs), sum(ys)
    slope = Fraction(n * sum(a * b for a, b in zip(xs, ys)) - sx * sy, n * sum(a * a for a in xs) - sx * sx)
    return slope, (sy - slope * sx) / n


def reference_bed(split: mk.BedSplit, gray: np.ndarray) -> np.ndarray:
    """BedSplit.bed as first written (numpy.polyfit line, float comparison, whole crop), with
    the two comparisons a residual can tie exactly (|r| <= 1.5; a boundary on a whole row at
    the fixed margin) decided in exact rational arithmetic where the float result is within
    1e-9 of the tie: the first implementation left those to the rounding of polyfit."""
    g = np.asarray(gray)
    h, w = g.shape
    smooth = cv2.GaussianBlur(g, (0, 0), 2.0)
    bedside = smooth > split.level if split.bed_is_bright else smooth <= split.level
    starts_empty = ~bedside[0]
    margin = max(1, w // 20)
    starts_empty[:margin] = False
    starts_empty[w - margin:] = False
    first_bed = np.where(bedside.any(axis=0), np.argmax(bedside, axis=0), h).astype(float)
    cols = np.flatnonzero(starts_empty & (first_bed < h))
    everything = np.ones((h, w), bool)
    if cols.size < mk.MIN_SURFACE_COLUMNS:
        return everything
    x, y = cols.astype(float), first_bed[cols]
    keep = np.ones(x.size, bool)
    coef = np.zeros(2)
    for _ in range(5):
        if keep.sum() < mk.MIN_SURFACE_COLUMNS:
            return everything
        coef = np.polyfit(x[keep], y[keep], 1)
        resid = y - np.polyval(coef, x)
        sigma = 1.4826 * float(np.median(np.abs(resid[keep] - np.median(resid[keep]))))
        limit = max(3 * sigma, 1.5)
        new_keep = np.abs(resid) <= limit
        if limit == 1.5:
            slope, intercept = _exact_line(x[keep], y[keep])
            for i in np.flatnonzero(np.abs(np.abs(resid) - 1.5) < 1e-9):
                new_keep[i] = abs(int(y[i]) - slope * int(x[i]) - intercept) <= Fraction(3, 2)
        if np.array_equal(new_keep, keep):
            break
        keep = new_keep
    resid = y[keep] - np.polyval(coef, x[keep])
    sigma = 1.4826 * float(np.median(np.abs(resid - np.median(resid))))
    boundary = np.polyval(coef, np.arange(w)) - 0.5 - max(mk.SURFACE_MARGIN_PX, 2 * sigma)
    bed = np.arange(h)[:, None] >= boundary[None, :]
    if 2 * sigma <= mk.SURFACE_MARGIN_PX:
        slope, intercept = _exact_line(x[keep], y[keep])
        for c in np.flatnonzero(np.abs(boundary - np.rint(boundary)) < 1e-9):
            exact = slope * int(c) + intercept - Fraction(1, 2) - Fraction(mk.SURFACE_MARGIN_PX)
            bed[:, c] = np.arange(h) >= math.ceil(exact)
    return bed


def synthetic_crop(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Empty drum above a tilted, wavy surface, bright bed with dark marker blobs, noise."""
    yy, xx = np.mgrid[0:h, 0:w]
    slope = rng.uniform(-1.2, 1.2)
    surface = rng.uniform(0.2, 0.8) * h + slope * (xx - w / 2) + rng.uniform(0, 3) * np.sin(xx / rng.uniform(3, 20))
    g = np.where(yy >= surface, rng.uniform(150, 230), rng.uniform(5, 60))
    for _ in range(rng.integers(0, 30)):  # markers, some at the surface
        cx, cy, r = rng.uniform(0, w), rng.uniform(0, h), rng.uniform(1.5, 6)
        g[(xx - cx) ** 2 + (yy - cy) ** 2 <= r * r] = rng.uniform(0, 40)
    g = g + rng.normal(0, rng.uniform(0, 25), g.shape)
    return np.clip(np.rint(g), 0, 255).astype(np.uint8)


def check(split: mk.BedSplit, gray: np.ndarray) -> None:
    expected = reference_bed(split, gray)
    assert np.array_equal(split.bed(gray), expected)
    h, w = gray.shape
    rx0, ry0 = 7, 3
    fast = mk.BedSplit(split.level, split.bed_is_bright, (rx0, ry0, rx0 + w, ry0 + h))
    window = (rx0 + w // 4, ry0 + h // 2, rx0 + 3 * w // 4, ry0 + h)
    x0, y0, x1, y1 = window
    assert np.array_equal(fast.window_bed(gray, window), expected[y0 - ry0:y1 - ry0, x0 - rx0:x1 - rx0])


def test_bed_mask_matches_the_reference_on_random_synthetic_crops():
    rng = np.random.default_rng(16)
    for _ in range(150):
        h, w = int(rng.integers(12, 160)), int(rng.integers(12, 200))
        g = synthetic_crop(rng, h, w)
        level = float(rng.choice([rng.uniform(60, 150), np.floor(rng.uniform(60, 150)), -3.0, 255.0, 300.0]))
        check(mk.BedSplit(level, True), g)
        check(mk.BedSplit(level, False), 255 - g)


def test_bed_mask_matches_the_reference_on_the_sample_video():
    cap = cv2.VideoCapture(str(ROOT / "sample_frames" / "drum.avi"), cv2.CAP_FFMPEG)
    n = 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        if n % 4 == 3:  # a quarter of the frames; frame 215 holds an exact tie |r| = 1.5 at 104.5
            g = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
            for level in (96.0, 104.5):
                check(mk.BedSplit(level, True), g[20:150, 40:250])
        n += 1
    cap.release()
    assert n == 900


@pytest.mark.parametrize("rpm", [10, 15, 30, 45])
def test_bed_mask_matches_the_reference_on_real_granudrum_frames(rpm):
    """Real back-lit frames: the powder is dark, the empty drum bright (bed_is_bright False)."""
    g = cv2.imread(str(ROOT / "tests" / "data" / f"granudrum_{rpm}rpm.png"), cv2.IMREAD_GRAYSCALE)
    for top, bottom, left, right in ((30, 380, 40, 370), (60, 300, 100, 300), (10, 406, 0, 406)):
        for level in (90.0, 128.0, 170.3):
            check(mk.BedSplit(level, False), g[top:bottom, left:right])


def test_median_helper_is_numpys_median():
    rng = np.random.default_rng(1)
    for n in range(1, 60):
        for values in (rng.normal(size=n), rng.integers(0, 3, n) / 7.0, np.full(n, 0.1)):
            assert mk._median(values) == float(np.median(values))


def clean_top_crop(rng: np.random.Generator, h: int, w: int, *, bed_is_bright: bool) -> np.ndarray:
    """A crop whose empty drum (rows above the surface) holds no pixel on the bed side, so the
    bed mask smooths only from a little above the surface (the band path)."""
    g = synthetic_crop(rng, h, w)
    yy = np.mgrid[0:h, 0:w][0]
    surface_row = int(rng.integers(h // 3, h - 4))
    empty = yy < surface_row
    g[empty] = np.minimum(g[empty], 90)  # empty drum at most 90, the bed split at 100-150
    return g if bed_is_bright else 255 - g


def test_bed_mask_smoothing_from_the_proven_empty_rows_is_the_whole_crops():
    """The band path (smoothing from the first raw bed-side row less the kernel's reach) is
    taken on clean crops and gives the reference mask; its smoothed rows are the whole
    crop's rows, pixel for pixel, for any start row."""
    rng = np.random.default_rng(61)
    taken = 0
    for _ in range(80):
        h, w = int(rng.integers(30, 200)), int(rng.integers(20, 220))
        bright = bool(rng.integers(0, 2))
        g = clean_top_crop(rng, h, w, bed_is_bright=bright)
        level = float(rng.uniform(100, 150))
        split = mk.BedSplit(level if bright else 255 - level, bright)
        top = mk._empty_rows_above(g, math.floor(split.level), bright)
        taken += top > 0
        check(split, g)
        whole = cv2.GaussianBlur(g, (0, 0), 2.0)
        for start in {0, top, int(rng.integers(0, h)), h - 1}:
            assert np.array_equal(mk._smooth_rows_from(g, start), whole[start:])
    assert taken > 60  # the band path, not only the whole crop, was checked


def test_opencv_gaussian_stays_within_the_range_of_the_pixels_it_reads():
    """The premise of the band path: an 8-bit Gaussian (sigma 2) of a row whose reach (8 rows
    either side) holds only values <= m (>= m) is <= m (>= m), extremes included."""
    rng = np.random.default_rng(62)
    reach = mk._BED_SMOOTH_REACH_PX
    for _ in range(200):
        h, w = int(rng.integers(2 * reach + 2, 80)), int(rng.integers(3, 90))
        m = int(rng.choice([0, 1, 254, 255, int(rng.integers(0, 256))]))
        g = rng.integers(0, 256, (h, w)).astype(np.uint8)
        split_row = int(rng.integers(reach + 1, h))
        low = g.copy()
        low[:split_row] = np.minimum(low[:split_row], m)  # rows above split_row: at most m
        high = g.copy()
        high[:split_row] = np.maximum(high[:split_row], m)
        rows = slice(0, split_row - reach)
        assert cv2.GaussianBlur(low, (0, 0), 2.0)[rows].max(initial=0) <= m
        assert cv2.GaussianBlur(high, (0, 0), 2.0)[rows].min(initial=255) >= m


# ------------------------------------------------------------------ the tracked window mask

def _surface_frames(rows, *, h=120, w=160, rng):
    """Read crops of a bright bed below a sloped, grainy surface at mean row ``rows[k]`` in frame
    k (dark empty drum above it, dark markers in the bed)."""
    frames = []
    yy, xx = np.mgrid[0:h, 0:w]
    for row in rows:
        line = row + 0.2 * (xx - w / 2) + rng.normal(0, 1.0, w)[None, :]
        g = np.where(yy >= line, 190, 25).astype(np.int16) + rng.integers(-12, 13, (h, w))
        markers = (rng.random((h // 4, w // 4)) < 0.06).repeat(4, 0).repeat(4, 1)
        g[(yy >= line) & markers] = 30
        frames.append(np.clip(g, 0, 255).astype(np.uint8))
    return frames


@pytest.mark.parametrize("window_top", [40, 70, 95])  # far below, near, and crossing the surface
def test_the_tracked_window_mask_is_the_per_frame_mask_to_the_pixel(window_top, monkeypatch):
    """Evaluated in full only every few frames while the surface stays clear of the window, the
    series is the one of a full evaluation in every frame: on a rolling surface, one that sinks
    towards the window between two refreshes, and one that jumps past it."""
    from blendvision.concentration import concentration_series
    from blendvision.video import Frame
    from blendvision.window import AnalysisWindow

    rng = np.random.default_rng(71)
    rows = np.r_[np.full(20, 20.0) + rng.normal(0, 0.7, 20),  # rolling: jitter only
                 np.linspace(20, 60, 13),                      # sinking, 3 px per frame
                 np.full(10, 85.0), np.full(10, 20.0)]         # a jump past the window and back
    crops = _surface_frames(rows, rng=rng)
    split = mk.BedSplit(100.0, True, (0, 0, 160, 120))
    window = AnalysisWindow(((20, window_top), (140, window_top), (140, window_top + 20), (20, window_top + 20)),
                            (160, 120))
    frames = [Frame(k, k / 30.0, g, (0, 0)) for k, g in enumerate(crops)]
    tracked = concentration_series(iter(frames), window, bed_split=split)
    monkeypatch.setattr(mk, "BED_REFRESH_FRAMES", 1)
    every = concentration_series(iter(frames), window, bed_split=split)
    pd.testing.assert_frame_equal(tracked, every)
    assert every.attrs["bed_mask_evaluated"] == len(frames)
    if window_top == 40:  # clear of the rolling surface: most frames are not evaluated
        assert tracked.attrs["bed_mask_evaluated"] < 0.6 * len(frames)
    assert (every["window_px"] < window.area_px).any() or window_top == 40
