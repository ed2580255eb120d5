"""Residence time, recycle and the simulated concentration series (chapter 2, eqs 2-88..2-90).

Pipeline: first crossing times of the finish line (from :mod:`model.advect`)
-> :func:`residence_time_distribution` (F(t), E(t) on a uniform grid)
-> :func:`recycle_concentration` (the batch drum as a continuous blender with
recycle, eq. 2-88) -> :func:`concentration_series` (running variance and RSD
from :mod:`blendvision.metrics`, the same code the experiment uses)
-> :func:`blend_summary` (blend times, peaks, cycle time).
:func:`direct_count_series` turns counts of tracers inside an analysis window
into the same series, as a cross-check of the recycle construction.

The finish line (figure 2-28) is the radial segment from the centre of the
plastic-elastic interface, perpendicular to the free surface, down to the
wall. Because the perpendicular bisector of a chord passes through the drum
axis, it is the ray from the axis through the middle of the free surface,
between radius ``h1 + delta(-an)`` and the drum radius.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import pandas as pd
from scipy import signal
from scipy.ndimage import gaussian_filter1d

from blendvision import defaults, metrics

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

#: Columns of the residence-time table: grid time (s), F(t) (eq. 2-89), E(t) (1/s, eq. 2-90).
RTD_COLUMNS = ("time_s", "F", "E")
#: Columns of a simulated concentration series (same meaning as the experiment's).
SERIES_COLUMNS = ("time_s", "concentration", "variance", "rsd")

#: Marker fraction of the experiments (5 % black sand, chapter 3).
DEFAULT_MARKER_FRACTION = defaults.MARKER_FRACTION
#: The absolute variance level the dissertation quotes ("a variance of less than 3 %").
DISSERTATION_VARIANCE_LEVEL = 0.03
#: Sampling of the simulated series: the camcorder's 30 frames per second.
DEFAULT_DT_S = defaults.SERIES_DT_S
#: The experiment's running window: +-300 frames at 30 fps.
DEFAULT_HALF_WINDOW_S = defaults.HALF_WINDOW_S


@dataclass(frozen=True)
class FinishLine:
    """The finish line of figure 2-28 as a radial segment in drum coordinates.

    ``direction`` is the unit vector from the drum axis through the middle of the
    free surface; the segment runs from ``inner_radius_m`` (the interface) to
    ``outer_radius_m`` (the wall). ``sense`` is +1 when the bed turns
    counter-clockwise (omega > 0), -1 otherwise: a tracer crosses when it passes
    the segment in the sense of the rotation.
    """

    direction: tuple[float, float]
    inner_radius_m: float
    outer_radius_m: float
    sense: int

    def __post_init__(self) -> None:
        norm = float(np.hypot(*self.direction))
        if not np.isclose(norm, 1.0, rtol=1e-9):
            raise ValueError(f"finish line direction must be a unit vector, got {self.direction}")
        if not 0.0 <= self.inner_radius_m < self.outer_radius_m:
            raise ValueError(
                "finish line needs 0 <= inner_radius_m < outer_radius_m, got "
                f"{self.inner_radius_m} and {self.outer_radius_m}"
            )
        if self.sense not in (1, -1):
            raise ValueError(f"finish line sense must be +1 or -1, got {self.sense}")

    def coordinates(self, x_m: FloatArray, y_m: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(along, across): distance along the line's ray and signed distance across it.

        ``across`` is positive on the downstream side (where the rotation carries
        a tracer after it crossed).
        """
        fx, fy = self.direction
        along = x_m * fx + y_m * fy
        across = self.sense * (fx * y_m - fy * x_m)
        return along, across


