"""Sanity checks that turn silent nonsense into warnings (one line each).

Pure functions returning lists of one-line strings; the commands print them on stderr
and record them in ``summary.json`` ``warnings``. Each check names what it measured
and the limit it used.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import numpy.typing as npt

from blendvision.surface import DrumCircle, SurfaceLine

#: A fitted surface disagrees with the bed mask when more than this fraction of the
#: drum interior lies on the wrong side of it (bed above the line or empty below).
MAX_SURFACE_DISAGREEMENT = 0.15
#: Rotation centre from the flow farther than this (drum radii) from the rim centre.
MAX_CENTRE_OFFSET_RADII = 0.1
#: Mixed levels this close to 0 or 1 mean the window sees (almost) only one class.
EXTREME_CONCENTRATION = 0.02
#: Largest plausible displacement between consecutive frames, drum radii per frame pair
#: (a drum at 60 rpm filmed at 25 fps turns 0.25 rad = 0.25 R per frame at the rim).
MAX_STEP_RADII = 0.25


def surface_warnings(line: SurfaceLine, drum: DrumCircle, bed: npt.NDArray[np.bool_] | None,
                     inner: npt.NDArray[np.bool_] | None = None, *, label: str = "frame") -> list[str]:
    """The fitted surface outside the rim, or on the wrong side of the bed.

    ``bed`` is the bed mask of the same frame (:func:`blendvision.surface.bed_mask`),
    ``inner`` the drum interior it was taken from (default: the rim's disc).
    """
    out: list[str] = []
    try:
        line.endpoints(drum)
    except ValueError:
        out.append(f"{label}: the fitted free surface does not cross the drum rim (it lies outside the drum)")
        return out
    if bed is None:
        return out
    h, w = bed.shape
    yy, xx = np.mgrid[0:h, 0:w]
    inside = drum.mask((w, h)) if inner is None else inner
    below = line.depth_px(xx, yy) > 0
    wrong = inside & (below != bed)
    fraction = float(wrong.sum()) / max(int(inside.sum()), 1)
    if fraction > MAX_SURFACE_DISAGREEMENT:
        out.append(f"{label}: the fitted free surface disagrees with the bed mask on {100 * fraction:.0f} % of "
                   f"the drum interior (limit {100 * MAX_SURFACE_DISAGREEMENT:.0f} %): it may lie in the "
                   "empty drum; check the surface and give the window by hand")
    empty_below = inside & below & ~bed
    if empty_below.sum() > 0.5 * max(int((inside & below).sum()), 1):
        out.append(f"{label}: most of the drum below the fitted free surface is not bed: the surface lies "
                   "inside the empty drum")
    return out


def rotation_centre_warnings(centre_x_px: float, centre_y_px: float, drum: DrumCircle) -> list[str]:
    """The rotation centre fitted to the flow far from the rim centre."""
    if not (math.isfinite(centre_x_px) and math.isfinite(centre_y_px)):
        return ["the rotation centre of the flow is undefined (no rotation seen)"]
    offset = math.hypot(centre_x_px - drum.centre_x_px, centre_y_px - drum.centre_y_px) / drum.radius_px
    if offset > MAX_CENTRE_OFFSET_RADII:
        return [f"the rotation centre of the flow lies {offset:.2f} drum radii from the rim centre "
                f"(limit {MAX_CENTRE_OFFSET_RADII}): wrong rim, frames not consecutive, or no rigid rotation"]
    return []


def consecutive_warnings(indices: npt.ArrayLike, step_px: npt.ArrayLike | None, drum: DrumCircle) -> list[str]:
    """Frames that are not consecutive (stills, dropped frames) used for optical flow.

    ``indices`` are the source frame numbers of the frames used; ``step_px`` the
    median displacement of each frame pair (px). A median displacement above
    :data:`MAX_STEP_RADII` drum radii is not a flow between consecutive frames.
    """
    out: list[str] = []
    idx = np.asarray(indices, dtype=np.int64)
    gaps = np.diff(idx)
    if gaps.size and (gaps > 1).any():
        out.append(f"{int((gaps > 1).sum())} of {gaps.size} frame pairs are not consecutive "
                   f"(up to {int(gaps.max())} frames apart): optical flow assumes small steps")
    if step_px is not None:
        steps = np.asarray(step_px, dtype=float)
        big = steps > MAX_STEP_RADII * drum.radius_px
        if big.any():
            out.append(f"{int(big.sum())} of {steps.size} frame pairs move by more than {MAX_STEP_RADII} drum "
                       f"radii (median {float(np.median(steps)):.0f} px): these are not consecutive video frames "
                       "(stills?); the speed and flowing layer are not measurable from them")
    return out


#: A cycle shorter than this share of a revolution is not a circulation of the bed: a grain goes
#: round with the rigid bed from the layer's foot back to its head, and the measured cycles of
#: drums a third full are about half a revolution (the sample 0.54, the dissertation's 4.6 rpm
#: runs about 0.5, a DEM drum 0.47); a cohesive drum's avalanches (every 1.1 s at 4.5 rpm, 0.08
#: revolution) or counting noise give such short periods.
MIN_CYCLE_REVOLUTIONS = 0.2


def cycle_time_warnings(cycle_time_s: float | None, rpm: float | None) -> list[str]:
    """A warning when the dominant period is far below the drum's revolution time (rpm known)."""
    if cycle_time_s is None or rpm is None or not (math.isfinite(cycle_time_s) and rpm > 0):
        return []
    revolutions = cycle_time_s * rpm / 60.0
    if revolutions < MIN_CYCLE_REVOLUTIONS:
        return [f"the cycle time {cycle_time_s:.2f} s is {revolutions:.2f} revolutions at {rpm:g} rpm, far below "
                f"the half revolution a bed one third full takes to circulate: the period is more likely "
                f"the surface's avalanches or noise than the circulation; check the window and the video"]
    return []


def concentration_warnings(mixed_level: float) -> list[str]:
    if not math.isfinite(mixed_level):
        return []
    if mixed_level < EXTREME_CONCENTRATION or mixed_level > 1 - EXTREME_CONCENTRATION:
        return [f"the window's mixed concentration is {mixed_level:.3f}, near {0 if mixed_level < 0.5 else 1}: "
                "the window sees almost only one class (placed in the empty drum or outside the bed, "
                "or a wrong threshold)"]
    return []


def marker_grain_area_px(markers: npt.NDArray[np.bool_]) -> float | None:
    """Median area (px) of the marker blobs of a frame (a grain-size estimate); None if none."""
    m = np.asarray(markers, dtype=np.uint8)
    count, _, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA]
    areas = areas[areas >= 2]  # single pixels are noise
    return float(np.median(areas)) if areas.size else None


def grain_count_warnings(window_px: float, grain_area_px: float | None, mixed_level: float,
                         variance_threshold: float) -> list[str]:
    """A window too small (in grains) for the blend criterion ever to be met.

    A perfectly random mixture of ``N`` grains in the window has a sampling variance
    of the concentration of ``p(1-p)/N`` (binomial). The running variance cannot fall
    below that, so when it exceeds the criterion's threshold the blend time is never
    reached, whatever the mixing.
    """
    if grain_area_px is None or not grain_area_px > 0 or not 0 < mixed_level < 1:
        return []
    grains = window_px / grain_area_px
    floor = mixed_level * (1 - mixed_level) / grains
    if floor > variance_threshold:
        return [f"the window holds about {grains:.0f} grains (grain ~{grain_area_px:.0f} px): a random mixture "
                f"still has a variance of {floor:.2g} > the blend threshold {variance_threshold:.2g}; the "
                "criterion can never be met: use a larger window"]
    return []
