"""Tests of model.avalanche: Metcalfe's wedge exchange, area conservation, the sawtooth, the transport."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose

from model import avalanche
from model.bed import bed_geometry, in_bed
from model.params import Drum

R = 0.1


def _geometry(fill: float):
    return bed_geometry(Drum(radius_m=R, length_m=0.3, fill_fraction=fill))


def _uniform_in(mask_fn, n, rng):
    pts = rng.uniform(-R, R, size=(4 * n, 2))
    keep = pts[mask_fn(pts[:, 0], pts[:, 1])]
    return keep[:n]


def test_half_full_wedge_is_a_sector_moved_by_a_rotation_about_the_centre():
    """Metcalfe et al. (1995): at half fill the wedge between the two surfaces goes to the opposite side."""
    ts, tf = math.radians(30.0), math.radians(42.0)
    wedge = avalanche.wedge_geometry(_geometry(0.5), rest_angle_rad=ts, failure_angle_rad=tf)
    assert_allclose(wedge.pivot_m, [0.0, 0.0], atol=1e-15)
    assert_allclose(wedge.area_m2, 0.5 * R * R * (tf - ts), rtol=1e-6)  # a sector of angle dtheta
    arm = 2.0 * R * math.sin(0.5 * (tf - ts)) / (1.5 * (tf - ts))   # centroid of a sector from its apex
    assert_allclose(wedge.travel_m, 2.0 * arm, rtol=1e-5)
    rng = np.random.default_rng(1)
    pts = _uniform_in(wedge.in_upper, 5000, rng)
    x, y = avalanche.exchange(pts[:, 0], pts[:, 1], wedge)
    assert_allclose(np.column_stack([x, y]), -pts, atol=1e-9)      # rotated by pi about the axis
    assert wedge.in_lower(x * (1 - 1e-9), y * (1 - 1e-9)).all()


@pytest.mark.parametrize("fill", [1.0 / 3.0, 0.25, 0.6])
def test_exchange_preserves_area_and_lands_in_the_lower_wedge(fill):
    geometry = _geometry(fill)
    wedge = avalanche.wedge_geometry(geometry, rest_angle_rad=math.radians(31.0), failure_angle_rad=math.radians(55.0))
    # the wedges' areas from the bed segments: both chords cut off the same area, so U and L match
    rng = np.random.default_rng(2)
    cloud = rng.uniform(-R, R, size=(400_000, 2))
    box = (2 * R) ** 2 / cloud.shape[0]
    for mask in (wedge.in_upper, wedge.in_lower):
        assert_allclose(mask(cloud[:, 0], cloud[:, 1]).sum() * box, wedge.area_m2, rtol=0.02)
    pts = _uniform_in(wedge.in_upper, 2000, rng)
    # Jacobian determinant of the map = 1 (area preserving), by central differences
    h = 1e-7
    xp, yp = avalanche.exchange(pts[:, 0] + h, pts[:, 1], wedge)
    xm, ym = avalanche.exchange(pts[:, 0] - h, pts[:, 1], wedge)
    xq, yq = avalanche.exchange(pts[:, 0], pts[:, 1] + h, wedge)
    xr, yr = avalanche.exchange(pts[:, 0], pts[:, 1] - h, wedge)
    det = ((xp - xm) * (yq - yr) - (xq - xr) * (yp - ym)) / (4 * h * h)
    assert_allclose(np.median(det), 1.0, rtol=2e-3)
    assert np.mean(np.abs(det - 1.0) < 0.01) > 0.97
    x, y = avalanche.exchange(pts[:, 0], pts[:, 1], wedge)
    shrink = 1 - 1e-9
    assert wedge.in_lower(x * shrink + wedge.pivot_m[0] * (1 - shrink), y * shrink + wedge.pivot_m[1] * (1 - shrink)
                          ).mean() > 0.999


@pytest.mark.parametrize("mixing", avalanche.MIXING_CHOICES)
@pytest.mark.parametrize("direction", ["ccw", "cw"])
def test_an_avalanche_keeps_a_uniform_bed_uniform_and_inside_the_new_bed(mixing, direction):
    geometry = _geometry(1.0 / 3.0)
    ts, tf = math.radians(31.0), math.radians(58.0)
    wedge = avalanche.wedge_geometry(geometry, rest_angle_rad=ts, failure_angle_rad=tf)
    rng = np.random.default_rng(3)
    pts = _uniform_in(lambda x, y: in_bed(x, y, geometry=geometry, epsilon_rad=tf, direction=direction), 60_000, rng)
    x, y, moved = avalanche.avalanche_step(pts[:, 0], pts[:, 1], wedge, direction=direction,
                                           diffusivity_m2_s=2e-7, avalanche_time_s=0.35, rng=rng, mixing=mixing)
    assert x.shape == pts[:, 0].shape                                  # no tracer lost or created
    assert in_bed(x, y, geometry=geometry, epsilon_rad=ts, direction=direction).mean() > 0.9995
    share = wedge.area_m2 / geometry.area_m2
    assert abs(moved.mean() - share) < 4 * math.sqrt(share * (1 - share) / moved.size)
    mirror = 1.0 if direction == "ccw" else -1.0
    in_l = wedge.in_lower(mirror * x, y)
    assert abs(in_l.mean() - share) < 4 * math.sqrt(share * (1 - share) / moved.size)
    # within L, the near and far halves (by area, G < 1/2) hold equal shares
    g = np.interp(np.mod(np.arctan2(y[in_l] - wedge.pivot_m[1], mirror * x[in_l] - wedge.pivot_m[0])
                         - ts - math.pi, 2 * math.pi), wedge.psi_rad, wedge.g_lower)
    assert abs((g < 0.5).mean() - 0.5) < 4 * math.sqrt(0.25 / g.size)


def test_sawtooth_period_and_extremes():
    ts, tf, w, t_av = math.radians(31.7), math.radians(58.1), 0.48, 0.35
    t = np.linspace(0.0, 10.0, 100_001)
    a = avalanche.surface_angle_series(t, omega_rad_s=-w, rest_angle_rad=ts, failure_angle_rad=tf, avalanche_time_s=t_av)
    period = (tf - ts) / w
    assert_allclose(a.max(), tf, atol=1e-6)
    assert_allclose(a.min(), ts + w * t_av, atol=2e-4)
    falling = np.diff(a) < 0
    starts = t[:-1][falling & ~np.r_[False, falling[:-1]]]
    assert starts.size == int(10.0 // period) + 1
    assert_allclose(np.diff(starts), period, atol=1e-3)
    with pytest.raises(ValueError, match="avalanching regime"):
        avalanche.surface_angle_series(t, omega_rad_s=w, rest_angle_rad=ts, failure_angle_rad=tf,
                                       avalanche_time_s=2 * period)


@pytest.mark.parametrize("mixing", avalanche.MIXING_CHOICES)
def test_transport_conserves_tracer_area_and_an_all_marker_bed_reads_one(mixing):
    geometry = _geometry(1.0 / 3.0)
    ts, tf = math.radians(31.0), math.radians(50.0)
    rng = np.random.default_rng(4)
    pts = _uniform_in(lambda x, y: in_bed(x, y, geometry=geometry, epsilon_rad=tf, direction="ccw"), 20_000, rng)
    markers = pd.DataFrame({"x_m": pts[:, 0], "y_m": pts[:, 1], "weight": geometry.area_m2 / len(pts)})
    window = np.array([[0.0, -0.09], [0.05, -0.09], [0.05, -0.05], [0.0, -0.05]])
    res = avalanche.avalanche_transport(markers, geometry, omega_rad_s=0.5, rest_angle_rad=ts, failure_angle_rad=tf,
                                        avalanche_time_s=0.3, diffusivity_m2_s=1e-7, window_polygon_m=window,
                                        duration_s=6.0, rng=rng, mixing=mixing)
    assert_allclose(res.marker_fraction, 1.0)
    # the whole bed is marker: the concentration is one at every moment (moving surface included)
    assert_allclose(res.counts["concentration"].to_numpy(), 1.0, atol=0.05)
    # a window the surface sweeps through: its area in the bed changes, the concentration does not
    sweep = np.array([[0.06, -0.01], [0.08, -0.01], [0.08, 0.03], [0.06, 0.03]])
    swept = avalanche.avalanche_transport(markers, geometry, omega_rad_s=0.5, rest_angle_rad=ts, failure_angle_rad=tf,
                                          avalanche_time_s=0.3, diffusivity_m2_s=1e-7, window_polygon_m=sweep,
                                          duration_s=3.0, rng=rng, mixing=mixing)
    area = swept.counts["window_bed_area_m2"].to_numpy()
    assert area.max() > 1.5 * area.min()
    c = swept.counts["concentration"].to_numpy()
    assert abs(c.mean() - 1.0) < 0.03 and np.all(np.abs(c - 1.0) < 0.2)
    assert len(res.avalanches) == int(6.0 // res.period_s) + 1
    assert_allclose(res.period_s, (tf - ts) / 0.5)
    # after the run every tracer is in the bed the tracers define at that moment
    t_end = res.counts["time_s"].iloc[-1]
    angle = ts + 0.5 * math.fmod(t_end, res.period_s)
    assert in_bed(res.x_m, res.y_m, geometry=geometry, epsilon_rad=angle, direction="ccw").mean() > 0.999


def test_bad_arguments_raise():
    geometry = _geometry(1.0 / 3.0)
    with pytest.raises(ValueError, match="rest angle < failure angle"):
        avalanche.wedge_geometry(geometry, rest_angle_rad=0.6, failure_angle_rad=0.5)
    with pytest.raises(ValueError, match="do not cross"):
        avalanche.wedge_geometry(_geometry(0.02), rest_angle_rad=0.05, failure_angle_rad=1.5)
    wedge = avalanche.wedge_geometry(geometry, rest_angle_rad=0.5, failure_angle_rad=0.9)
    with pytest.raises(ValueError, match="mixing"):
        avalanche.avalanche_step([0.0], [-0.09], wedge, direction="ccw", diffusivity_m2_s=0.0, avalanche_time_s=0.1,
                                 rng=np.random.default_rng(0), mixing="stir")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=">= 0"):
        avalanche.avalanche_step([0.0], [-0.09], wedge, direction="ccw", diffusivity_m2_s=-1.0, avalanche_time_s=0.1,
                                 rng=np.random.default_rng(0))
    markers = pd.DataFrame({"x_m": [0.0], "y_m": [-0.09], "weight": [1e-4]})
    kw = dict(omega_rad_s=0.5, rest_angle_rad=0.5, failure_angle_rad=0.9, avalanche_time_s=0.1,
              diffusivity_m2_s=0.0, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="duration_s"):
        avalanche.avalanche_transport(markers, geometry, window_polygon_m=[[0, -0.09], [0.01, -0.09], [0, -0.08]],
                                      duration_s=0.0, **kw)
    with pytest.raises(ValueError, match="leaves the bed"):
        avalanche.avalanche_transport(markers, geometry, window_polygon_m=[[-0.06, 0.04], [-0.05, 0.04], [-0.06, 0.05]],
                                      duration_s=1.0, **kw)


@pytest.mark.parametrize("direction", ["ccw", "cw"])
def test_initial_slough_buries_the_downhill_markers_by_the_deposit_and_turns_back_to_failure(direction):
    """The start-up slough: U fills L, then the rigid turn by theta_f - theta_s. A marker on the downhill
    side, below the failure chord, does not move in the avalanche, so after the turn its depth under the
    (again failure-angle) surface is its depth under the rest chord: deeper by the deposit's thickness."""
    from model.bed import drum_to_surface

    geometry = _geometry(1.0 / 3.0)
    ts, tf = math.radians(31.0), math.radians(41.0)
    omega = 0.48 if direction == "ccw" else -0.48
    rng = np.random.default_rng(3)
    pts = _uniform_in(lambda x, y: in_bed(x, y, geometry=geometry, epsilon_rad=tf, direction=direction), 6000, rng)
    markers = pd.DataFrame({"tracer": np.arange(len(pts)), "x_m": pts[:, 0], "y_m": pts[:, 1],
                            "weight": np.full(len(pts), 1e-6)})
    result = avalanche.initial_slough(markers, geometry, omega_rad_s=omega, rest_angle_rad=ts, failure_angle_rad=tf,
                                      rng=np.random.default_rng(4))
    after = result.markers
    assert_allclose(after["weight"], markers["weight"])                     # tracer area is kept
    assert_allclose(math.degrees(result.turn_rad), math.copysign(10.0, omega), rtol=1e-9)
    x1, y1 = after["x_m"].to_numpy(), after["y_m"].to_numpy()
    assert in_bed(x1, y1, geometry=geometry, epsilon_rad=tf, direction=direction).all()
    # U is the share of the bed between the chords on the uphill side
    assert_allclose(result.moved_share, result.wedge.area_m2 / geometry.area_m2, rtol=0.05)
    # unmoved markers: depth under the surface after = depth under the rest chord before
    xs_f, ys_f = drum_to_surface(pts[:, 0], pts[:, 1], geometry=geometry, epsilon_rad=tf, direction=direction)
    _, ys_s = drum_to_surface(pts[:, 0], pts[:, 1], geometry=geometry, epsilon_rad=ts, direction=direction)
    _, ys_after = drum_to_surface(x1, y1, geometry=geometry, epsilon_rad=tf, direction=direction)
    mirror = 1.0 if direction == "ccw" else -1.0
    moved = avalanche.Wedge.in_upper(result.wedge, mirror * pts[:, 0], pts[:, 1])
    assert_allclose(ys_after[~moved], ys_s[~moved], atol=1e-12)
    # the markers just under the surface on the downhill side are now under the deposit: deeper by the
    # distance between the chords there, (distance from the crossing) * sin(dtheta) to first order
    offset = xs_f + geometry.an_m + geometry.h1_m * math.tan(0.5 * (tf - ts))   # along the chord from the crossing
    shallow = ~moved & (ys_f < 0.003) & (offset < -0.02)
    assert shallow.sum() > 50
    assert (ys_after[shallow] > ys_f[shallow]).all()
    assert_allclose(ys_after[shallow] - ys_f[shallow], -offset[shallow] * math.sin(tf - ts), atol=0.0015)
    downhill = ~moved & (offset < 0)
    assert_allclose(result.buried_share, (~moved & (ys_s > ys_f)).mean(), atol=1e-12)
    # the moved ones land in L (above the failure chord on the downhill side), then turn with the bed
    assert (ys_after[moved] < ys_after[downhill].max()).all()


def test_initial_slough_without_cohesion_changes_nothing():
    geometry = _geometry(1.0 / 3.0)
    markers = pd.DataFrame({"tracer": [0, 1], "x_m": [0.0, -0.02], "y_m": [-0.09, -0.05], "weight": [1e-6, 1e-6]})
    result = avalanche.initial_slough(markers, geometry, omega_rad_s=0.48, rest_angle_rad=math.radians(31.0),
                                      failure_angle_rad=math.radians(31.0), rng=np.random.default_rng(0))
    assert result.wedge is None and result.turn_rad == 0.0 and result.to_json()["applied"] is False
    pd.testing.assert_frame_equal(result.markers, markers)