def finish_line(flow: Any) -> FinishLine:
    """Finish line of a :class:`model.flow.FlowField` (figure 2-28).

    The middle of the free surface is ``h1 * n`` in drum coordinates (``n`` the
    into-bed normal of :func:`model.bed.surface_axes`), so the line runs along
    ``n`` from the interface, ``flow.thickness(-an)`` below the surface, to the
    wall. Raises ValueError when the interface centre is not below the drum axis
    (``h1 + delta <= 0``, a drum more than about half full), where the
    construction does not give a radial segment.
    """
    from model.bed import surface_axes

    geometry = flow.geometry
    _, _, normal = surface_axes(geometry, epsilon_rad=flow.epsilon_rad, direction=flow_direction(flow))
    depth = float(np.asarray(flow.thickness(np.array([-geometry.an_m])), dtype=float).reshape(-1)[0])
    inner = geometry.h1_m + depth
    if not inner > 0:
        raise ValueError(
            f"finish line needs the interface centre below the drum axis (h1 + delta > 0), got "
            f"h1_m={geometry.h1_m:g} and delta={depth:g} m"
        )
    return FinishLine(
        direction=(float(normal[0]), float(normal[1])),
        inner_radius_m=inner,
        outer_radius_m=float(flow.radius_m),
        sense=1 if flow.omega_rad_s > 0 else -1,
    )


def flow_direction(flow: Any) -> Literal["ccw", "cw"]:
    """``"ccw"`` or ``"cw"`` from the sign of the flow field's angular velocity."""
    return "ccw" if flow.omega_rad_s > 0 else "cw"


