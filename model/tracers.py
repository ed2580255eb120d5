"""Initial tracer placements (chapter 2, "Placement of Tracers"; chapter 4).

Three placements, each returning a DataFrame with :data:`TRACER_COLUMNS`
(``tracer`` id, drum coordinates ``x_m``, ``y_m``, and ``weight``, the area in
m^2 of bed cross-section the tracer represents):

* :func:`corner_rectangle`: random tracers in the "upper right hand corner" of
  the bed, a rectangle from the middle of the free surface to its lower end
  whose part inside the bed is 5 % of the bed area (figure 2-22, the
  experiments' marker);
* :func:`from_table`: tracers from a table of positions (e.g. a density grid
  mapped from a video frame, figure 4-5), validated to lie inside the bed;
* :func:`vertical_strip`: one tracer per ring of equal area between the
  interface and the wall (eqs 2-83, 2-84), on a radial strip just downstream of
  the finish line (figure 4-7), so every tracer's first crossing is one cycle.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np
import numpy.typing as npt
import pandas as pd
import scipy.optimize

from blendvision import defaults, validation
from model.bed import BedGeometry, Direction, drum_to_surface, surface_to_drum
from model.rtd import finish_line

FloatArray = npt.NDArray[np.float64]

#: Columns of every tracer table: id, drum x (m), drum y (m), represented area (m^2).
TRACER_COLUMNS = ("tracer", "x_m", "y_m", "weight")
#: The experiments' marker: 5 % of the mixture (chapter 3).
DEFAULT_AREA_FRACTION = defaults.MARKER_FRACTION
#: Distance a tracer may sit outside the bed and still count as inside (rounding), m.
INSIDE_TOLERANCE_M = 1e-9


def _frame(x_m: FloatArray, y_m: FloatArray, weight: FloatArray) -> pd.DataFrame:
    return pd.DataFrame(
        {"tracer": np.arange(x_m.size, dtype=np.int64), "x_m": x_m, "y_m": y_m, "weight": weight},
        columns=list(TRACER_COLUMNS),
    )


def _check_count(n_tracers: int) -> int:
    if int(n_tracers) != n_tracers or n_tracers < 0:
        raise ValueError(f"n_tracers must be a non-negative whole number, got {n_tracers!r}")
    return int(n_tracers)


def _segment_area(u0: float, u1: float, radius_m: float) -> float:
    """Integral of sqrt(r^2 - u^2) du from u0 to u1 (the area under a circle arc)."""

    def prim(u: float) -> float:
        return 0.5 * (u * math.sqrt(max(radius_m**2 - u * u, 0.0)) + radius_m**2 * math.asin(u / radius_m))

    return prim(u1) - prim(u0)


def corner_depth_m(geometry: BedGeometry, *, area_fraction: float = DEFAULT_AREA_FRACTION) -> float:
    """Depth d (m) of the corner rectangle whose part inside the bed is ``area_fraction`` of it.

    In the surface frame the rectangle is ``-an <= x_s <= 0, 0 <= y_s <= d`` (its mirror image
    about the middle, where :func:`corner_rectangle` puts it, has the same area inside the bed);
    the drum axis is at ``(-an, -h1)``, so the bed below the surface reaches
    ``y_max(x_s) = sqrt(r^2 - (x_s + an)^2) - h1``. The inside area
    ``A(d) = integral of min(d, y_max) dx_s`` increases from 0 to half the bed
    at ``d = r - h1``; d is its root (``scipy.optimize.brentq``).
    """
    if not 0.0 < area_fraction < 0.5:
        raise ValueError(
            f"area_fraction must lie in (0, 0.5) (the rectangle covers at most the upper half "
            f"of the bed), got {area_fraction!r}"
        )
    r, h1, an = geometry.radius_m, geometry.h1_m, geometry.an_m
    target = area_fraction * geometry.area_m2

    def inside_area(d: float) -> float:
        u_star = math.sqrt(max(r * r - (d + h1) ** 2, 0.0))  # |x_s + an| where y_max = d
        u_star = min(u_star, an)
        return d * u_star + _segment_area(u_star, an, r) - h1 * (an - u_star) - target

    return float(scipy.optimize.brentq(inside_area, 0.0, r - h1, xtol=1e-15, rtol=1e-12))


def corner_rectangle(
    n_tracers: int,
    *,
    geometry: BedGeometry,
    epsilon_rad: float,
    direction: Direction,
    rng: np.random.Generator,
    area_fraction: float = DEFAULT_AREA_FRACTION,
) -> pd.DataFrame:
    """Random tracers in the corner of the bed where the layer leaves the surface (figure 2-22, chapter 4).

    Chapter 2 places them "in the upper right hand corner of the bed in a
    rectangular area that starts at the center of the free surface and stretches
    a length of an to the bottom of the pile"; its frame has the surface's upper
    end on the left (figure 2-3: the x axis's "origin at the uppermost left corner
    of the bed"), so the right-hand corner is the downhill one, where, chapter 4
    says, the markers were expected to "enter the elastic region relatively
    instantaneous". In the surface frame the rectangle is
    ``-2 an <= x_s <= -an`` (the middle to the lower end), into the bed to the
    depth of :func:`corner_depth_m` (the bed is symmetric about the middle, so
    that depth is the same as for the upper half); tracers are uniform in its
    part inside the bed (rejection sampling in vectorised batches) and share its
    area equally.

    Returns
    -------
    DataFrame with :data:`TRACER_COLUMNS`; ``weight = area_fraction * bed area / n``.
    """
    n = _check_count(n_tracers)
    depth = corner_depth_m(geometry, area_fraction=area_fraction)
    r, h1, an = geometry.radius_m, geometry.h1_m, geometry.an_m
    xs_parts: list[FloatArray] = []
    ys_parts: list[FloatArray] = []
    have = 0
    while have < n:
        batch = max(2 * (n - have), 64)
        xs = rng.uniform(-2.0 * an, -an, batch)
        ys = rng.uniform(0.0, depth, batch)
        keep = (xs + an) ** 2 + (ys + h1) ** 2 < r * r
        xs_parts.append(xs[keep])
        ys_parts.append(ys[keep])
        have += int(keep.sum())
    xs = np.concatenate(xs_parts)[:n] if n else np.empty(0)
    ys = np.concatenate(ys_parts)[:n] if n else np.empty(0)
    x_m, y_m = surface_to_drum(xs, ys, geometry=geometry, epsilon_rad=epsilon_rad, direction=direction)
    weight = np.full(n, area_fraction * geometry.area_m2 / n) if n else np.empty(0)
    return _frame(x_m, y_m, weight)


def ring_radii(n_rings: int, *, inner_radius_m: float, outer_radius_m: float) -> FloatArray:
    """Outer radii r_i of ``n_rings`` rings of equal area between two radii, Eq. 2-84.

    ``r_i = sqrt((i + 1) / N * (r^2 - r0^2) + r0^2)``, i = 0..N-1, with
    ``r0 = h1 + delta0`` (the interface below the middle of the surface) and
    ``r`` the drum radius; then every ring ``pi (r_i^2 - r_{i-1}^2)`` is equal
    (Eq. 2-83) and ``r_{N-1} = r``.
    """
    n = _check_count(n_rings)
    if not 0.0 <= inner_radius_m < outer_radius_m:
        raise ValueError(
            f"need 0 <= inner_radius_m < outer_radius_m, got {inner_radius_m!r}, {outer_radius_m!r}"
        )
    i = np.arange(n, dtype=float)
    return np.sqrt((i + 1) / n * (outer_radius_m**2 - inner_radius_m**2) + inner_radius_m**2)


def vertical_strip(n_tracers: int, *, flow: Any, offset_rad: float = 1e-3) -> pd.DataFrame:
    """One tracer per equal-area ring on the finish line's radius (eqs 2-83, 2-84; figure 4-7).

    Each tracer sits at its ring's area-median radius ``sqrt((r_{i-1}^2 + r_i^2)/2)``
    (half the ring's area on either side), on the ray of the finish line turned
    ``offset_rad`` downstream (in the sense of the rotation), so the tracers move
    away from the line and their first crossing completes one cycle.

    Returns
    -------
    DataFrame with :data:`TRACER_COLUMNS`; ``weight`` is the ring area
    ``pi (r_i^2 - r_{i-1}^2)`` (m^2), the same for all: every ring carries the
    same flux ``omega (r_i^2 - r_{i-1}^2) / 2`` through the finish line.
    """
    n = _check_count(n_tracers)
    if not 0.0 < offset_rad < 0.1:
        raise ValueError(f"offset_rad must lie in (0, 0.1) rad, got {offset_rad!r}")
    line = finish_line(flow)
    outer = ring_radii(n, inner_radius_m=line.inner_radius_m, outer_radius_m=line.outer_radius_m)
    inner = np.concatenate([[line.inner_radius_m], outer[:-1]])
    radius = np.sqrt(0.5 * (inner**2 + outer**2))
    angle = math.atan2(line.direction[1], line.direction[0]) + line.sense * offset_rad
    weight = math.pi * (outer**2 - inner**2)
    return _frame(radius * math.cos(angle), radius * math.sin(angle), weight)


def finish_sector(
    n_tracers: int,
    *,
    flow: Any,
    rng: np.random.Generator,
    area_fraction: float = DEFAULT_AREA_FRACTION,
    offset_rad: float = 1e-3,
) -> pd.DataFrame:
    """Random tracers in the sector just downstream of the finish line holding ``area_fraction`` of the bed.

    The marker of the direct-count cross-check: the annular sector between the
    interface and the wall, starting ``offset_rad`` past the finish line, whose
    angle ``2 A / (r^2 - r0^2)`` gives it the area ``A = area_fraction * bed area``.
    It crosses the finish line as one pulse, the unit impulse eq. 2-88 assumes.

    Returns
    -------
    DataFrame with :data:`TRACER_COLUMNS`; ``weight = A / n`` (m^2).
    """
    n = _check_count(n_tracers)
    if not 0.0 < area_fraction < 0.5:
        raise ValueError(f"area_fraction must lie in (0, 0.5), got {area_fraction!r}")
    line = finish_line(flow)
    r0, r1 = line.inner_radius_m, line.outer_radius_m
    area = area_fraction * flow.geometry.area_m2
    width = 2.0 * area / (r1 * r1 - r0 * r0)
    radius = np.sqrt(rng.uniform(r0 * r0, r1 * r1, n))  # uniform in area
    angle = math.atan2(line.direction[1], line.direction[0]) + line.sense * (offset_rad + rng.uniform(0, width, n))
    weight = np.full(n, area / n) if n else np.empty(0)
    return _frame(radius * np.cos(angle), radius * np.sin(angle), weight)


def from_table(
    table: pd.DataFrame | str | os.PathLike,
    *,
    geometry: BedGeometry,
    epsilon_rad: float,
    direction: Direction,
) -> pd.DataFrame:
    """Tracers from a table (DataFrame or CSV path) with columns ``x_m``, ``y_m``, ``weight``.

    A ``tracer`` column is kept if present (ids must be unique), else numbered
    0..n-1. Every tracer must lie inside the bed (within the wall and on or
    below the free surface, to :data:`INSIDE_TOLERANCE_M`); weights must be
    finite and non-negative.

    Returns
    -------
    DataFrame with :data:`TRACER_COLUMNS` (a new frame; the input is not modified).

    Raises
    ------
    FileNotFoundError
        If a path is given and does not exist.
    ValueError
        Missing columns, non-finite values, negative weights, duplicate ids or
        tracers outside the bed (the first few are named).
    """
    if isinstance(table, (str, os.PathLike)):
        source = os.fspath(table)
        table = validation.read_csv(table, what="tracer table")
    else:
        source = "tracer table"
    missing = [col for col in ("x_m", "y_m", "weight") if col not in table.columns]
    if missing:
        raise ValueError(f"{source} lacks columns {missing}; expected {list(TRACER_COLUMNS)}")
    try:
        values = table[["x_m", "y_m", "weight"]].to_numpy(dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{source}: x_m, y_m and weight must be numbers ({exc})") from None
    x, y, w = values.T.copy()
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{source}: x_m, y_m and weight must be finite")
    if np.any(w < 0):
        raise ValueError(f"{source}: weights must be non-negative, found {w.min():g}")
    r = geometry.radius_m
    _, y_s = drum_to_surface(x, y, geometry=geometry, epsilon_rad=epsilon_rad, direction=direction)
    outside = (np.hypot(x, y) > r + INSIDE_TOLERANCE_M) | (y_s < -INSIDE_TOLERANCE_M)
    if np.any(outside):
        rows = np.flatnonzero(outside)
        raise ValueError(
            f"{source}: {rows.size} tracer(s) outside the bed (drum radius {r:g} m, below the "
            f"free surface), e.g. rows {rows[:5].tolist()} at "
            f"{[(round(float(x[i]), 6), round(float(y[i]), 6)) for i in rows[:3]]}"
        )
    out = _frame(x, y, w)
    if "tracer" in table.columns:
        ids = table["tracer"].to_numpy()
        if pd.Series(ids).duplicated().any():
            raise ValueError(f"{source}: tracer ids must be unique")
        out["tracer"] = ids
    return out

