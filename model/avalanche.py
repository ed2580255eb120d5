"""Intermittent (avalanching) transport: the bed turns rigidly, then a wedge fails and is redeposited.

In the avalanching regime (see :mod:`model.regime`) the surface does not flow
continuously. The bed turns with the drum as a rigid body, carrying the free
surface from the angle of rest ``theta_s`` up to the failure angle ``theta_f``
(the method of slices with cohesion, Eq. 2-82); then the material above the
rest surface fails, runs down and is deposited at the angle of rest. Mass
conservation fixes where it goes: both surfaces cut off the same bed area, so
the material of the upper wedge U (below the old surface, above the new one)
fills the lower wedge L (above the old surface, below the new one). This is the
wedge picture of Metcalfe, Shinbrot, McCarthy & Ottino (1995, Nature 374, 39).

Geometry. The two chords lie at the same distance h1 from the axis, so they
cross at the pivot ``P = h1 / cos(dtheta / 2) * n_mid`` on the bisecting normal
(the axis itself at half fill). Seen from P, U spans the directions
``theta_s .. theta_f`` and L the opposite directions ``theta_s + pi .. theta_f + pi``;
each is bounded by the wall at distance ``R(alpha)`` from P.

Exchange map U -> L (area preserving). A point of U at direction
``theta_s + psi`` and distance ``rho`` from P has the coordinates
``G = A(psi) / A`` (the wedge's area between the rest chord and the direction
psi, as a fraction) and ``u = rho^2 / R(alpha)^2``; the area element is
``dA = A dG du``, so sending (G, u) of U to the point of L with the same (G, u)
preserves area exactly. At half fill R is the drum radius in every direction, G
is psi / dtheta and the map is the rotation by pi about the axis: Metcalfe et
al.'s wedge exchange.

During the avalanche the wedge's grains also take the random walk of
shear-induced diffusion, D = f gamma_dot d^2 (Natarajan et al. 1995, Utter &
Behringer 2004; the coefficient of :mod:`model.transport`) for the avalanche's
duration, kept inside the deposited wedge (a Metropolis step with a uniform
target: a move that would leave L is not made, which keeps a uniform
distribution uniform). The cohesive slab slides on its slip plane rather than
shearing through its depth (chapter 4 on 0.27 % oil: "forced to slide down
with little or no blending occurring from within the cascades"; the duration T
of :mod:`model.regime` is that of such a sliding block), so no other
redistribution inside the wedge is modelled in that limit ("plug", the
default, :data:`DEFAULT_MIXING`). The other limit ("wedge") is Metcalfe et al.'s
for dry beads: a shear distributed through the layer's depth (gamma_dot T ~ 9
for the presets if it were) spreads the wedge's grains along the slope over more
than its own length, so each grain of U lands anywhere in L with uniform
probability (area preserving in distribution).

Frames: drum coordinates as everywhere (``model.bed``); the computations are
done for a counter-clockwise drum and mirrored (x -> -x) for a clockwise one.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import pandas as pd
from matplotlib.path import Path as PolygonPath
from scipy.integrate import cumulative_trapezoid

from model.advect import polygon_area_m2
from model.bed import BedGeometry
from model.transport import DEFAULT_DIFFUSION_COEFFICIENT, window_series_summary

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
Direction = Literal["ccw", "cw"]
Mixing = Literal["plug", "wedge"]
#: Choices of the redistribution inside the wedge (:func:`avalanche_step`).
MIXING_CHOICES = ("plug", "wedge")
#: The default: the slab slides intact, as chapter 4 describes the cascades of the cohesive (0.27 % oil)
#: sand and as the sliding block of model.regime's avalanche duration assumes.
DEFAULT_MIXING: Mixing = "plug"

#: Columns of :attr:`AvalancheTransport.counts` (as :data:`model.transport.COUNT_COLUMNS`, plus the surface).
COUNT_COLUMNS = ("time_s", "inside_weight_m2", "concentration", "window_bed_area_m2", "surface_angle_rad")
#: Columns of :attr:`AvalancheTransport.avalanches`.
AVALANCHE_COLUMNS = ("time_s", "n_moved", "moved_weight_m2")
#: Directions sampled per wedge for the area fractions G(psi).
WEDGE_SAMPLES = 2049
#: Grid of the window (per side of its bounding box) used for its area inside the moving bed.
WINDOW_GRID = 160


def _normal(angle_rad: float) -> FloatArray:
    """Into-bed unit normal of a ccw surface at ``angle_rad`` (model.bed.surface_axes)."""
    return np.array([math.sin(angle_rad), -math.cos(angle_rad)])


@dataclass(frozen=True)
class Wedge:
    """The two wedges of one avalanche (ccw frame; see the module docstring).

    radius_m, h1_m: drum radius and axis-to-surface distance.  rest_angle_rad,
    failure_angle_rad: theta_s < theta_f.  pivot_m: (2,) the chords' crossing P.
    area_m2: area of each wedge.  psi_rad: (k,) directions from the rest chord,
    0..dtheta.  g_upper, g_lower: (k,) area fractions G(psi) of U and L.
    upper_centroid_m, lower_centroid_m: (2,) centroids of U and L.
    """

    radius_m: float
    h1_m: float
    rest_angle_rad: float
    failure_angle_rad: float
    pivot_m: FloatArray
    area_m2: float
    psi_rad: FloatArray
    g_upper: FloatArray
    g_lower: FloatArray
    upper_centroid_m: FloatArray
    lower_centroid_m: FloatArray

    @property
    def delta_angle_rad(self) -> float:
        """theta_f - theta_s (rad)."""
        return self.failure_angle_rad - self.rest_angle_rad

    @property
    def travel_m(self) -> float:
        """Distance (m) from the centroid of U to the centroid of L: how far the failed mass moves."""
        return float(np.hypot(*(self.lower_centroid_m - self.upper_centroid_m)))

    def wall_distance_m(self, alpha_rad: npt.ArrayLike) -> FloatArray:
        """Distance from the pivot to the wall along the direction ``alpha_rad`` (m)."""
        a = np.asarray(alpha_rad, dtype=float)
        dx, dy = np.cos(a), np.sin(a)
        pd_ = self.pivot_m[0] * dx + self.pivot_m[1] * dy
        p2 = float(self.pivot_m @ self.pivot_m)
        return -pd_ + np.sqrt(pd_ * pd_ - p2 + self.radius_m**2)

    def in_upper(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Points (ccw frame) in U: inside the wall, in the bed at theta_f, above the rest chord."""
        return _in_wedge(x_m, y_m, self, upper=True)

    def in_lower(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Points (ccw frame) in L: inside the wall, in the bed at theta_s, above the failure chord."""
        return _in_wedge(x_m, y_m, self, upper=False)


def _in_wedge(x_m: npt.ArrayLike, y_m: npt.ArrayLike, wedge: Wedge, *, upper: bool) -> npt.NDArray[np.bool_]:
    x = np.asarray(x_m, dtype=float)
    y = np.asarray(y_m, dtype=float)
    ns, nf = _normal(wedge.rest_angle_rad), _normal(wedge.failure_angle_rad)
    below_s = x * ns[0] + y * ns[1] >= wedge.h1_m
    below_f = x * nf[0] + y * nf[1] >= wedge.h1_m
    inside = x * x + y * y <= wedge.radius_m**2
    return inside & (below_f & ~below_s if upper else below_s & ~below_f)


def wedge_geometry(geometry: BedGeometry, *, rest_angle_rad: float, failure_angle_rad: float,
                   samples: int = WEDGE_SAMPLES) -> Wedge:
    """The wedges exchanged by an avalanche from ``failure_angle_rad`` down to ``rest_angle_rad``.

    Raises ValueError unless 0 <= theta_s < theta_f < pi/2 and the chords cross
    inside the drum (theta_f - theta_s < 2 beta0).
    """
    ts, tf = rest_angle_rad, failure_angle_rad
    if not (0.0 <= ts < tf < math.pi / 2):
        raise ValueError(f"need 0 <= rest angle < failure angle < 90 deg, got {math.degrees(ts):.4g} "
                         f"and {math.degrees(tf):.4g} deg")
    half = 0.5 * (tf - ts)
    if not half < geometry.beta0_rad:
        raise ValueError(f"the surfaces at {math.degrees(ts):.4g} and {math.degrees(tf):.4g} deg do not cross "
                         f"inside the drum (difference must be < 2 beta0 = {math.degrees(2 * geometry.beta0_rad):.4g} deg)")
    pivot = geometry.h1_m / math.cos(half) * _normal(0.5 * (ts + tf))
    psi = np.linspace(0.0, tf - ts, samples)
    probe = Wedge(geometry.radius_m, geometry.h1_m, ts, tf, pivot, 0.0, psi, psi, psi, pivot, pivot)
    fractions, centroids, areas = [], [], []
    for base in (ts, ts + math.pi):
        alpha = base + psi
        r = probe.wall_distance_m(alpha)
        cum = cumulative_trapezoid(0.5 * r * r, psi, initial=0.0)
        area = float(cum[-1])
        # centroid: P + (1/A) int (R^3 / 3) (cos a, sin a) d psi
        mx = float(np.trapezoid(r**3 / 3.0 * np.cos(alpha), psi)) / area
        my = float(np.trapezoid(r**3 / 3.0 * np.sin(alpha), psi)) / area
        fractions.append(cum / area)
        centroids.append(pivot + np.array([mx, my]))
        areas.append(area)
    return Wedge(geometry.radius_m, geometry.h1_m, ts, tf, pivot, 0.5 * (areas[0] + areas[1]), psi,
                 fractions[0], fractions[1], centroids[0], centroids[1])


def wedge_point(g: npt.ArrayLike, u: npt.ArrayLike, wedge: Wedge, *, upper: bool) -> tuple[FloatArray, FloatArray]:
    """The point of U (``upper``) or L with wedge coordinates (G, u) in [0, 1]^2 (ccw frame).

    dA = A dG du, so (G, u) uniform in the unit square is a point uniform in the wedge.
    """
    fractions = wedge.g_upper if upper else wedge.g_lower
    psi = np.interp(np.asarray(g, dtype=float), fractions, wedge.psi_rad)
    alpha = wedge.rest_angle_rad + (0.0 if upper else math.pi) + psi
    rho = np.sqrt(np.clip(np.asarray(u, dtype=float), 0.0, 1.0)) * wedge.wall_distance_m(alpha)
    return wedge.pivot_m[0] + rho * np.cos(alpha), wedge.pivot_m[1] + rho * np.sin(alpha)


def exchange(x_m: npt.ArrayLike, y_m: npt.ArrayLike, wedge: Wedge) -> tuple[FloatArray, FloatArray]:
    """The area-preserving map of points of U onto L (ccw frame); see the module docstring.

    x_m, y_m: points in U (others are mapped too, meaninglessly: select first
    with :meth:`Wedge.in_upper`). Returns new arrays; inputs are not modified.
    """
    x = np.asarray(x_m, dtype=float) - wedge.pivot_m[0]
    y = np.asarray(y_m, dtype=float) - wedge.pivot_m[1]
    ts = wedge.rest_angle_rad
    psi = np.clip(np.mod(np.arctan2(y, x) - ts, 2.0 * math.pi), 0.0, wedge.delta_angle_rad)
    u = (x * x + y * y) / wedge.wall_distance_m(ts + psi) ** 2
    g = np.interp(psi, wedge.psi_rad, wedge.g_upper)
    return wedge_point(g, u, wedge, upper=False)


def avalanche_step(x_m: npt.ArrayLike, y_m: npt.ArrayLike, wedge: Wedge, *, direction: Direction,
                   diffusivity_m2_s: float, avalanche_time_s: float, rng: np.random.Generator,
                   mixing: Mixing = DEFAULT_MIXING) -> tuple[FloatArray, FloatArray, npt.NDArray[np.bool_]]:
    """One avalanche on tracers in drum coordinates: U -> L, then diffusion inside L.

    ``mixing`` "plug" (default, :data:`DEFAULT_MIXING`): the slab sliding without
    internal rearrangement: the exchange map, then the random walk of variance
    2 D T per coordinate (a step leaving L is not made). "wedge": Metcalfe et al.'s
    mixed-wedge limit, the wedge's grains redistributed over the whole deposit by
    a shear distributed through its depth: each tracer of U lands at a point
    uniform in L. Returns (x, y, moved), new arrays and the mask of
    the tracers that were in U.
    """
    if mixing not in MIXING_CHOICES:
        raise ValueError(f"mixing must be one of {MIXING_CHOICES}, got {mixing!r}")
    if not (diffusivity_m2_s >= 0 and avalanche_time_s >= 0):
        raise ValueError(f"diffusivity and avalanche time must be >= 0, got {diffusivity_m2_s!r}, "
                         f"{avalanche_time_s!r}")
    mirror = 1.0 if direction == "ccw" else -1.0
    x = mirror * np.asarray(x_m, dtype=float)
    y = np.array(y_m, dtype=float)
    moved = wedge.in_upper(x, y)
    if moved.any() and mixing == "wedge":
        x[moved], y[moved] = wedge_point(rng.random(int(moved.sum())), rng.random(int(moved.sum())), wedge,
                                         upper=False)
    elif moved.any():
        xm, ym = exchange(x[moved], y[moved], wedge)
        sigma = math.sqrt(2.0 * diffusivity_m2_s * avalanche_time_s)
        if sigma > 0:
            xt = xm + sigma * rng.standard_normal(xm.size)
            yt = ym + sigma * rng.standard_normal(ym.size)
            ok = wedge.in_lower(xt, yt)
            xm, ym = np.where(ok, xt, xm), np.where(ok, yt, ym)
        x[moved], y[moved] = xm, ym
    return mirror * x, y, moved


@dataclass(frozen=True)
class InitialSlough:
    """Result of :func:`initial_slough`: the markers after the start-up failure.

    markers: the table with moved ``x_m``, ``y_m``.  moved_share: share of the
    marker area that was in the failing wedge U.  buried_share: share of the
    marker area that stayed and is now deeper under the surface than before
    (covered by the deposited wedge L).  wedge: the geometry
    (None: no slough, the failure angle does not exceed the rest angle).  turn_rad: the rigid turn back to the failure angle (signed as the drum).
    """

    markers: pd.DataFrame
    moved_share: float
    buried_share: float
    wedge: Wedge | None
    turn_rad: float

    def to_json(self) -> dict[str, Any]:
        """The numbers for ``summary.json`` (``applied`` false when there was no wedge)."""
        return {"applied": self.wedge is not None, "moved_share": self.moved_share,
                "buried_share": self.buried_share,
                "wedge_area_m2": None if self.wedge is None else self.wedge.area_m2,
                "turn_deg": math.degrees(self.turn_rad)}


def initial_slough(markers: pd.DataFrame, geometry: BedGeometry, *, omega_rad_s: float, rest_angle_rad: float,
                   failure_angle_rad: float, rng: np.random.Generator, mixing: Mixing = DEFAULT_MIXING) -> InitialSlough:
    """The start-up failure of a bed started from a horizontal surface (chapter 4), before rolling.

    The experiment starts with a horizontal surface; the bed turns rigidly to the
    failure angle, and "prior to the formation of a steady continuous plastic
    region there is an initial slough of material down the free surface displacing
    the markers in a random unstructured pattern within the elastic region"
    (chapter 4, which says the dissertation's own simulations left it out). Built
    as one avalanche of :func:`avalanche_step` from ``failure_angle_rad`` to
    ``rest_angle_rad`` (the wedge U above the rest chord fills the wedge L below it,
    burying what lay on the lower part of the surface), then the rigid turn of the
    drum that brings the surface back to the failure angle, where the continuous
    layer of the rolling regime flows. ``markers``: tracers in the bed at the
    failure angle (``x_m``, ``y_m``, ``weight``); not modified. A material whose
    failure angle does not exceed its rest angle (no cohesion) does not slough:
    the markers come back unchanged with a zero turn.
    """
    x = markers["x_m"].to_numpy(dtype=float)
    y = markers["y_m"].to_numpy(dtype=float)
    weight = markers["weight"].to_numpy(dtype=float)
    total = float(weight.sum())
    delta = failure_angle_rad - rest_angle_rad
    if not delta > 0:
        return InitialSlough(markers.copy(), 0.0, 0.0, None, 0.0)
    direction: Direction = "ccw" if omega_rad_s > 0 else "cw"
    wedge = wedge_geometry(geometry, rest_angle_rad=rest_angle_rad, failure_angle_rad=failure_angle_rad)
    x2, y2, moved = avalanche_step(x, y, wedge, direction=direction, diffusivity_m2_s=0.0, avalanche_time_s=0.0,
                                   rng=rng, mixing=mixing)
    # a marker that stayed is deeper under the new surface than under the old one where the deposit L
    # covers it: depth under a chord at angle a is p . n(a) - h1 (ccw frame)
    mirror = 1.0 if direction == "ccw" else -1.0
    ns, nf = _normal(rest_angle_rad), _normal(failure_angle_rad)
    buried = ~moved & (mirror * x * ns[0] + y * ns[1] > mirror * x * nf[0] + y * nf[1])
    turn = math.copysign(delta, omega_rad_s)
    c, s = math.cos(turn), math.sin(turn)
    out = markers.copy()
    out["x_m"], out["y_m"] = c * x2 - s * y2, s * x2 + c * y2
    moved_share = float(weight[moved].sum() / total) if total > 0 else 0.0
    buried_share = float(weight[buried].sum() / total) if total > 0 else 0.0
    return InitialSlough(out, moved_share, buried_share, wedge, turn)


def surface_angle_series(time_s: npt.ArrayLike, *, omega_rad_s: float, rest_angle_rad: float,
                         failure_angle_rad: float, avalanche_time_s: float,
                         start_s: float = 0.0) -> FloatArray:
    """The surface angle (rad) at ``time_s``: the sawtooth of the avalanching regime.

    An avalanche starts at ``start_s`` (the run starts at the point of failure)
    and every period ``P = (theta_f - theta_s) / |omega|`` after it. During an
    avalanche (``T``) the surface falls from theta_f at the rate
    (theta_f - theta_s) / T relative to the bed while the bed turns at |omega|,
    so it ends at theta_s + |omega| T; it then turns rigidly back up to theta_f.
    Requires |omega| T < theta_f - theta_s (the avalanching regime).
    """
    w = abs(omega_rad_s)
    delta = failure_angle_rad - rest_angle_rad
    if not (delta > 0 and 0 <= w * avalanche_time_s < delta):
        raise ValueError("the sawtooth needs theta_f > theta_s and |omega| T < theta_f - theta_s "
                         "(avalanching regime)")
    period = delta / w
    phase = np.mod(np.asarray(time_s, dtype=float) - start_s, period)
    falling = phase < avalanche_time_s
    low = rest_angle_rad + w * avalanche_time_s
    return np.where(falling,
                    failure_angle_rad - (delta / avalanche_time_s - w) * phase if avalanche_time_s > 0 else low,
                    low + w * (phase - avalanche_time_s))


@dataclass(frozen=True)
class AvalancheTransport:
    """Result of :func:`avalanche_transport`.

    counts: DataFrame with :data:`COUNT_COLUMNS`.  avalanches: one row per
    avalanche (:data:`AVALANCHE_COLUMNS`).  x_m, y_m: final tracer positions.
    window_area_m2: the window's mean area inside the bed.  marker_fraction:
    tracer area over bed area.  wedge: the exchange geometry.  period_s: time
    between avalanches.
    """

    counts: pd.DataFrame
    avalanches: pd.DataFrame
    x_m: FloatArray
    y_m: FloatArray
    window_area_m2: float
    marker_fraction: float
    wedge: Wedge
    period_s: float


def _window_points(polygon: FloatArray, grid: int) -> tuple[FloatArray, float]:
    lo, hi = polygon.min(axis=0), polygon.max(axis=0)
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], grid), np.linspace(lo[1], hi[1], grid))
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    inside = PolygonPath(polygon).contains_points(pts)
    if not inside.any():
        raise ValueError("the window polygon covers no sample point")
    return pts[inside], polygon_area_m2(polygon) / float(inside.sum())


def avalanche_transport(
    markers: pd.DataFrame,
    geometry: BedGeometry,
    *,
    omega_rad_s: float,
    rest_angle_rad: float,
    failure_angle_rad: float,
    avalanche_time_s: float,
    diffusivity_m2_s: float,
    window_polygon_m: npt.ArrayLike,
    duration_s: float,
    rng: np.random.Generator,
    series_dt_s: float = 1.0 / 30.0,
    start_s: float = 0.0,
    mixing: Mixing = DEFAULT_MIXING,
) -> AvalancheTransport:
    """Follow marker tracers through rigid rotation and discrete avalanches; count them in a window.

    Parameters
    ----------
    markers : DataFrame with ``x_m``, ``y_m``, ``weight``: tracers in the bed whose
        surface is at the failure angle (as the flow field places them); not modified.
    geometry : the bed.  omega_rad_s : signed drum speed (> 0 counter-clockwise).
    rest_angle_rad, failure_angle_rad : theta_s and theta_f (:mod:`model.regime`).
    avalanche_time_s : duration T of one avalanche (s).
    diffusivity_m2_s : D = f gamma_dot d^2 in the avalanche (m^2/s).
    window_polygon_m : (k, 2) analysis window in drum coordinates (m).
    duration_s, series_dt_s, start_s : run length, counting interval, clock of the start (s).
    mixing : "plug" or "wedge", see :func:`avalanche_step`.
    rng : the random generator of the walk.

    Returns
    -------
    :class:`AvalancheTransport`. The concentration is the marker area inside the
    window over the window's area inside the bed at that moment (the surface
    moves through the window's top as it swings between the two angles). The
    wedge is moved at once at the start of each avalanche (its duration T only
    shapes the reported surface angle and the diffusion), so the bed the tracers
    see is at theta_s + |omega| (t - t_avalanche).

    Notes
    -----
    Tracers are kept in the frame turning with the drum; an avalanche at time t
    turns them into drum coordinates, applies :func:`avalanche_step` and turns
    them back. The run starts at the point of failure (the dissertation's model
    fixes the surface there), so the first avalanche is at ``start_s``.
    """
    for name, value in (("duration_s", duration_s), ("series_dt_s", series_dt_s)):
        if not value > 0 or not math.isfinite(value):
            raise ValueError(f"{name} must be a positive number, got {value!r}")
    direction: Direction = "ccw" if omega_rad_s > 0 else "cw"
    wedge = wedge_geometry(geometry, rest_angle_rad=rest_angle_rad, failure_angle_rad=failure_angle_rad)
    w = abs(omega_rad_s)
    period = wedge.delta_angle_rad / w
    polygon = np.asarray(window_polygon_m, dtype=float)
    window_pts, cell_area = _window_points(polygon, WINDOW_GRID)
    path = PolygonPath(polygon)
    # bed frame: the lab position is the bed position turned by omega * (t - start)
    bx = markers["x_m"].to_numpy(dtype=float).copy()
    by = markers["y_m"].to_numpy(dtype=float).copy()
    weight = markers["weight"].to_numpy(dtype=float)
    marker_fraction = float(weight.sum() / geometry.area_m2)
    mirror = 1.0 if direction == "ccw" else -1.0

    def to_lab(turn: float) -> tuple[FloatArray, FloatArray]:
        c, s = math.cos(turn), math.sin(turn)
        return c * bx - s * by, s * bx + c * by

    def set_from_lab(x: FloatArray, y: FloatArray, turn: float) -> None:
        c, s = math.cos(turn), math.sin(turn)
        bx[:], by[:] = c * x + s * y, -s * x + c * y

    n_samples = int(math.floor(duration_s / series_dt_s + 1e-9)) + 1
    times = start_s + series_dt_s * np.arange(n_samples)
    angles = surface_angle_series(times, omega_rad_s=omega_rad_s, rest_angle_rad=rest_angle_rad,
                                  failure_angle_rad=failure_angle_rad, avalanche_time_s=avalanche_time_s,
                                  start_s=start_s)
    events = start_s + period * np.arange(int(math.floor(duration_s / period + 1e-9)) + 1)
    inside_w = np.empty(n_samples)
    bed_area = np.empty(n_samples)
    rows: list[tuple[float, int, float]] = []
    next_event = 0
    for k, t in enumerate(times):
        while next_event < events.size and events[next_event] <= t + 1e-12:
            te = float(events[next_event])
            turn = omega_rad_s * (te - start_s)
            x, y = to_lab(turn)
            # in the ccw frame the failure surface at te is the failure chord; the bed has turned
            # with the drum since the last avalanche, so turn the wedge with it
            x, y, moved = avalanche_step(x, y, wedge, direction=direction, diffusivity_m2_s=diffusivity_m2_s,
                                         avalanche_time_s=avalanche_time_s, rng=rng, mixing=mixing)
            set_from_lab(x, y, turn)
            rows.append((te, int(moved.sum()), float(weight[moved].sum())))
            next_event += 1
        x, y = to_lab(omega_rad_s * (t - start_s))
        box = (x >= polygon[:, 0].min()) & (x <= polygon[:, 0].max()) & (y >= polygon[:, 1].min()) \
            & (y <= polygon[:, 1].max())
        idx = np.flatnonzero(box)
        hit = path.contains_points(np.column_stack([x[idx], y[idx]])) if idx.size else np.zeros(0, bool)
        inside_w[k] = float(weight[idx[hit]].sum())
        # the tracers' own surface: the deposit lies at theta_s the moment the wedge is moved
        n = _normal(rest_angle_rad + w * float(np.mod(t - start_s, period)))
        in_bed = (mirror * window_pts[:, 0] * n[0] + window_pts[:, 1] * n[1] >= geometry.h1_m) & \
            (np.einsum("ij,ij->i", window_pts, window_pts) <= geometry.radius_m**2)
        bed_area[k] = cell_area * float(in_bed.sum())
    if not (bed_area > 0).all():
        raise ValueError("the window leaves the bed at some surface angle of the avalanche cycle: "
                         "choose a deeper window")
    counts = pd.DataFrame({"time_s": times, "inside_weight_m2": inside_w, "concentration": inside_w / bed_area,
                           "window_bed_area_m2": bed_area, "surface_angle_rad": angles},
                          columns=list(COUNT_COLUMNS))
    avalanches = pd.DataFrame(rows, columns=list(AVALANCHE_COLUMNS))
    x, y = to_lab(omega_rad_s * (times[-1] - start_s))
    logger.info("avalanche transport: %d tracers, %d avalanches every %.3g s, wedge %.3g m^2",
                bx.size, len(avalanches), period, wedge.area_m2)
    return AvalancheTransport(counts, avalanches, x, y, float(bed_area.mean()), marker_fraction, wedge, period)


def sawtooth_summary(counts: pd.DataFrame, *, period_s: float) -> dict[str, float]:
    """Mean, min, max, range (deg) and period (s) of the surface angle column of ``counts``."""
    a = np.degrees(counts["surface_angle_rad"].to_numpy(dtype=float))
    return {"mean_deg": float(a.mean()), "min_deg": float(a.min()), "max_deg": float(a.max()),
            "range_deg": float(a.max() - a.min()), "period_s": float(period_s)}


def mean_surface_flow(flow: Any, *, rest_angle_rad: float, failure_angle_rad: float) -> Any:
    """The flow field with its surface at the mean of the sawtooth, (theta_s + theta_f) / 2.

    Chapter 3 draws the analysis window from the "quasi-equilibrium" surface
    about which the avalanching surface fluctuates; windows built on this flow
    (:func:`model.transport.experiment_window_m`, ``band_window_m``) follow it.
    """
    return replace(flow, epsilon_rad=0.5 * (rest_angle_rad + failure_angle_rad))


def avalanche_blend(markers: pd.DataFrame, flow: Any, *, rest_angle_rad: float, failure_angle_rad: float,
                    avalanche_time_s: float, shear_rate_1_s: float, grain_diameter_m: float,
                    window_polygon_m: npt.ArrayLike, duration_s: float, rng: np.random.Generator,
                    half_window_s: float, diffusion_coefficient: float = DEFAULT_DIFFUSION_COEFFICIENT,
                    series_dt_s: float = 1.0 / 30.0, start_s: float = 0.0, mixing: Mixing = DEFAULT_MIXING
                    ) -> tuple[pd.DataFrame, dict[str, Any], AvalancheTransport]:
    """:func:`avalanche_transport`, then the experiment's metrics, as :func:`model.transport.direct_blend`.

    D = f gamma_dot d^2 with gamma_dot = ``shear_rate_1_s`` (the sliding layer's,
    :class:`model.regime.RegimeCriterion`). Returns (series with
    :data:`model.rtd.SERIES_COLUMNS`, info, transport); info holds
    :func:`model.rtd.blend_summary` (with the cycle time), ``dominant_period_s``, ``marker_fraction``,
    ``window_area_m2``, ``level_blend_time`` (:func:`model.transport.level_blend_time`) and
    ``surface_angle`` (:func:`sawtooth_summary`).
    """

    if not (diffusion_coefficient >= 0 and math.isfinite(diffusion_coefficient)):
        raise ValueError(f"diffusion_coefficient must be a finite number >= 0, got {diffusion_coefficient!r}")
    diffusivity = diffusion_coefficient * shear_rate_1_s * grain_diameter_m**2
    moved = avalanche_transport(markers, flow.geometry, omega_rad_s=flow.omega_rad_s, rest_angle_rad=rest_angle_rad,
                                failure_angle_rad=failure_angle_rad, avalanche_time_s=avalanche_time_s,
                                diffusivity_m2_s=diffusivity, window_polygon_m=window_polygon_m,
                                duration_s=duration_s, rng=rng, series_dt_s=series_dt_s, start_s=start_s,
                                mixing=mixing)
    counts = moved.counts
    series, info = window_series_summary(counts, marker_fraction=moved.marker_fraction,
                                         window_area_m2=moved.window_area_m2, omega_rad_s=flow.omega_rad_s,
                                         half_window_s=half_window_s, series_dt_s=series_dt_s)
    info["surface_angle"] = sawtooth_summary(counts, period_s=moved.period_s)
    info["avalanches"] = {"count": len(moved.avalanches), "period_s": moved.period_s,
                          "wedge_area_m2": moved.wedge.area_m2, "travel_m": moved.wedge.travel_m,
                          "diffusivity_m2_s": diffusivity, "mixing": mixing,
                          "mean_moved_weight_m2": float(moved.avalanches["moved_weight_m2"].mean())
                          if len(moved.avalanches) else 0.0}
    return series, info, moved


__all__ = [
    "COUNT_COLUMNS", "AVALANCHE_COLUMNS", "MIXING_CHOICES", "DEFAULT_MIXING", "Mixing", "Wedge", "wedge_geometry", "wedge_point",
    "exchange", "avalanche_step",
    "surface_angle_series", "AvalancheTransport", "avalanche_transport", "sawtooth_summary",
    "mean_surface_flow", "avalanche_blend", "InitialSlough", "initial_slough",
]
