"""Tests of the three tracer placements of chapter 2."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose

from model import tracers
from model.bed import bed_geometry, drum_to_surface, in_bed
from model.params import EXPERIMENT_DRUM, Drum
from model.rtd import finish_line

GEOMETRY = bed_geometry(EXPERIMENT_DRUM)
EPSILON = math.radians(33.0)


@dataclass(frozen=True)
class ParabolaLayer:
    """Test stand-in for a FlowField: only what the placements use."""

    geometry: object
    epsilon_rad: float
    omega_rad_s: float
    radius_m: float
    delta0_m: float

    def thickness(self, x_s):
        an = self.geometry.an_m
        return self.delta0_m * (1 - ((np.asarray(x_s) + an) / an) ** 2)


@pytest.mark.parametrize("direction", ["ccw", "cw"])
def test_corner_rectangle_is_five_percent_of_the_bed_in_its_downhill_half(direction):
    # chapter 2: "starts at the center of the free surface and stretches a length of an to the
    # bottom of the pile" (the dissertation's figures have the surface's upper end on the left)
    rng = np.random.default_rng(1)
    table = tracers.corner_rectangle(20000, geometry=GEOMETRY, epsilon_rad=EPSILON, direction=direction, rng=rng)
    assert list(table.columns) == list(tracers.TRACER_COLUMNS)
    assert len(table) == 20000 and table["tracer"].is_unique
    assert_allclose(table["weight"].sum(), 0.05 * GEOMETRY.area_m2, rtol=1e-12)
    x, y = table["x_m"].to_numpy(), table["y_m"].to_numpy()
    assert in_bed(x, y, geometry=GEOMETRY, epsilon_rad=EPSILON, direction=direction).all()
    xs, ys = drum_to_surface(x, y, geometry=GEOMETRY, epsilon_rad=EPSILON, direction=direction)
    depth = tracers.corner_depth_m(GEOMETRY)
    assert xs.min() >= -2 * GEOMETRY.an_m and xs.max() <= -GEOMETRY.an_m and ys.max() <= depth
    # it fills the half: tracers reach both the middle and the lower end
    assert xs.max() > -1.02 * GEOMETRY.an_m and xs.min() < -1.9 * GEOMETRY.an_m
    # the upper end is on the right for ccw, on the left for cw: the markers are on the other side
    assert (np.sign(x.mean()) > 0) == (direction == "cw")
    # and below the axis's height on average (the surface descends to them)
    assert y.mean() < 0


def test_corner_depth_gives_the_requested_area_by_monte_carlo():
    depth = tracers.corner_depth_m(GEOMETRY, area_fraction=0.05)
    rng = np.random.default_rng(7)
    xs = rng.uniform(-GEOMETRY.an_m, 0, 400000)
    ys = rng.uniform(0, depth, 400000)
    inside = (xs + GEOMETRY.an_m) ** 2 + (ys + GEOMETRY.h1_m) ** 2 < GEOMETRY.radius_m**2
    area = inside.mean() * GEOMETRY.an_m * depth
    assert_allclose(area, 0.05 * GEOMETRY.area_m2, rtol=5e-3)


def test_corner_rectangle_is_reproducible_with_a_seed():
    kw = dict(geometry=GEOMETRY, epsilon_rad=EPSILON, direction="ccw")
    a = tracers.corner_rectangle(500, rng=np.random.default_rng(5), **kw)
    b = tracers.corner_rectangle(500, rng=np.random.default_rng(5), **kw)
    c = tracers.corner_rectangle(500, rng=np.random.default_rng(6), **kw)
    pd.testing.assert_frame_equal(a, b)
    assert not np.array_equal(a["x_m"], c["x_m"])
    assert len(tracers.corner_rectangle(0, rng=np.random.default_rng(5), **kw)) == 0


@pytest.mark.parametrize("fraction", [0.0, 0.5, 0.7])
def test_corner_rejects_impossible_fractions(fraction):
    with pytest.raises(ValueError, match="area_fraction"):
        tracers.corner_depth_m(GEOMETRY, area_fraction=fraction)


@pytest.mark.parametrize("n", [-1, 2.5])
def test_counts_must_be_whole(n):
    with pytest.raises(ValueError, match="n_tracers"):
        tracers.corner_rectangle(n, geometry=GEOMETRY, epsilon_rad=EPSILON, direction="ccw",
                                 rng=np.random.default_rng(0))


def test_eq_2_84_rings_have_equal_area():
    r0, r = 0.03, 0.0984
    radii = tracers.ring_radii(150, inner_radius_m=r0, outer_radius_m=r)
    rings = math.pi * np.diff(np.concatenate([[r0], radii]) ** 2)
    assert_allclose(rings, math.pi * (r * r - r0 * r0) / 150, rtol=1e-12)
    assert_allclose(radii[-1], r, rtol=1e-15)
    assert np.all(np.diff(radii) > 0)
    with pytest.raises(ValueError, match="inner_radius_m"):
        tracers.ring_radii(3, inner_radius_m=0.1, outer_radius_m=0.05)


@pytest.mark.parametrize("omega", [0.48, -0.48])
def test_vertical_strip_sits_just_downstream_of_the_finish_line_inside_the_bed(omega):
    flow = ParabolaLayer(GEOMETRY, EPSILON, omega, GEOMETRY.radius_m, 0.004)
    table = tracers.vertical_strip(300, flow=flow)
    line = finish_line(flow)
    x, y = table["x_m"].to_numpy(), table["y_m"].to_numpy()
    direction = "ccw" if omega > 0 else "cw"
    assert in_bed(x, y, geometry=GEOMETRY, epsilon_rad=EPSILON, direction=direction).all()
    along, across = line.coordinates(x, y)
    assert np.all(across > 0)  # downstream side: moving away from the line
    assert_allclose(across / along, math.tan(1e-3), rtol=1e-9)
    r = np.hypot(x, y)
    assert r.min() > GEOMETRY.h1_m + 0.004 and r.max() < GEOMETRY.radius_m
    assert_allclose(table["weight"], table["weight"].iloc[0], rtol=1e-10)
    assert_allclose(table["weight"].sum(), math.pi * (GEOMETRY.radius_m**2 - (GEOMETRY.h1_m + 0.004) ** 2))


def test_vertical_strip_rejects_a_bad_offset():
    flow = ParabolaLayer(GEOMETRY, EPSILON, 0.48, GEOMETRY.radius_m, 0.004)
    with pytest.raises(ValueError, match="offset_rad"):
        tracers.vertical_strip(10, flow=flow, offset_rad=0.0)


def test_from_table_round_trips_a_csv_and_keeps_ids(tmp_path):
    rng = np.random.default_rng(2)
    kw = dict(geometry=GEOMETRY, epsilon_rad=EPSILON, direction="ccw")
    table = tracers.corner_rectangle(50, rng=rng, **kw)
    table["tracer"] = np.arange(100, 150)
    path = tmp_path / "tracers.csv"
    table.to_csv(path, index=False)
    back = tracers.from_table(path, **kw)
    pd.testing.assert_frame_equal(back, table, check_exact=False, rtol=1e-12)
    numbered = tracers.from_table(table[["x_m", "y_m", "weight"]], **kw)
    assert numbered["tracer"].tolist() == list(range(50))


def test_from_table_accepts_points_on_the_boundary_within_rounding():
    kw = dict(geometry=GEOMETRY, epsilon_rad=0.0, direction="ccw")
    # the lower end of the surface chord, on both the wall and the surface
    table = pd.DataFrame({"x_m": [-GEOMETRY.an_m * (1 + 1e-12)], "y_m": [-GEOMETRY.h1_m], "weight": [1.0]})
    assert len(tracers.from_table(table, **kw)) == 1


@pytest.mark.parametrize(
    "frame, message",
    [
        (pd.DataFrame({"x_m": [0.0], "y_m": [-0.05]}), "lacks columns"),
        (pd.DataFrame({"x_m": [0.0], "y_m": [np.nan], "weight": [1.0]}), "finite"),
        (pd.DataFrame({"x_m": ["a"], "y_m": [-0.05], "weight": [1.0]}), "must be numbers"),
        (pd.DataFrame({"x_m": [0.0], "y_m": [-0.05], "weight": [-1.0]}), "non-negative"),
        (pd.DataFrame({"x_m": [0.0, 0.0], "y_m": [-0.05, 0.0], "weight": [1.0, 1.0]}), "1 tracer\\(s\\) outside"),
        (pd.DataFrame({"x_m": [0.0], "y_m": [-0.2], "weight": [1.0]}), "outside the bed"),
        (pd.DataFrame({"tracer": [1, 1], "x_m": [0.0, 0.0], "y_m": [-0.05, -0.06], "weight": [1.0, 1.0]}), "unique"),
    ],
)
def test_from_table_rejects_bad_tables(frame, message):
    with pytest.raises(ValueError, match=message):
        tracers.from_table(frame, geometry=GEOMETRY, epsilon_rad=0.0, direction="ccw")


def test_from_table_names_a_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.csv"):
        tracers.from_table(tmp_path / "nope.csv", geometry=GEOMETRY, epsilon_rad=0.0, direction="ccw")


def test_placements_scale_with_the_drum():
    small = bed_geometry(Drum(radius_m=0.05, length_m=0.1, fill_fraction=0.3))
    table = tracers.corner_rectangle(100, geometry=small, epsilon_rad=0.5, direction="ccw",
                                     rng=np.random.default_rng(0))
    assert np.hypot(table["x_m"], table["y_m"]).max() <= 0.05


def test_finish_sector_holds_the_marker_fraction_downstream_of_the_line():
    flow = ParabolaLayer(GEOMETRY, EPSILON, 0.48, GEOMETRY.radius_m, 0.004)
    table = tracers.finish_sector(5000, flow=flow, rng=np.random.default_rng(0))
    line = finish_line(flow)
    x, y = table["x_m"].to_numpy(), table["y_m"].to_numpy()
    assert_allclose(table["weight"].sum(), 0.05 * GEOMETRY.area_m2)
    assert in_bed(x, y, geometry=GEOMETRY, epsilon_rad=EPSILON, direction="ccw").all()
    _, across = line.coordinates(x, y)
    assert np.all(across > 0)
    r = np.hypot(x, y)
    assert r.min() >= line.inner_radius_m and r.max() <= line.outer_radius_m
    # the sector's angle makes its area the marker area
    theta = np.unwrap(np.arctan2(y, x))
    width = theta.max() - theta.min()
    assert_allclose(width * (line.outer_radius_m**2 - line.inner_radius_m**2) / 2, 0.05 * GEOMETRY.area_m2, rtol=2e-3)
    with pytest.raises(ValueError, match="area_fraction"):
        tracers.finish_sector(10, flow=flow, rng=np.random.default_rng(0), area_fraction=0.6)
