"""Sanity warnings (blendvision.sanity): each fires on its case and stays quiet on a sound one."""

from __future__ import annotations

import math

import numpy as np

from blendvision import sanity
from blendvision.surface import DrumCircle, SurfaceLine

DRUM = DrumCircle(100.0, 100.0, 80.0)


def _bed(line: SurfaceLine) -> np.ndarray:
    yy, xx = np.mgrid[0:200, 0:200]
    return DRUM.mask((200, 200)) & (line.depth_px(xx, yy) > 0)


def test_surface_warnings():
    true = SurfaceLine(math.radians(30), 110.0, 100.0)
    assert sanity.surface_warnings(true, DRUM, _bed(true)) == []
    wrong = SurfaceLine(math.radians(-34), 60.0, 100.0)  # the issue's +19 vs -34 deg case
    assert any("disagrees with the bed mask" in w for w in sanity.surface_warnings(wrong, DRUM, _bed(true)))
    outside = SurfaceLine(0.0, 250.0, 100.0)
    assert "outside the drum" in sanity.surface_warnings(outside, DRUM, None)[0]


def test_rotation_centre_warnings():
    assert sanity.rotation_centre_warnings(101.0, 99.0, DRUM) == []
    assert "drum radii from the rim centre" in sanity.rotation_centre_warnings(100.0 + 0.5 * 80, 100.0, DRUM)[0]


def test_consecutive_warnings():
    assert sanity.consecutive_warnings([0, 1, 2, 3], [1.0, 1.2, 0.9], DRUM) == []
    assert "not consecutive" in sanity.consecutive_warnings([0, 225, 450], None, DRUM)[0]
    assert "stills" in sanity.consecutive_warnings([0, 1, 2], [40.0, 35.0], DRUM)[0]


def test_concentration_and_grain_count_warnings():
    assert sanity.concentration_warnings(0.3) == []
    assert "near 1" in sanity.concentration_warnings(0.995)[0]
    assert "near 0" in sanity.concentration_warnings(0.004)[0]
    # 2426 px window, 113 px grains (12 px diameter): p(1-p)/N = 2.2e-3 > 3e-4
    assert "never be met" in sanity.grain_count_warnings(2426, 113.0, 0.05, 3e-4)[0]
    assert sanity.grain_count_warnings(200000, 113.0, 0.05, 3e-4) == []


def test_marker_grain_area():
    m = np.zeros((50, 50), bool)
    m[5:10, 5:10] = True
    m[20:25, 30:35] = True
    m[40, 40] = True  # a single pixel is noise
    assert sanity.marker_grain_area_px(m) == 25.0
    assert sanity.marker_grain_area_px(np.zeros((5, 5), bool)) is None


def test_a_cycle_far_below_a_revolution_warns():
    """A dominant period of a small fraction of a revolution is no circulation (issue 26 item 8):
    the cohesive drum's 0.53 s at 4.5 rpm warns, the sample's 3.5 s at 9.2 rpm does not."""
    from blendvision import sanity

    (warning,) = sanity.cycle_time_warnings(0.53, 4.5)
    assert "0.04 revolutions" in warning and "avalanches" in warning
    assert sanity.cycle_time_warnings(3.5, 9.2) == []
    assert sanity.cycle_time_warnings(None, 9.2) == [] and sanity.cycle_time_warnings(0.5, None) == []
