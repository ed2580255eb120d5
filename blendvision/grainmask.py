"""The bed mask at grain scale: which window pixels are grain, which are wall seen between grains.

Filmed through a transparent end wall, a bed of light grains with a dark wall behind shows the
wall in the interstices between the grains and in the notches of the bumpy free surface. Those
pixels are as dark as a marker grain, so ``gray <= 70`` counts them as markers, and a window
touching the surface reads far too many (+76 % on a rendered DEM drum of 5 % markers). The
quantity a DEM, a model or a person means is the marker share of the *grains*. This module
decides, per frame, which dark pixels are grain:

1. **grain size** (:func:`grain_size_px`): the first peak of the radially averaged
   autocorrelation of the light grains' texture (markers masked out) below the surface. In a
   packing of grains of diameter d, neighbours' centres sit at d (the first peak of the pair
   correlation function of a packed bed, hexagonal or random), so the texture repeats at d.
   Checked on rendered beds of 5-20 px grains with blur: within 3 % (tests/test_grainmask.py).
2. **interstices present?** (:func:`interstice_share`): the dark pixels of the bed that no disc of
   half a grain fits in (an opening, as in :func:`blendvision.markers.reject_gaps`). A gap between
   touching discs admits a disc of at most 0.155 d; a marker grain admits one of d. Where blur
   lifts the gaps above the threshold there are none, and nothing is changed.
3. **per frame** (:meth:`GrainScale.split`): dark pixels that are not in a half-grain disc of dark
   pixels are *gaps*, neither marker nor bed (they leave both the count and the window's area);
   above the level half a grain below the frame's fitted surface, only the grains' envelope (a
   morphological closing of the light grains with a disc of 1.5 d, which fills the place of a
   single marker grain among light ones but not the open drum above the surface) is bed.

The two shares are decided once, from the first frame's whole bed (where all the markers are,
whatever their place), and recorded in ``summary.json`` (``markers.grain_mask``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

#: A dark region is a marker grain only if a disc of this fraction of a grain fits inside it
#: (the same rule as :data:`blendvision.markers.GAP_CORE_FRACTION`: gaps admit 0.155 d at most).
CORE_FRACTION = 0.5
#: A marker grain's rim: the light-side pixels this many grain diameters around its dark core hold
#: part of it (blur and the pixel grid spread its edge; the light neighbours' own pixels there
#: have a light share near 1 and add almost nothing).
RIM_FRACTION = 0.15
#: The grains' envelope: closing of the light grains with a disc of this many grain diameters
#: (fills a one-grain hole open to the surface: a marker among light grains; 1.5 d leaves the
#: envelope at most 0.1 d below the tops of touching surface grains).
ENVELOPE_FRACTION = 1.5
#: Below the frame's surface line by this many grain diameters every pixel is in the bed (a
#: cluster of markers there is grain, not open drum).
DEEP_FRACTION = 0.5
#: The grain-scale mask is applied when the bed's thin dark pixels are at least this share of the
#: bed's area (below: the gaps are not dark enough to be counted, as in a blurred or bright-walled
#: view, and the dissertation's plain rule stands) ...
MIN_INTERSTICE_SHARE = 0.003
#: ... and when the opening keeps at least this share of the bed's dark pixels (a grain size far
#: too large would take the markers for gaps: then the estimate is not trusted).
MIN_KEPT_DARK_SHARE = 0.3
#: See :func:`grain_size_px`.
SHELL_KEPT_RATIO = 0.6
#: Grain sizes the estimator looks for (pixels); below 4 px a grain has no texture to read.
MIN_GRAIN_PX = 4.0
MAX_LAG_PX = 80


def _disc(diameter_px: float) -> npt.NDArray[np.uint8]:
    k = max(1, int(round(diameter_px)))
    k += 1 - k % 2  # odd: centred
    return np.asarray(cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)), dtype=np.uint8)


def estimate_grain_px(gray: npt.ArrayLike, region: npt.ArrayLike, *, threshold: int) -> float | None:
    """The grain diameter (px) from the texture of the light grains in ``region``, or None.

    The gray levels are clipped at ``threshold`` from below and the dark pixels left out (so
    the markers' and gaps' contrast does not dominate); the autocorrelation over the region
    (normalised by the region's own, so its shape does not count) is averaged over rings, and
    its first maximum after the first minimum, refined by a parabola, is the grain diameter.
    None when there is no such maximum within :data:`MAX_LAG_PX` or too few pixels.
    """
    g = np.asarray(gray)
    m = np.asarray(region, dtype=bool) & (g > threshold)
    if g.shape != m.shape or g.ndim != 2:
        raise ValueError(f"gray {g.shape} and region {m.shape} must be 2-D of one shape")
    ys, xs = np.nonzero(m)
    if ys.size < 400:
        return None
    sl = (slice(ys.min(), ys.max() + 1), slice(xs.min(), xs.max() + 1))
    f, w = g[sl].astype(float), m[sl].astype(float)
    f = (f - f[m[sl]].mean()) * w
    shape = (2 * f.shape[0], 2 * f.shape[1])
    ac = np.fft.irfft2(np.abs(np.fft.rfft2(f, shape)) ** 2, shape)
    norm = np.fft.irfft2(np.abs(np.fft.rfft2(w, shape)) ** 2, shape)
    valid = norm > 0.05 * norm[0, 0]
    ac = np.where(valid, ac / np.where(valid, norm, 1.0), 0.0)
    ok = np.fft.fftshift(valid)
    ac = np.fft.fftshift(ac)
    cy, cx = f.shape
    yy, xx = np.indices(shape)
    r = np.rint(np.hypot(yy - cy, xx - cx)).astype(int)
    sel = (r <= MAX_LAG_PX) & ok
    counts = np.bincount(r[sel], minlength=MAX_LAG_PX + 1)
    prof = np.bincount(r[sel], ac[sel], minlength=MAX_LAG_PX + 1) / np.maximum(counts, 1)
    if prof[0] <= 0:
        return None
    prof = prof / prof[0]
    i = 1
    while i < len(prof) - 1 and not (prof[i] < prof[i - 1] and prof[i] <= prof[i + 1]):
        i += 1
    j = i + 1
    while j < len(prof) - 1 and not (prof[j] >= prof[j - 1] and prof[j] > prof[j + 1]):
        j += 1
    if j >= len(prof) - 1:
        return None
    a, b, c = prof[j - 1], prof[j], prof[j + 1]
    curv = a - 2 * b + c
    d = j + (0.5 * (a - c) / curv if curv != 0 else 0.0)
    return float(d) if d >= MIN_GRAIN_PX else None


def grain_size_px(gray: npt.ArrayLike, region: npt.ArrayLike, *, threshold: int) -> float | None:
    """:func:`estimate_grain_px`, checked against the markers themselves.

    Where blur or touching grains wash out the first shell of the texture's correlation, its
    first maximum is the next shell of a packing (sqrt(3) d in a hexagonal one, 1.7-2 d in
    random ones), and a core of half that size no longer fits in a marker grain. So the
    estimate ``d`` is divided by sqrt(3) (at most twice) while the opening at ``d`` keeps less
    than :data:`SHELL_KEPT_RATIO` of the dark area the opening at ``d / sqrt(3)`` keeps (at the
    right size both keep the same marker grains, the gaps being far thinner than either core).
    """
    d = estimate_grain_px(gray, region, threshold=threshold)
    if d is None:
        return None
    dark = np.asarray(gray) <= threshold
    reg = np.asarray(region, dtype=bool)
    for _ in range(2):
        smaller = d / math.sqrt(3.0)
        if smaller < MIN_GRAIN_PX:
            break
        kept = np.count_nonzero(_open(dark, d) & reg)
        kept_smaller = np.count_nonzero(_open(dark, smaller) & reg)
        if kept_smaller == 0 or kept >= SHELL_KEPT_RATIO * kept_smaller:
            break
        d = smaller
    return d


def interstice_share(dark: npt.ArrayLike, region: npt.ArrayLike, grain_px: float) -> tuple[float, float]:
    """(thin dark pixels, dark pixels) of ``region`` as shares of its area: the thin ones are
    those no disc of :data:`CORE_FRACTION` grains inside the dark pixels covers (the gaps)."""
    k = np.asarray(dark, dtype=bool)
    reg = np.asarray(region, dtype=bool)
    area = int(np.count_nonzero(reg))
    if area == 0:
        return 0.0, 0.0
    cores = _open(k, grain_px)
    thin = k & ~cores & reg
    return float(np.count_nonzero(thin)) / area, float(np.count_nonzero(k & reg)) / area


def _open(dark: npt.NDArray[np.bool_], grain_px: float) -> npt.NDArray[np.bool_]:
    """Opening of ``dark`` with a disc of :data:`CORE_FRACTION` grains, at any (non-integer)
    size: the pixels within r of a pixel whose nearest non-dark pixel is farther than r, with
    r half the core (two Euclidean distance transforms; a kernel of whole pixels would round a
    4 px core of an 8 px grain to 5 px, 62 % of the grain)."""
    r = 0.5 * CORE_FRACTION * grain_px
    inside = cv2.distanceTransform(dark.view(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE) > r
    if not inside.any():
        return np.zeros_like(dark)
    return cv2.distanceTransform((~inside).view(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE) <= r


@dataclass(frozen=True)
class GrainScale:
    """The per-frame grain-scale split of a frame (see the module's text).

    ``grain_px``: the grain diameter in pixels; ``source``: "estimated" (from the first frame)
    or "given" (``--grain-px``). ``dark_gray`` and ``light_gray``: the gray levels of the dark
    (marker, wall) and light grains' pixels (medians in the first frame's bed). A pixel at a
    grain's edge holds part of each: with the camera's transfer curve undone (``encoding``),
    its light share is ``(L(g) - L(dark)) / (L(light) - L(dark))``, clipped to 0..1, and only
    that share of it is light grain (the rest is marker where it borders a marker, else gap).
    Without the split a dark grain's rim, gray between 70 and the light level, counts as light.
    """

    grain_px: float
    source: str = "estimated"
    dark_gray: float = 0.0
    light_gray: float = 255.0
    encoding: str = "srgb"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.grain_px) and self.grain_px > 0):
            raise ValueError(f"grain size must be a positive number of pixels, got {self.grain_px}")
        if not self.light_gray > self.dark_gray:
            raise ValueError(f"light gray {self.light_gray} must exceed dark gray {self.dark_gray}")

    @property
    def pad_px(self) -> int:
        """Context a crop needs around the pixels it decides (the envelope's reach)."""
        return int(math.ceil(ENVELOPE_FRACTION * self.grain_px)) + 1

    def light_share(self, gray: npt.ArrayLike) -> npt.NDArray[np.float32]:
        """Per pixel, the share of light grain in it (linear light unmixing, 0..1)."""
        table = self._table
        return table[np.asarray(gray, dtype=np.uint8)]

    @functools.cached_property
    def _table(self) -> npt.NDArray[np.float32]:
        from blendvision.markers import to_linear

        lin = to_linear(np.arange(256, dtype=float), self.encoding)
        lo, hi = np.interp([self.dark_gray, self.light_gray], np.arange(256), lin)
        return np.clip((lin - lo) / (hi - lo), 0.0, 1.0).astype(np.float32)

    def split(self, gray: npt.ArrayLike, dark: npt.ArrayLike, first_bed_row: npt.ArrayLike | None = None
              ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
        """``(marker, grain)`` areas per pixel of a crop (float, 0..1 each; marker <= grain).

        ``dark``: the crop's dark pixels (bool, gray <= threshold). Marker grains are the dark
        pixels inside a half-grain disc of dark pixels, with their rim (the next ring of light
        pixels); in them the dark share of each pixel is marker. The light share of every
        pixel is light grain. Gaps and open drum hold neither. ``first_bed_row`` (per column
        of the crop: the first row below the frame's surface line; None: no surface in the
        crop): above ``first_bed_row + 0.5 d`` only the envelope of the light grains is grain.
        """
        g = np.asarray(gray, dtype=np.uint8)
        k = np.ascontiguousarray(np.asarray(dark, dtype=bool))
        cores = _open(k, self.grain_px)
        reach = int(math.ceil(RIM_FRACTION * self.grain_px))
        rim = (cv2.dilate(cores.view(np.uint8), _disc(2 * reach + 1)) > 0) & ~k
        light = self.light_share(g)
        marker = np.where(cores | rim, 1.0 - light, 0.0).astype(np.float32)
        grain = marker + light
        if first_bed_row is not None:
            first = np.asarray(first_bed_row, dtype=float)
            rows = np.arange(k.shape[0])[:, None]
            deep = rows >= (first + DEEP_FRACTION * self.grain_px)[None, :]
            if not deep.all():
                envelope = cv2.morphologyEx((~k).view(np.uint8), cv2.MORPH_CLOSE,
                                            _disc(ENVELOPE_FRACTION * self.grain_px))
                keep = (envelope > 0) | deep
                marker, grain = marker * keep, grain * keep
        return marker, grain

    def to_json(self) -> dict:
        return {"grain_px": round(self.grain_px, 3), "source": self.source, "core_fraction": CORE_FRACTION,
                "envelope_fraction": ENVELOPE_FRACTION, "deep_fraction": DEEP_FRACTION,
                "dark_gray": round(self.dark_gray, 2), "light_gray": round(self.light_gray, 2),
                "encoding": self.encoding}
