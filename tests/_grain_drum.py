"""A drum rendered at grain scale, like a camcorder sees a DEM drum through its end wall.

Unlike :mod:`blendvision.synthetic` (smooth bed, exact pixel truth), every grain here is a
shaded disc; between the discs the dark end wall shows through (the interstices), the markers
are dark discs, the surface is bumpy at the grain scale, and the frame has blur and sensor
noise. The bed turns rigidly about the drum axis under a fixed free surface (grains that pass
the surface leave the picture and come back at the bottom), which is all the tests of the
garbage test and the bed mask need: realistic texture and motion, and an exact count of the
marker grains whose centres lie in a window (the truth by count, as a DEM gives it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from blendvision.markers import from_linear, to_linear


@dataclass(frozen=True)
class GrainDrum:
    size: tuple[int, int] = (360, 240)   # frame width, height (px)
    radius_px: float = 105.0
    grain_px: float = 7.0                # grain diameter
    marker_fraction: float = 0.05
    surface_deg: float = 30.0            # free surface, rising to the left (counter-clockwise drum)
    fill_depth_px: float = 28.0          # the surface's distance below the axis (0.265 R: one third full)
    layer_px: float = 0.0                # flowing layer depth (0: a rigid bed)
    surface_speed_px_s: float = 0.0      # the layer's surface speed, downhill, falling linearly to 0 at its base
    rim_gray: float = 120.0              # the drum's rim, a ring just outside the radius
    rim_px: float = 4.0
    rpm: float = 4.6
    fps: float = 30.0
    wall_gray: float = 22.0
    grain_gray: float = 205.0
    marker_gray: float = 30.0
    blur_sigma_px: float = 0.8
    noise_gray: float = 3.0
    radius_fraction: float = 0.47        # disc radius over the lattice spacing (0.5: touching)
    seed: int = 0

    @property
    def centre(self) -> tuple[float, float]:
        return self.size[0] / 2.0, self.size[1] / 2.0

    def surface_normal(self) -> tuple[float, float]:
        """Unit normal of the surface pointing into the bed (image coordinates, y down)."""
        a = math.radians(self.surface_deg)
        return math.sin(a), math.cos(a)

    def lattice(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Grain centres relative to the axis (px, image axes) over the whole disc, their
        markers and their gray-level factors (a random dense packing: a jittered hex lattice)."""
        rng = np.random.default_rng(self.seed)
        d = self.grain_px
        r = self.radius_px - d / 2
        pts = []
        row = 0
        y = -r
        while y <= r:
            x = -r + (d / 2 if row % 2 else 0.0)
            while x <= r:
                pts.append((x, y))
                x += d
            y += d * math.sqrt(3) / 2
            row += 1
        p = np.asarray(pts) + rng.normal(0, 0.06 * d, (len(pts), 2))
        p = p[np.hypot(p[:, 0], p[:, 1]) <= r]
        marker = rng.random(len(p)) < self.marker_fraction
        shade = rng.uniform(0.9, 1.1, len(p))
        return p, marker, shade

    def grains_at(self, time_s: float, lattice=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Centres (image px), markers and shades of the grains in the bed at ``time_s``.

        Below the flowing layer the bed turns rigidly; in the layer each grain slides downhill
        along the surface at a speed falling linearly with depth, wrapping round the chord (a
        shear flow for texture and motion, not a mass balance)."""
        p, marker, shade = self.lattice() if lattice is None else lattice
        nx, ny = self.surface_normal()
        if self.layer_px > 0:
            lay, lay_marker, lay_shade = self._layer_at(time_s)
        w = 2 * math.pi * self.rpm / 60.0 * time_s
        c, s = math.cos(w), math.sin(w)
        # counter-clockwise on screen (y down): x' = x cos + y sin, y' = -x sin + y cos
        q = np.column_stack([p[:, 0] * c + p[:, 1] * s, -p[:, 0] * s + p[:, 1] * c])
        depth = q[:, 0] * nx + q[:, 1] * ny - self.fill_depth_px  # > 0 below the surface
        cx, cy = self.centre
        if self.layer_px > 0:
            keep = depth >= self.layer_px
            return (np.concatenate([q[keep], lay]) + (cx, cy), np.concatenate([marker[keep], lay_marker]),
                    np.concatenate([shade[keep], lay_shade]))
        w = 2 * math.pi * self.rpm / 60.0 * time_s
        c, s = math.cos(w), math.sin(w)
        # counter-clockwise on screen (y down): x' = x cos + y sin, y' = -x sin + y cos
        q = np.column_stack([p[:, 0] * c + p[:, 1] * s, -p[:, 0] * s + p[:, 1] * c])
        keep = depth > -0.3 * self.grain_px  # grains a little above the mean line: a bumpy surface
        return q[keep] + (cx, cy), marker[keep], shade[keep]

    def _layer_at(self, time_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The flowing layer's grains (relative to the axis): rows parallel to the surface, each
        sliding downhill at its own speed and wrapping round the chord."""
        rng = np.random.default_rng(self.seed + 7)
        d = self.grain_px
        nx, ny = self.surface_normal()
        tx, ty = ny, -nx
        if ty < 0:
            tx, ty = -tx, -ty  # downhill is down the screen
        half = math.sqrt(max(self.radius_px ** 2 - self.fill_depth_px ** 2, 1.0))
        pts, speeds = [], []
        depth, row = -0.3 * d + d / 2, 0
        while depth < self.layer_px:
            along = np.arange(-half, half, d) + (d / 2 if row % 2 else 0.0)
            pts += [(a, depth) for a in along]
            speeds += [self.surface_speed_px_s * max(1.0 - depth / self.layer_px, 0.0)] * len(along)
            depth += d * math.sqrt(3) / 2
            row += 1
        p = np.asarray(pts) + rng.normal(0, 0.04 * d, (len(pts), 2))
        marker = rng.random(len(p)) < self.marker_fraction
        shade = rng.uniform(0.9, 1.1, len(p))
        a = (p[:, 0] + np.asarray(speeds) * time_s + half) % (2 * half) - half
        n = self.fill_depth_px + p[:, 1]
        xy = np.column_stack([n * nx + a * tx, n * ny + a * ty])
        keep = np.hypot(xy[:, 0], xy[:, 1]) <= self.radius_px - d / 2
        return xy[keep], marker[keep], shade[keep]

    def frame(self, time_s: float, rng: np.random.Generator, lattice=None, ss: int = 2) -> np.ndarray:
        """One uint8 gray frame (supersampled ``ss`` x, blurred, noisy). Drawn, averaged and
        blurred in linear light, then encoded with the sRGB curve, as a camera does (the gray
        levels of the fields are the encoded ones)."""
        w, h = self.size
        lin = lambda v: float(to_linear(v))  # noqa: E731
        img = np.full((h * ss, w * ss), lin(0.5 * self.wall_gray), np.float32)  # outside the drum
        cx, cy = self.centre
        centre16 = (int(round(cx * ss * 16)), int(round(cy * ss * 16)))
        cv2.circle(img, centre16, int(round((self.radius_px + self.rim_px) * ss * 16)), lin(self.rim_gray), -1,
                   cv2.LINE_AA, 4)
        cv2.circle(img, centre16, int(round(self.radius_px * ss * 16)), lin(self.wall_gray), -1, cv2.LINE_AA, 4)
        pts, marker, shade = self.grains_at(time_s, lattice)
        rad = self.radius_fraction * self.grain_px * ss
        for (x, y), m, f in zip(pts, marker, shade):
            g = min((self.marker_gray if m else self.grain_gray) * f, 255.0)
            cv2.circle(img, (int(round(x * ss * 16)), int(round(y * ss * 16))), int(round(rad * 16)),
                       lin(g), -1, cv2.LINE_AA, 4)
        img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
        if self.blur_sigma_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), self.blur_sigma_px)
        img = from_linear(np.clip(img, 0.0, 1.0)).astype(np.float32)
        img += rng.normal(0, self.noise_gray, img.shape).astype(np.float32)
        return np.clip(np.rint(img), 0, 255).astype(np.uint8)

    def frames(self, n: int) -> list[np.ndarray]:
        rng = np.random.default_rng(self.seed + 1)
        lat = self.lattice()
        return [self.frame(k / self.fps, rng, lat) for k in range(n)]


