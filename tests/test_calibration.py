"""Calibration: tables 4-1/4-2 of the dissertation, exact round trips, fits, files, errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from blendvision.calibration import (
    Calibration,
    calibration_from_json,
    fit_calibration,
    from_bed_reference,
    load_calibration,
    save_calibration,
)
from model.bed import beta0_from_fill

# The simulation's bed behind tables 4-1/4-2, in the tables' x_c unit: an = 0.15
# (from table 4-1: (640 - 40) / 4000 = (621 - 48) / 3820 = 0.15) and h1 = 0.04,
# so r = hypot(an, h1) = 0.15524 (Eq. 4-1 with beta0 = atan(an / h1)).
AN = 0.15
H1 = 0.04
BETA0 = math.atan2(AN, H1)
R = math.hypot(AN, H1)

# oil %: corner x', bottom (x', y'), printed x' = a x_c + b, printed y' = c y_c + d
TABLES = {
    "0.27": (40, (640, 31), (-4000, 640), (4000, 642)),
    "0.15": (48, (621, 46), (-3820, 621), (3819, 639)),
    "0.10": (46, (648, 24), (-4013, 648), (4013, 647)),
}


def _table_calibration(oil: str) -> Calibration:
    corner_x, bottom, _, _ = TABLES[oil]
    return from_bed_reference(corner_x, bottom, an_m=AN, beta0_rad=BETA0)


@pytest.mark.parametrize("oil", sorted(TABLES))
def test_table_4_1_horizontal_equation(oil):
    a, b, _, _ = _table_calibration(oil).axis_equations()
    printed_a, printed_b = TABLES[oil][2]
    # coefficients to the printed whole numbers
    assert_allclose([a, b], [printed_a, printed_b], atol=0.5)
    # and the printed equation agrees with ours within half a pixel over 0 <= x_c <= an
    xc = np.linspace(0.0, AN, 11)
    assert_allclose(a * xc + b, printed_a * xc + printed_b, atol=0.5)


@pytest.mark.parametrize("oil", ["0.15", "0.10"])
def test_table_4_2_vertical_equation(oil):
    cal = _table_calibration(oil)
    _, _, c, d = cal.axis_equations()
    printed_c, printed_d = TABLES[oil][3]
    bottom_y = TABLES[oil][1][1]
    assert round(d) == printed_d  # the drum centre, the third reference point
    # the dissertation divided the whole-pixel centre-to-bottom distance by r (and truncated)
    assert int((round(d) - bottom_y) / cal.drum_radius_m) == printed_c
    yc = np.linspace(-cal.drum_radius_m, 0.0, 11)
    assert_allclose(c * yc + d, printed_c * yc + printed_d, atol=0.5)
    # Eq. 4-1 fixes one scale for both axes
    assert_allclose(c, -cal.axis_equations()[0], rtol=1e-12)


def test_tables_give_one_bed_for_the_two_consistent_rows():
    # sin(beta0) = an_px / r_px from each row's own printed numbers
    sines = [(xb - xc) / (TABLES[o][3][1] - yb) for o in ("0.15", "0.10") for xc, (xb, yb) in [TABLES[o][:2]]]
    assert_allclose(sines, AN / R, rtol=2e-4)
    # ... a bed of about one third fill, as in the experiments
    fill = (BETA0 - math.sin(BETA0) * math.cos(BETA0)) / math.pi
    assert_allclose(fill, 1.0 / 3.0, atol=0.005)


def test_table_4_2_027_printed_intercept_contradicts_its_slope():
    cal = _table_calibration("0.27")
    _, _, c, d = cal.axis_equations()
    printed_c, printed_d = TABLES["0.27"][3]
    assert round(c) == printed_c  # the slope is reproduced
    # ours puts the drum bottom (y_c = -r) on its reference row y' = 31 ...
    assert_allclose(c * -cal.drum_radius_m + d, 31.0, atol=1e-9)
    assert round(d) == 652
    # ... the printed 4000 y_c + 642 puts it 10 px away: 642 is a misprint of 652
    assert abs(printed_c * -cal.drum_radius_m + printed_d - 31.0) > 9.0


def _true_similarity(theta: float, px_per_m: float, centre_px, *, mirrored: bool) -> Calibration:
    """Drum -> pixel: rotate by theta, scale, flip y (unless mirrored), shift to centre."""
    c, s = math.cos(theta), math.sin(theta)
    flip = np.diag([1.0, 1.0 if mirrored else -1.0])
    to_px = flip @ (px_per_m * np.array([[c, -s], [s, c]]))
    a = np.linalg.inv(to_px)
    t = -a @ np.asarray(centre_px, dtype=float)
    return Calibration(matrix_px_to_m=tuple(tuple(row) for row in np.column_stack([a, t])), drum_radius_m=0.1)


@pytest.mark.parametrize("mirrored", [False, True])
@pytest.mark.parametrize("theta", [0.0, 0.3, math.pi])
def test_similarity_from_two_points_recovers_the_map(theta, mirrored):
    truth = _true_similarity(theta, 3000.0, (400.5, 130.0), mirrored=mirrored)
    pts_m = np.array([[0.05, -0.08], [-0.07, 0.02]])
    pts_px = np.column_stack(truth.to_pixel(pts_m[:, 0], pts_m[:, 1]))
    cal = fit_calibration(pts_px, pts_m, drum_radius_m=0.1, mirrored=mirrored)
    assert_allclose(np.asarray(cal.matrix_px_to_m), np.asarray(truth.matrix_px_to_m), rtol=1e-9, atol=1e-12)
    assert cal.mirrored is mirrored
    assert_allclose(cal.rms_residual_px, 0.0, atol=1e-9)
    assert_allclose(cal.centre_px, (400.5, 130.0), atol=1e-8)


def test_least_squares_residual_measures_the_pixel_noise():
    rng = np.random.default_rng(1)
    truth = _true_similarity(0.1, 2500.0, (300.0, 200.0), mirrored=False)
    pts_m = rng.uniform(-0.08, 0.08, size=(400, 2))
    clean = np.column_stack(truth.to_pixel(pts_m[:, 0], pts_m[:, 1]))
    sigma = 0.5
    cal = fit_calibration(clean + rng.normal(0, sigma, clean.shape), pts_m, drum_radius_m=0.1)
    assert_allclose(cal.rms_residual_px, sigma * math.sqrt(2.0), rtol=0.1)
    assert_allclose(np.asarray(cal.matrix_px_to_m), np.asarray(truth.matrix_px_to_m), rtol=0.01, atol=1e-5)


def test_wrong_handedness_shows_in_the_residual():
    truth = _true_similarity(0.2, 2000.0, (320.0, 240.0), mirrored=True)
    pts_m = np.array([[0.05, -0.08], [-0.07, 0.02], [0.0, 0.09]])
    pts_px = np.column_stack(truth.to_pixel(pts_m[:, 0], pts_m[:, 1]))
    assert fit_calibration(pts_px, pts_m, drum_radius_m=0.1, mirrored=True).rms_residual_px < 1e-8
    assert fit_calibration(pts_px, pts_m, drum_radius_m=0.1, mirrored=False).rms_residual_px > 50.0


def test_affine_recovers_non_square_pixels():
    # DV pixels are not square: 0.9 m-per-px ratio between axes, plus an inversion
    a = np.array([[-1 / 3000.0, 0.0], [0.0, 1 / 2700.0]])
    t = np.array([0.2, -0.05])
    pts_px = np.array([[10.0, 20.0], [700.0, 30.0], [350.0, 470.0], [600.0, 400.0]])
    pts_m = pts_px @ a.T + t
    cal = fit_calibration(pts_px, pts_m, drum_radius_m=0.1, model="affine")
    assert_allclose(np.asarray(cal.matrix_px_to_m), np.column_stack([a, t]), rtol=1e-9, atol=1e-12)
    assert_allclose(cal.rms_residual_px, 0.0, atol=1e-8)


@pytest.mark.parametrize("make", ["similarity", "affine", "bed"])
def test_round_trip_pixel_drum_pixel_is_exact(make):
    if make == "bed":
        cal = _table_calibration("0.15")
    else:
        pts_px = [[12.0, 400.0], [700.0, 33.0], [350.0, 250.0]]
        pts_m = [[-0.09, -0.02], [0.08, 0.05], [0.01, 0.001]]
        cal = fit_calibration(pts_px, pts_m, drum_radius_m=0.1, model=make)
    rng = np.random.default_rng(0)
    x, y = rng.uniform(0, 720, 1000), rng.uniform(0, 480, 1000)
    xm, ym = cal.to_drum(x, y)
    x2, y2 = cal.to_pixel(xm, ym)
    assert_allclose(x2, x, rtol=1e-13, atol=1e-10)
    assert_allclose(y2, y, rtol=1e-13, atol=1e-10)
    # and drum -> pixel -> drum
    xm2, ym2 = cal.to_drum(*cal.to_pixel(xm, ym))
    assert_allclose(np.hypot(xm2 - xm, ym2 - ym), 0.0, atol=1e-14)


def test_transforms_do_not_mutate_inputs():
    cal = _table_calibration("0.10")
    x = np.array([1.0, 2.0])
    y = np.array([3.0, 4.0])
    cal.to_drum(x, y)
    cal.to_pixel(x, y)
    assert_allclose(x, [1.0, 2.0])
    assert_allclose(y, [3.0, 4.0])


def test_bed_reference_with_a_tilted_surface_recovers_an_upright_camera():
    r, fill, eps = 0.0984, 1.0 / 3.0, math.radians(38.0)
    beta0 = beta0_from_fill(fill)
    truth = _true_similarity(0.0, 6000.0, (100.0, -300.0), mirrored=False)
    corner = truth.to_pixel(r * math.sin(beta0 + eps), -r * math.cos(beta0 + eps))
    bottom = truth.to_pixel(0.0, -r)
    cal = from_bed_reference(float(corner[0]), (float(bottom[0]), float(bottom[1])),
                             an_m=r * math.sin(beta0), beta0_rad=beta0, surface_angle_rad=eps,
                             corner_y_px=float(corner[1]))
    assert_allclose(np.asarray(cal.matrix_px_to_m), np.asarray(truth.matrix_px_to_m), rtol=1e-9, atol=1e-12)
    assert_allclose(cal.drum_radius_m, r, rtol=1e-12)
    assert_allclose(cal.rms_residual_px, 0.0, atol=1e-8)
    # a corner row 3 px off the circle shows as the residual (rms over the two points)
    off = from_bed_reference(float(corner[0]), (float(bottom[0]), float(bottom[1])),
                             an_m=r * math.sin(beta0), beta0_rad=beta0, surface_angle_rad=eps,
                             corner_y_px=float(corner[1]) + 3.0)
    assert_allclose(off.rms_residual_px, 3.0 / math.sqrt(2.0), rtol=1e-9)


def test_bed_reference_on_the_surface_s_lower_end_of_an_inverted_camera():
    """Chapter 4's camera: inverted (180 deg), looking at the corner where the surface's LOWER end
    meets the wall. A surface falling to the right (negative angle) puts that corner right of the
    bottom at beta0 - |eps|; the map is recovered exactly, and reading the same pixel as the upper
    end (positive angle) gives another scale."""
    r, fill, eps = 0.0984, 1.0 / 3.0, math.radians(-41.0)
    beta0 = beta0_from_fill(fill)
    truth = _true_similarity(math.pi, 4000.0, (650.0, 30.0), mirrored=False)  # inverted, 4000 px/m
    corner = truth.to_pixel(r * math.sin(beta0 + eps), -r * math.cos(beta0 + eps))
    bottom = truth.to_pixel(0.0, -r)
    assert corner[0] < bottom[0]  # inverted: the right-hand corner shows left of the bottom
    args = (float(corner[0]), (float(bottom[0]), float(bottom[1])))
    cal = from_bed_reference(*args, an_m=r * math.sin(beta0), beta0_rad=beta0, surface_angle_rad=eps,
                             corner_y_px=float(corner[1]))
    assert_allclose(np.asarray(cal.matrix_px_to_m), np.asarray(truth.matrix_px_to_m), rtol=1e-9, atol=1e-12)
    assert_allclose(cal.rms_residual_px, 0.0, atol=1e-8)
    upper = from_bed_reference(*args, an_m=r * math.sin(beta0), beta0_rad=beta0, surface_angle_rad=-eps)
    assert upper.px_per_m == pytest.approx(4000.0 * math.sin(beta0 + eps) / math.sin(beta0 - eps))


def test_drum_mask_area_and_outline():
    cal = _true_similarity(0.4, 1000.0, (330.0, 200.0), mirrored=False)  # r = 100 px
    mask = cal.drum_mask((640, 400))
    assert mask.shape == (400, 640)
    assert abs(int(mask.sum()) - math.pi * 100.0**2) < 2 * math.pi * 100.0  # within the perimeter
    outline = cal.drum_outline_px(73)
    assert_allclose(np.hypot(outline[:, 0] - 330.0, outline[:, 1] - 200.0), 100.0, rtol=1e-12)
    cal.check_frame((640, 400))  # no error: the drum is on the frame


def test_drum_off_the_frame_is_an_error():
    cal = _true_similarity(0.0, 1000.0, (2000.0, 200.0), mirrored=False)
    with pytest.raises(ValueError, match="entirely off the 640x400 frame"):
        cal.check_frame((640, 400))
    with pytest.raises(ValueError, match="frame_size"):
        cal.drum_mask((640,))


def test_axis_equations_need_an_axis_aligned_map():
    with pytest.raises(ValueError, match="rotates or shears"):
        _true_similarity(0.3, 1000.0, (0.0, 0.0), mirrored=False).axis_equations()


def test_json_round_trip(tmp_path):
    cal = from_bed_reference(48, (621, 46), an_m=AN, beta0_rad=BETA0, frame_size=(720, 480),
                             flip="both", corner_y_px=500.0)
    path = save_calibration(cal, tmp_path / "calibration.json")
    back = load_calibration(path)
    assert back == cal
    data = json.loads(path.read_text())
    assert data["model"] == "bed-reference" and data["flip"] == "both"
    assert_allclose(data["px_per_m"], 3820.0, rtol=1e-12)
    fitted = fit_calibration([[1, 2], [300, 40], [20, 400]], [[0, 0], [0.1, 0.01], [0.0, -0.1]],
                             drum_radius_m=0.1, model="affine", frame_size=(640, 480))
    assert calibration_from_json(json.loads(json.dumps(fitted.to_json()))) == fitted


def test_load_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_calibration(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_calibration(bad)
    bad.write_text(json.dumps({"drum_radius_m": 0.1}))
    with pytest.raises(ValueError, match="lacks matrix_px_to_m"):
        load_calibration(bad)
    with pytest.raises(ValueError, match="JSON object"):
        calibration_from_json([1, 2])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="frame_size must hold 2 items"):
        calibration_from_json({"matrix_px_to_m": [[1, 0, 0], [0, 1, 0]], "drum_radius_m": 0.1,
                               "frame_size": [640]})


def test_coincident_reference_points_are_rejected():
    with pytest.raises(ValueError, match="pixel reference points 0 and 1 coincide"):
        fit_calibration([[100, 100], [100, 100]], [[0, 0], [0.1, 0]], drum_radius_m=0.1)
    with pytest.raises(ValueError, match="drum reference points 0 and 2 coincide"):
        fit_calibration([[100, 100], [200, 100], [5, 9]], [[0, 0], [0.1, 0], [0, 0]], drum_radius_m=0.1)
    with pytest.raises(ValueError, match="horizontally apart"):
        from_bed_reference(640, (640, 31), an_m=AN, beta0_rad=BETA0)


def test_collinear_points_are_rejected_for_affine():
    with pytest.raises(ValueError, match="pixel reference points are collinear"):
        fit_calibration([[0, 0], [10, 10], [20, 20]], [[0, 0], [0.1, 0], [0, 0.1]],
                        drum_radius_m=0.1, model="affine")
    with pytest.raises(ValueError, match="drum reference points are collinear"):
        fit_calibration([[0, 0], [10, 0], [0, 10]], [[0, 0], [0.1, 0], [0.2, 0]],
                        drum_radius_m=0.1, model="affine")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"points_px": [[0, 0]], "points_m": [[0, 0]]}, "at least 2 point pairs"),
        ({"points_px": [[0, 0], [1, 1]], "points_m": [[0, 0], [1, 1]], "model": "affine"}, "at least 3"),
        ({"points_px": [[0, 0], [1, 1]], "points_m": [[0, 0]]}, "must pair up"),
        ({"points_px": [[0, 0], [1, np.nan]], "points_m": [[0, 0], [1, 1]]}, "must be finite"),
        ({"points_px": [0, 0, 1], "points_m": [[0, 0], [1, 1]]}, r"\(x, y\) pairs"),
        ({"points_px": [[0, 0], [1, 1]], "points_m": [[0, 0], [1, 1]], "model": "projective"}, "model must be"),
    ],
)
def test_fit_argument_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        fit_calibration(drum_radius_m=0.1, **kwargs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"an_m": 0.0}, "an_m must be"),
        ({"beta0_rad": 4.0}, "beta0_rad must lie"),
        ({"surface_angle_rad": 2.0}, r"beta0_rad \+ surface_angle_rad"),
    ],
)
def test_bed_reference_argument_errors(kwargs, match):
    options = {"an_m": AN, "beta0_rad": BETA0, **kwargs}
    with pytest.raises(ValueError, match=match):
        from_bed_reference(40, (640, 31), **options)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"matrix_px_to_m": ((1, 2, 0), (2, 4, 0))}, "singular"),
        ({"matrix_px_to_m": ((1, 0), (0, 1))}, "2 x 3"),
        ({"drum_radius_m": -1.0}, "drum_radius_m must be"),
        ({"points_px": ((0, 0),)}, "pair up"),
        ({"model": "magic"}, "model must be"),
        ({"frame_size": (0, 10)}, "frame_size"),
        ({"flip": "diagonal"}, "flip must be"),
        ({"rotate_deg": 45}, "rotate_deg must be"),
    ],
)
def test_calibration_value_checks(kwargs, match):
    options = {"matrix_px_to_m": ((1e-3, 0, 0), (0, -1e-3, 0)), "drum_radius_m": 0.1, **kwargs}
    with pytest.raises(ValueError, match=match):
        Calibration(**options)


def test_reference_pixels_outside_the_frame_are_allowed_but_reported(caplog):
    """The dissertation's own reference points (e.g. y' = 642 on a 480-row frame) lay off its frames."""
    pts_m = np.array([[0.0, 0.0], [0.1, 0.0]])
    inside = fit_calibration(np.array([[320.0, 200.0], [420.0, 200.0]]), pts_m, drum_radius_m=0.1)
    with caplog.at_level("WARNING", logger="blendvision.calibration"):
        inside.check_frame((640, 400))
    assert "outside" not in caplog.text
    off = fit_calibration(np.array([[320.0, 200.0], [700.0, 200.0]]), pts_m, drum_radius_m=0.1)
    with caplog.at_level("WARNING", logger="blendvision.calibration"):
        off.check_frame((640, 400))
    assert "lie outside the 640x400 frame" in caplog.text