def _check_crossings(crossing_time_s: npt.ArrayLike, weights: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    t = np.asarray(crossing_time_s, dtype=float).reshape(-1)
    w = np.asarray(weights, dtype=float).reshape(-1)
    if t.shape != w.shape:
        raise ValueError(f"crossing_time_s and weights differ in length: {t.size} vs {w.size}")
    if np.any(~np.isfinite(w)) or np.any(w < 0):
        raise ValueError("tracer weights must be finite and non-negative")
    crossed = np.isfinite(t)
    if np.any(t[crossed] < 0):
        raise ValueError("crossing times must be non-negative")
    if not np.any(crossed & (w > 0)):
        raise ValueError("no tracer crossed the finish line: cannot form a residence time distribution")
    return t[crossed], w[crossed]


def mean_residence_time(crossing_time_s: npt.ArrayLike, weights: npt.ArrayLike) -> float:
    """Weighted mean first-crossing time (s): the mean cycle time of the material.

    Tracers that never crossed (NaN) are left out.
    """
    t, w = _check_crossings(crossing_time_s, weights)
    return float(np.sum(w * t) / np.sum(w))


def residence_time_distribution(
    crossing_time_s: npt.ArrayLike,
    weights: npt.ArrayLike,
    *,
    dt_s: float = DEFAULT_DT_S,
    duration_s: float | None = None,
    smoothing_s: float = 0.0,
) -> pd.DataFrame:
    """F(t) and E(t) from first crossings of the finish line (eqs 2-89, 2-90).

    Parameters
    ----------
    crossing_time_s : (n,) array of float, s
        First crossing time of each tracer; NaN for tracers that never crossed
        (left out; the distribution is normalised over those that crossed).
    weights : (n,) array of float
        What each tracer represents (any unit; only ratios matter).
    dt_s : float
        Grid spacing, s. The grid is ``t_k = k * dt_s`` from 0.
    duration_s : float, optional
        Grid length; default the last crossing plus a margin of 10 bins and
        5 smoothing widths.
    smoothing_s : float
        Standard deviation (s) of a Gaussian applied to E; 0 = none.

    Returns
    -------
    DataFrame with columns :data:`RTD_COLUMNS`.

    Notes
    -----
    ``F(t_k)`` is the weighted fraction of tracers whose first crossing is at
    or before ``t_k`` (the discrete points of the cumulative graph). ``E`` is
    its centred difference, ``E(t_k) = [F(t_k + dt/2) - F(t_k - dt/2)] / dt``,
    i.e. a weighted histogram with bins centred on the grid nodes. Node-centred
    values matter for the recycle: a convolution of node samples does not shift
    in time, while bin-start samples would drift by dt/2 per cycle. The optional
    Gaussian smoothing keeps the integral of E (the grid margin keeps the tails
    on the grid). Where the dissertation joined the differentiated points by
    straight lines, the histogram plus smoothing does the same job without
    depending on the tracer ordering.
    """
    t, w = _check_crossings(crossing_time_s, weights)
    if not dt_s > 0:
        raise ValueError(f"dt_s must be positive, got {dt_s}")
    if smoothing_s < 0:
        raise ValueError(f"smoothing_s must be non-negative, got {smoothing_s}")
    total = float(np.sum(w))
    if duration_s is None:
        duration_s = float(t.max()) + 10 * dt_s + 5 * smoothing_s
    if not duration_s > 0:
        raise ValueError(f"duration_s must be positive, got {duration_s}")
    n = int(np.floor(duration_s / dt_s + 1e-9)) + 1
    grid = np.arange(n) * dt_s
    order = np.argsort(t, kind="stable")
    cum = np.concatenate([[0.0], np.cumsum(w[order])]) / total
    F = cum[np.searchsorted(t[order], grid, side="right")]
    edges = np.append(grid - dt_s / 2, grid[-1] + dt_s / 2)
    E = np.histogram(t, bins=edges, weights=w)[0] / (total * dt_s)
    if smoothing_s > 0:
        E = gaussian_filter1d(E, smoothing_s / dt_s, mode="constant", cval=0.0)
    lost = 1.0 - float(np.sum(E) * dt_s)
    if lost > 1e-4:  # the smoothing of crossings within 4 sigma of t = 0 also spills a little
        logger.warning("E(t) grid holds only %.6f of the crossings (duration_s too short, or the smoothing spills past t = 0 on a coarse dt_s)", 1 - lost)
    return pd.DataFrame({"time_s": grid, "F": F, "E": E}, columns=list(RTD_COLUMNS))


def recycle_concentration(
    rtd: pd.DataFrame,
    *,
    duration_s: float = 120.0,
    marker_fraction: float = DEFAULT_MARKER_FRACTION,
    mean_residence_time_s: float | None = None,
    tolerance: float = 1e-12,
    max_cycles: int = 100_000,
) -> pd.DataFrame:
    """Concentration at the finish line after a unit impulse of marker, eq. 2-88.

    ``c(t) = p * tbar * sum_{n>=1} E^{*n}(t)`` on the RTD grid from 0 to
    ``duration_s``, where ``E^{*n}`` is the n-fold convolution power of E
    (the n-th pass), ``p`` the marker fraction and ``tbar`` the mean residence
    time. Each pass carries the same marker mass ``p * tbar``; by the renewal
    theorem ``sum_n E^{*n} -> 1/tbar``, so ``c -> p``, the mixed level.

    Parameters
    ----------
    rtd : DataFrame with columns :data:`RTD_COLUMNS` on a uniform grid from 0.
    duration_s : float, s
    marker_fraction : float in (0, 1)
    mean_residence_time_s : float, optional
        Default: the mean of E on its grid, ``sum t E dt / sum E dt``.
    tolerance : float
        Stop adding passes once a pass holds less than this mass on the grid.
    max_cycles : int
        Safety limit on the number of passes.

    Returns
    -------
    DataFrame with columns ``time_s``, ``concentration``.

    Notes
    -----
    Each pass is the previous one convolved with E by
    :func:`scipy.signal.fftconvolve` (linear, zero-padded convolution) and cut
    to the grid. Cutting is exact because the convolution is causal: the values
    on ``[0, duration]`` depend only on E on ``[0, duration]``, and nothing
    wraps around as it would with repeated powers of one circular FFT.
    """
    t, E, dt = _rtd_grid(rtd)
    if not 0.0 < marker_fraction < 1.0:
        raise ValueError(f"marker_fraction must lie in (0, 1), got {marker_fraction}")
    if not duration_s > 0:
        raise ValueError(f"duration_s must be positive, got {duration_s}")
    if mean_residence_time_s is None:
        mean_residence_time_s = float(np.sum(t * E) / np.sum(E))
    if not mean_residence_time_s > 0:
        raise ValueError(f"mean_residence_time_s must be positive, got {mean_residence_time_s}")
    n = int(np.floor(duration_s / dt + 1e-9)) + 1
    kernel = np.zeros(n)
    m = min(n, E.size)
    kernel[:m] = E[:m]
    total = np.zeros(n)
    term = kernel.copy()
    for cycle in range(1, max_cycles + 1):  # noqa: B007 (the count is logged after the loop)
        total += term
        if np.sum(np.abs(term)) * dt < tolerance:
            break
        term = signal.fftconvolve(term, kernel)[:n] * dt
    else:
        logger.warning("recycle stopped after max_cycles=%d passes", max_cycles)
    logger.debug("recycle used %d passes over %.1f s", cycle, duration_s)
    c = marker_fraction * mean_residence_time_s * total
    return pd.DataFrame({"time_s": np.arange(n) * dt, "concentration": c})


def _rtd_grid(rtd: pd.DataFrame) -> tuple[FloatArray, FloatArray, float]:
    missing = [col for col in ("time_s", "E") if col not in rtd.columns]
    if missing:
        raise ValueError(f"rtd table lacks columns {missing}; expected {RTD_COLUMNS}")
    t = rtd["time_s"].to_numpy(dtype=float)
    E = rtd["E"].to_numpy(dtype=float)
    if t.size < 2:
        raise ValueError(f"rtd table needs at least 2 grid points, got {t.size}")
    dt = float(t[1] - t[0])
    if not dt > 0 or not np.allclose(np.diff(t), dt, rtol=1e-6, atol=0) or abs(t[0]) > 1e-9 * dt:
        raise ValueError("rtd time_s must be a uniform grid starting at 0")
    if not np.sum(E) > 0:
        raise ValueError("rtd E(t) is zero everywhere")
    return t, E, dt


def concentration_series(
    time_s: npt.ArrayLike, concentration: npt.ArrayLike, *, half_window: int
) -> pd.DataFrame:
    """Attach the running variance (eq. 3-1) and RSD from :mod:`blendvision.metrics`.

    Returns a DataFrame with columns :data:`SERIES_COLUMNS`; variance and RSD
    are NaN where the centred window is incomplete.
    """
    t = np.asarray(time_s, dtype=float)
    c = np.asarray(concentration, dtype=float)
    if t.size == 0:
        return pd.DataFrame({col: pd.Series(dtype=float) for col in SERIES_COLUMNS})
    return pd.DataFrame(
        {
            "time_s": t,
            "concentration": c,
            "variance": metrics.running_variance(c, half_window),
            "rsd": metrics.running_rsd(c, half_window),
        },
        columns=list(SERIES_COLUMNS),
    )


def half_window_samples(half_window_s: float, dt_s: float) -> int:
    """Samples on each side of the centre for a half window of ``half_window_s`` seconds."""
    if not half_window_s > 0:
        raise ValueError(f"half window must be positive, got {half_window_s} s")
    return max(1, int(round(half_window_s / dt_s)))


def direct_count_series(
    time_s: npt.ArrayLike, inside_weight: npt.ArrayLike, *, window_area_m2: float, half_window: int
) -> pd.DataFrame:
    """Concentration from tracers counted inside an analysis window (the cross-check).

    ``concentration = sum of the weights (areas, m^2) of the tracers inside / window area``,
    the simulated analogue of black pixels over window pixels. Meaningful for
    placements whose weights are marker areas (corner rectangle, tables).

    Returns a DataFrame with columns :data:`SERIES_COLUMNS`.
    """
    if not window_area_m2 > 0:
        raise ValueError(f"window_area_m2 must be positive, got {window_area_m2}")
    c = np.asarray(inside_weight, dtype=float) / window_area_m2
    return concentration_series(time_s, c, half_window=half_window)


def _criterion(name: str, threshold: float, t: npt.NDArray[np.float64], metric: npt.NDArray[np.float64],
               period_s: float | None) -> dict:
    time_s = metrics.blend_time(t, metric, threshold)
    return {
        "criterion": name,
        "threshold": threshold,
        "time_s": time_s,
        "revolutions": None if time_s is None or period_s is None else time_s / period_s,
        # already below the threshold when the first running window completes: an upper bound
        "at_first_window": metrics.blended_from_start(t, metric, time_s),
    }


def blend_summary(
    series: pd.DataFrame,
    *,
    marker_fraction: float = DEFAULT_MARKER_FRACTION,
    blend_fraction: float = metrics.DEFAULT_BLEND_FRACTION,
    rsd_limit: float = metrics.DEFAULT_RSD_LIMIT,
    absolute_variance: float = DISSERTATION_VARIANCE_LEVEL,
    period_s: float | None = None,
) -> dict[str, Any]:
    """Blend times, peaks and the cycle time of a series with :data:`SERIES_COLUMNS`.

    * ``blend_time``: running variance below ``blend_fraction * p(1-p)`` (the
      experiment's criterion, ``p`` = the marker fraction, the known mixed level);
    * ``rsd_blend_time``: running RSD below ``rsd_limit``;
    * ``absolute_variance_blend_time``: running variance below the fixed level
      ``absolute_variance`` (0.03, the number the dissertation quotes), with the
      concentration as a fraction;
    * ``percent_variance_blend_time``: the same 0.03 read as 3 %^2 with the
      concentration in percent, i.e. ``3e-4`` in fraction units;
    * ``peaks`` from :func:`blendvision.metrics.find_peaks`;
    * the cycle-time keys of :func:`blendvision.metrics.cycle_time_summary`: ``cycle_time_s``
      (the dominant period, :func:`blendvision.metrics.dominant_period`, the rule ``analyze``
      uses), ``cycle_time``, ``cycle_time_dominant_period``, and the apex spacing beside it
      as a diagnostic (``cycle_time_apex_s``, ``cycle_time_apex``).
    Revolutions are given when ``period_s`` (drum period) is.
    """
    t = series["time_s"].to_numpy(dtype=float)
    var = series["variance"].to_numpy(dtype=float)
    rsd = series["rsd"].to_numpy(dtype=float)
    var_threshold = metrics.blend_variance_threshold(marker_fraction, blend_fraction=blend_fraction)
    # "3 %" read with the concentration in percent: 3 %^2 = 3e-4 in fraction units.
    pct_threshold = absolute_variance * 100.0 * 1e-4
    c = series["concentration"].to_numpy(dtype=float)
    peaks = metrics.find_peaks(t, c)
    return {
        "blend_time": _criterion(
            f"running variance < {blend_fraction:g} * p(1-p), p = {marker_fraction:g}",
            var_threshold, t, var, period_s,
        ),
        "rsd_blend_time": _criterion(
            f"running RSD < {rsd_limit:g}", rsd_limit, t, rsd, period_s
        ),
        "absolute_variance_blend_time": _criterion(
            f"running variance < {absolute_variance:g} (concentration as a fraction)",
            absolute_variance, t, var, period_s,
        ),
        "percent_variance_blend_time": _criterion(
            f"running variance < {absolute_variance * 100:g} %^2 (concentration in percent) "
            f"= {pct_threshold:g} as a fraction",
            pct_threshold, t, var, period_s,
        ),
        "peaks": peaks,
        **metrics.cycle_time_summary(t, c, peaks, rpm=None if period_s is None else 60.0 / period_s),
        "mixed_level": metrics.mixed_level(c),
    }