def count_in_window(drum: GrainDrum, time_s: float, inside, lattice=None) -> tuple[int, int]:
    """(marker grains, grains) whose centres ``inside(x_px, y_px)`` (vectorised) accepts: the truth
    by count, as a DEM's post-processing gives it."""
    pts, marker, _ = drum.grains_at(time_s, lattice)
    ok = np.asarray(inside(pts[:, 0], pts[:, 1]), bool)
    return int(np.count_nonzero(marker & ok)), int(np.count_nonzero(ok))


def area_truth(drum: GrainDrum, time_s: float, lattice=None, ss: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel, the areas (0..1) of marker grain and of any grain in it (exact up to ``ss`` x
    supersampling): what a perfect pixel method would count."""
    w, h = drum.size
    mk_img = np.zeros((h * ss, w * ss), np.float32)
    all_img = np.zeros((h * ss, w * ss), np.float32)
    pts, marker, _ = drum.grains_at(time_s, lattice)
    rad = int(round(drum.radius_fraction * drum.grain_px * ss * 16))
    for (x, y), m in zip(pts, marker):
        c = (int(round(x * ss * 16)), int(round(y * ss * 16)))
        cv2.circle(all_img, c, rad, 1.0, -1, cv2.LINE_8, 4)
        if m:
            cv2.circle(mk_img, c, rad, 1.0, -1, cv2.LINE_8, 4)
    down = lambda a: cv2.resize(a, (w, h), interpolation=cv2.INTER_AREA)  # noqa: E731
    return down(mk_img), down(all_img)
