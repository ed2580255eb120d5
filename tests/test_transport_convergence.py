"""Convergence of the direct transport's blend time in tracer count and time step (slow)."""

from __future__ import annotations

import numpy as np
import pytest

from model import regime, tracers, transport
from model.flow import build_flow_field
from model.params import get_preset
from model.simulation import corner_markers

PLACEMENTS = ["strip", "corner"]


def _blend_time(n: int, dt_s: float, placement: str = "strip") -> float:
    preset = get_preset("oil-0.15")
    flow = build_flow_field("parabolic", drum=preset.drum, operation=preset.operation, material=preset.material)
    if placement == "strip":
        markers = tracers.finish_sector(n, flow=flow, rng=np.random.default_rng(0))
    else:  # the experiment's markers after the start-up slough, as simulate places them
        criterion = regime.regime_criterion(preset.drum, preset.operation, preset.material)
        markers, _ = corner_markers(flow, criterion, n, rng=np.random.default_rng(0))
    polygon, _ = transport.experiment_window_m(flow)
    _, info, _ = transport.direct_blend(markers, flow, window_polygon_m=polygon, duration_s=60.0,
                                        rng=np.random.default_rng(1), grain_diameter_m=preset.material.grain_diameter_m,
                                        half_window_s=5.0, dt_s=dt_s)
    time_s = info["blend_time"]["time_s"]
    assert time_s is not None and not info["blend_time"]["at_first_window"]
    return float(time_s)


@pytest.mark.slow
@pytest.mark.parametrize("placement", PLACEMENTS)
def test_blend_time_converges_in_tracer_count(placement):
    dt = transport.DEFAULT_DT_S
    assert abs(_blend_time(8000, dt, placement) / _blend_time(2000, dt, placement) - 1.0) < 0.05


@pytest.mark.slow
@pytest.mark.parametrize("placement", PLACEMENTS)
def test_blend_time_converges_in_time_step(placement):
    # the advection is exact (model.streamline); dt is the random walk's step only
    dt = transport.DEFAULT_DT_S
    assert abs(_blend_time(2000, 0.5 * dt, placement) / _blend_time(2000, dt, placement) - 1.0) < 0.05
