"""Vectorised tracer transport through a flow field (chapter 2, after "Placement of Tracers").

Every step moves all tracers at once (no per-tracer Python loop):

* below the plastic-elastic interface the bed turns as a rigid body: those
  tracers are rotated exactly by ``omega * dt`` about the drum axis;
* inside the flowing layer (``flow.in_layer``) a tracer moves with
  ``flow.velocity`` by the midpoint (RK2) rule;
* a tracer carried through the wall is put back just inside it ("repositioned
  inside the wall a tiny fraction from the periphery", chapter 2;
  :func:`model.parabolic.return_inside_wall`) and turns with the bed for the
  next step "as if it were already in the elastic region"; one carried above the free surface (possible only when a step jumps the
  thin tips of the layer) is dropped back onto the surface.

Alongside, :func:`advect` records each tracer's first crossing of the finish
line (figure 2-28, :class:`model.rtd.FinishLine`), interpolated within the step,
and optionally the paths of a few tracers (for figures) and the weight of
tracers inside an analysis window over time (the direct-count cross-check).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import pandas as pd
from matplotlib.path import Path as PolygonPath

from blendvision.progress import finish_early
from model.bed import surface_axes, surface_to_drum
from model.parabolic import return_inside_wall
from model.rtd import FinishLine, finish_line, flow_direction

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

#: Columns of recorded tracer paths.
PATH_COLUMNS = ("tracer", "time_s", "x_m", "y_m")
#: Columns of the analysis-window record: time (s) and the summed weight (m^2) inside.
WINDOW_COLUMNS = ("time_s", "inside_weight")
#: Where a tracer that left through the wall is put back: this fraction of the radius inside.
WALL_MARGIN_FRACTION = 1e-3
#: Where a tracer carried above the free surface is put back: this fraction of the radius below it.
SURFACE_MARGIN_FRACTION = 1e-9


@dataclass(frozen=True)
class Transport:
    """Result of :func:`advect`.

    crossing_time_s: (n,) first finish-line crossing per tracer (s), NaN if none.
    x_m, y_m: (n,) final positions (m).  time_s: time reached (s).
    n_steps: steps taken.  dt_s: step (s).  wall_returns: wall put-backs made.
    paths: recorded paths (:data:`PATH_COLUMNS`).  window: window record
    (:data:`WINDOW_COLUMNS`).
    """

    crossing_time_s: FloatArray
    x_m: FloatArray
    y_m: FloatArray
    time_s: float
    n_steps: int
    dt_s: float
    wall_returns: int
    paths: pd.DataFrame
    window: pd.DataFrame

    def __post_init__(self) -> None:
        if not (self.crossing_time_s.shape == self.x_m.shape == self.y_m.shape):
            raise ValueError("crossing_time_s, x_m and y_m must have the same shape")


def layer_band_m(flow: Any, *, samples: int = 2001) -> float:
    """Depth below the free surface (m) that contains the whole layer: max thickness + 5 %.

    Tracers deeper than this are certainly in rigid rotation, so :func:`advect`
    asks ``flow.in_layer`` only about the others (a speed-up, not physics).
    """
    x_s = np.linspace(-2.0 * flow.geometry.an_m, 0.0, samples)
    depth = float(np.max(np.asarray(flow.thickness(x_s), dtype=float), initial=0.0))
    return 1.05 * depth + 1e-9 * flow.radius_m


def band_window_m(
    flow: Any,
    *,
    span: tuple[float, float] = (0.25, 0.75),
    offset_m: float | None = None,
    thickness_m: float | None = None,
) -> FloatArray:
    """An analysis window in drum coordinates: a band parallel to and below the free surface.

    Like the experiment's window (figure 3-3): it runs parallel to the surface,
    just below the flowing layer. ``span`` gives its ends as fractions of the
    surface from its upper end (0) to its lower end (1); ``offset_m`` its depth
    below the surface (default: the layer band of :func:`layer_band_m`, so it
    sits in the rigid bed right under the layer); ``thickness_m`` its depth
    (default 10 % of the half surface length). Returns a (4, 2) polygon (m).
    """
    s0, s1 = span
    if not 0.0 <= s0 < s1 <= 1.0:
        raise ValueError(f"span must satisfy 0 <= s0 < s1 <= 1, got {span!r}")
    an = flow.geometry.an_m
    offset = layer_band_m(flow) if offset_m is None else float(offset_m)
    depth = 0.1 * an if thickness_m is None else float(thickness_m)
    if offset < 0 or not depth > 0:
        raise ValueError(f"window offset must be >= 0 and thickness > 0, got {offset}, {depth}")
    xs = np.array([-2 * an * s0, -2 * an * s1, -2 * an * s1, -2 * an * s0])
    ys = np.array([offset, offset, offset + depth, offset + depth])
    x, y = surface_to_drum(xs, ys, geometry=flow.geometry, epsilon_rad=flow.epsilon_rad,
                           direction=flow_direction(flow))
    return np.column_stack([x, y])


def finish_window_m(flow: Any, *, width_rad: float = math.radians(2.0), samples: int = 16) -> FloatArray:
    """Analysis window along the finish line: the annular sector just upstream of it.

    Between the interface and the wall, ``width_rad`` wide, on the side tracers
    arrive from, so a marker released just downstream of the line first reaches
    it after one cycle. Returns a (2 * samples, 2) polygon (m), drum coordinates.
    """
    if not 0.0 < width_rad < math.pi / 2:
        raise ValueError(f"width_rad must lie in (0, pi/2), got {width_rad}")
    line = finish_line(flow)
    theta0 = math.atan2(line.direction[1], line.direction[0])
    theta = theta0 - line.sense * np.linspace(0.0, width_rad, samples)
    r0, r1 = line.inner_radius_m, line.outer_radius_m
    arc = np.column_stack([np.cos(theta), np.sin(theta)])
    return np.concatenate([arc * r1, arc[::-1] * r0])


def polygon_area_m2(polygon_m: npt.ArrayLike) -> float:
    """Area (m^2) of a simple polygon given as (k, 2) vertices (shoelace formula)."""
    p = np.asarray(polygon_m, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 3:
        raise ValueError(f"polygon must be a (k >= 3, 2) array of vertices, got shape {p.shape}")
    x, y = p[:, 0], p[:, 1]
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _every(interval_s: float | None, dt_s: float, name: str) -> int | None:
    if interval_s is None:
        return None
    if not interval_s > 0:
        raise ValueError(f"{name} must be positive, got {interval_s}")
    return max(1, int(round(interval_s / dt_s)))


def advect(
    tracers: pd.DataFrame,
    flow: Any,
    *,
    dt_s: float,
    duration_s: float,
    until_all_crossed: bool = False,
    record_tracers: Sequence[int] = (),
    record_every_s: float | None = None,
    window_polygon_m: npt.ArrayLike | None = None,
    window_every_s: float | None = None,
    progress: Callable[[Iterable[int]], Iterable[int]] | None = None,
) -> Transport:
    """Move ``tracers`` through ``flow`` for ``duration_s`` seconds in steps of ``dt_s``.

    Parameters
    ----------
    tracers : DataFrame with columns ``tracer``, ``x_m``, ``y_m``, ``weight``
        (:data:`model.tracers.TRACER_COLUMNS`); not modified.
    flow : :class:`model.flow.FlowField` (or anything with its attributes
        ``geometry``, ``epsilon_rad``, ``omega_rad_s``, ``radius_m`` and
        methods ``thickness``, ``velocity``, ``in_layer``).
    dt_s, duration_s : float, s
        The number of steps is ``ceil(duration_s / dt_s)``; ``dt_s`` is used as given.
    until_all_crossed : bool
        Stop early once every tracer has crossed the finish line. Without
        recording (no paths, no window) a tracer then stops moving once it has
        crossed, so its final position is where it was soon after its crossing.
    record_tracers : ids (``tracer`` column) whose paths to record.
    record_every_s : path sampling interval, s (default every step).
    window_polygon_m : (k, 2) polygon in drum coordinates, optional
        Record the summed ``weight`` of tracers inside it.
    window_every_s : window sampling interval, s (default every step).
    progress : optional wrapper of the step iterator (e.g. a progress bar).

    Returns
    -------
    :class:`Transport`
    """
    if not dt_s > 0 or not math.isfinite(dt_s):
        raise ValueError(f"dt_s must be a positive number, got {dt_s}")
    if not duration_s > 0 or not math.isfinite(duration_s):
        raise ValueError(f"duration_s must be a positive number, got {duration_s}")
    missing = [col for col in ("tracer", "x_m", "y_m", "weight") if col not in tracers.columns]
    if missing:
        raise ValueError(f"tracers lack columns {missing}")
    ids = tracers["tracer"].to_numpy()
    x = tracers["x_m"].to_numpy(dtype=float).copy()
    y = tracers["y_m"].to_numpy(dtype=float).copy()
    weight = tracers["weight"].to_numpy(dtype=float)
    n_steps = int(math.ceil(duration_s / dt_s - 1e-9))
    record_idx = _record_indices(ids, record_tracers)
    path_every = _every(record_every_s, dt_s, "record_every_s") or 1
    win_every = _every(window_every_s, dt_s, "window_every_s") or 1
    polygon = None if window_polygon_m is None else PolygonPath(np.asarray(window_polygon_m, dtype=float))
    if polygon is not None:
        polygon_area_m2(polygon.vertices)

    line = finish_line(flow)
    mover = _Stepper(flow, dt_s)
    crossing = np.full(x.size, np.nan)
    along, across = line.coordinates(x, y)
    paths: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray]] = []
    window_t: list[float] = []
    window_w: list[float] = []

    def record(step: int) -> None:
        t = step * dt_s
        if record_idx.size and step % path_every == 0:
            paths.append((ids[record_idx], np.full(record_idx.size, t), x[record_idx], y[record_idx]))
        if polygon is not None and step % win_every == 0:
            inside = polygon.contains_points(np.column_stack([x, y]))
            window_t.append(t)
            window_w.append(float(weight[inside].sum()))

    record(0)
    steps: Iterable[int] = range(n_steps)
    if progress is not None:
        steps = progress(steps)
    # Tracers that crossed are no longer needed when only first crossings are
    # wanted: drop them from the working arrays (a speed-up; see Notes).
    freeze = until_all_crossed and record_idx.size == 0 and polygon is None
    full_x, full_y = x, y
    idx = np.arange(x.size)
    pending = np.ones(x.size, dtype=bool)
    done = 0
    for k in steps:
        x, y = mover.step(x, y)
        new_along, new_across = line.coordinates(x, y)
        hit, t_hit = _crossings(line, along, across, new_along, new_across, pending, k * dt_s, dt_s)
        crossing[idx[hit]] = t_hit
        pending[hit] = False
        along, across = new_along, new_across
        done = k + 1
        record(done)
        if until_all_crossed and not pending.any():
            finish_early(steps)  # done, not interrupted: a progress bar ends at its count
            break
        if freeze and pending.size > 1000 and pending.sum() < 0.7 * pending.size:
            full_x[idx], full_y[idx] = x, y
            keep = np.flatnonzero(pending)
            idx, x, y, along, across = idx[keep], x[keep], y[keep], along[keep], across[keep]
            mover.from_wall = np.searchsorted(keep, mover.from_wall[np.isin(mover.from_wall, keep)])
            pending = pending[keep]
    full_x[idx], full_y[idx] = x, y
    x, y = full_x, full_y
    logger.info("advected %d tracers for %d steps (%.2f s); %d wall returns",
                x.size, done, done * dt_s, mover.wall_returns)
    return Transport(
        crossing_time_s=crossing, x_m=x, y_m=y, time_s=done * dt_s, n_steps=done, dt_s=dt_s,
        wall_returns=mover.wall_returns, paths=_paths_frame(paths),
        window=pd.DataFrame({"time_s": window_t, "inside_weight": window_w}, columns=list(WINDOW_COLUMNS)),
    )


def _record_indices(ids: npt.NDArray, record_tracers: Sequence[int]) -> npt.NDArray[np.intp]:
    wanted = np.asarray(list(record_tracers))
    if wanted.size == 0:
        return np.empty(0, dtype=np.intp)
    found = np.isin(wanted, ids)
    if not found.all():
        raise ValueError(f"record_tracers not among the tracer ids: {wanted[~found][:5].tolist()}")
    return np.flatnonzero(np.isin(ids, wanted))


def _paths_frame(parts: Sequence[tuple[FloatArray, ...]]) -> pd.DataFrame:
    if not parts:
        return pd.DataFrame({col: pd.Series(dtype=float) for col in PATH_COLUMNS})
    cols = [np.concatenate(c) for c in zip(*parts)]
    frame = pd.DataFrame(dict(zip(PATH_COLUMNS, cols)), columns=list(PATH_COLUMNS))
    return frame.sort_values(["tracer", "time_s"], kind="stable").reset_index(drop=True)


def _crossings(
    line: FinishLine, along: FloatArray, across: FloatArray, new_along: FloatArray,
    new_across: FloatArray, pending: npt.NDArray[np.bool_], t0_s: float, dt_s: float,
) -> tuple[npt.NDArray[np.intp], FloatArray]:
    """Pending tracers that crossed the finish-line segment during one step, and when.

    A crossing passes ``across`` from negative to non-negative (in the sense
    of the rotation); the crossing point, found by linear interpolation within
    the step, must lie on the segment between the interface and the wall.
    Returns (indices, crossing times in s).
    """
    hit = np.flatnonzero((across < 0) & (new_across >= 0) & pending)
    if hit.size == 0:
        return hit, np.empty(0)
    frac = across[hit] / (across[hit] - new_across[hit])
    at = along[hit] + frac * (new_along[hit] - along[hit])
    tol = 1e-9 * line.outer_radius_m
    on_line = (at >= line.inner_radius_m - tol) & (at <= line.outer_radius_m + tol)
    return hit[on_line], t0_s + frac[on_line] * dt_s


class _Stepper:
    """One transport step for all tracers (the rules of the module docstring)."""

    def __init__(self, flow: Any, dt_s: float) -> None:
        self.flow = flow
        self.dt = dt_s
        angle = flow.omega_rad_s * dt_s
        self.cos, self.sin = math.cos(angle), math.sin(angle)
        origin, tangent, normal = surface_axes(flow.geometry, epsilon_rad=flow.epsilon_rad,
                                               direction=flow_direction(flow))
        self.origin, self.tangent, self.normal = origin, tangent, normal
        self.band = layer_band_m(flow)
        # With no layer the whole bed turns as a solid and the surface is no boundary.
        self.has_layer = self.band > 1e-8 * flow.radius_m
        self.radius = float(flow.radius_m)
        self.wall_returns = 0
        self.from_wall = np.empty(0, dtype=np.intp)

    def depth(self, x: FloatArray, y: FloatArray) -> FloatArray:
        """Depth below the free surface (surface-frame y_s), m."""
        return (x - self.origin[0]) * self.normal[0] + (y - self.origin[1]) * self.normal[1]

    def step(self, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        near = np.flatnonzero(self.depth(x, y) < self.band)
        layer = near[np.asarray(self.flow.in_layer(x[near], y[near]), dtype=bool)] if near.size else near
        if self.from_wall.size:  # put back from the wall last step: turn with the bed now
            layer = np.setdiff1d(layer, self.from_wall, assume_unique=True)
        nx = self.cos * x - self.sin * y
        ny = self.sin * x + self.cos * y
        if layer.size:
            xl, yl = x[layer], y[layer]
            vx, vy = self.flow.velocity(xl, yl)
            xm, ym = xl + 0.5 * self.dt * np.asarray(vx), yl + 0.5 * self.dt * np.asarray(vy)
            vx, vy = self.flow.velocity(xm, ym)
            nx[layer] = xl + self.dt * np.asarray(vx)
            ny[layer] = yl + self.dt * np.asarray(vy)
        self._keep_inside(nx, ny)
        return nx, ny

    def _keep_inside(self, x: FloatArray, y: FloatArray) -> None:
        """Put tracers past the wall just inside it, then those above the surface onto it.

        A tracer above the surface is dropped onto it along the normal, at most to
        the wall margin from either end of the surface chord, so it ends inside both.
        """
        r2 = x * x + y * y
        out = np.flatnonzero(r2 > self.radius**2)
        self.from_wall = out
        if out.size:
            x[out], y[out] = return_inside_wall(x[out], y[out], radius_m=self.radius,
                                                margin_fraction=WALL_MARGIN_FRACTION)
            self.wall_returns += int(out.size)
        if not self.has_layer:
            return
        above = np.flatnonzero(self.depth(x, y) < 0)
        if above.size:
            ox, oy = self.origin
            tx, ty = self.tangent
            along = (x[above] - ox) * tx + (y[above] - oy) * ty
            margin = WALL_MARGIN_FRACTION * self.radius
            along = np.clip(along, -2.0 * self.flow.geometry.an_m + margin, -margin)
            depth = SURFACE_MARGIN_FRACTION * self.radius  # just below: counted as in the layer
            x[above] = ox + along * tx + depth * self.normal[0]
            y[above] = oy + along * ty + depth * self.normal[1]
