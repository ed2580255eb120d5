"""Convergence of the direct transport's blend time in tracer count and time step (slow)."""

from __future__ import annotations

import numpy as np
import pytest

from model import regime, tracers, transport
from model.flow import build_flow_field
from model.params import get_preset
from model.simulation import corner_markers

from model.streamline import streamline_map

#: (flow model, marker placement, N): the parabolic field with both placements, and the
#: characteristics field (a thinner, faster layer: the walk's step is ~4x shorter there). N
#: and 4N tracers are compared; the characteristics run needs more: its window sees fewer
#: markers, and with 2000 of them counting noise delays the variance criterion (measured
#: 2026-12-17: 15.5, 14.8, 13.2, 12.9, 13.0 s for 2000, 5000, 8000, 20 000 (simulate's
#: default) and 32 000 tracers).
CASES = [("parabolic", "strip", 2000), ("parabolic", "corner", 2000), ("characteristics", "corner", 8000)]


def _flow(model: str):
    preset = get_preset("oil-0.15")
    return preset, build_flow_field(model, drum=preset.drum, operation=preset.operation, material=preset.material)


def _default_dt(model: str) -> float:
    """The step a run takes by default (model.transport.walk_dt_s)."""
    preset, flow = _flow(model)
    grid = transport.diffusivity_grid(flow, grain_diameter_m=preset.material.grain_diameter_m)
    return transport.walk_dt_s(streamline_map(flow), grid)


def _blend_time(n: int, dt_s: float, placement: str = "strip", model: str = "parabolic") -> float:
    preset, flow = _flow(model)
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
@pytest.mark.parametrize(("model", "placement", "n"), CASES)
def test_blend_time_converges_in_tracer_count(model, placement, n):
    dt = _default_dt(model)
    assert abs(_blend_time(4 * n, dt, placement, model) / _blend_time(n, dt, placement, model) - 1.0) < 0.05


@pytest.mark.slow
@pytest.mark.parametrize(("model", "placement", "n"), CASES)
def test_blend_time_converges_in_time_step(model, placement, n):
    # the advection is exact (model.streamline); dt is the random walk's step only, and the
    # default is the step that resolves the layer (model.transport.walk_dt_s)
    dt = _default_dt(model)
    assert abs(_blend_time(n, 0.5 * dt, placement, model) / _blend_time(n, dt, placement, model) - 1.0) < 0.05


@pytest.mark.parametrize("model", ["parabolic", "characteristics"])
def test_default_step_resolves_the_layer_in_time_and_space(model):
    """At least WALK_STEPS_PER_PASS steps per median passage, and a diffusive step of at most
    WALK_STEP_OF_LAYER of the layer; on the presets' sand the passage is the tighter bound."""
    preset, flow = _flow(model)
    sm = streamline_map(flow)
    grid = transport.diffusivity_grid(flow, grain_diameter_m=preset.material.grain_diameter_m)
    dt = transport.walk_dt_s(sm, grid)
    passage = float(np.median(sm.level_rows[3]))
    assert passage / dt == pytest.approx(transport.WALK_STEPS_PER_PASS)
    mean_d = float(np.sum(grid.d_m2_s.mean(axis=1) * grid.delta_m) / np.sum(grid.delta_m))
    assert np.sqrt(2.0 * mean_d * dt) < transport.WALK_STEP_OF_LAYER * grid.delta_m.max()
    # a 40x larger diffusivity (f 1 instead of 0.025) makes the spatial bound the tighter one
    strong = transport.diffusivity_grid(flow, grain_diameter_m=preset.material.grain_diameter_m,
                                        diffusion_coefficient=1.0)
    dt_strong = transport.walk_dt_s(sm, strong)
    assert dt_strong < dt
    mean_strong = float(np.sum(strong.d_m2_s.mean(axis=1) * strong.delta_m) / np.sum(strong.delta_m))
    assert np.sqrt(2.0 * mean_strong * dt_strong) == pytest.approx(transport.WALK_STEP_OF_LAYER * strong.delta_m.max())
    # without diffusion only the passage bounds it
    still = transport.diffusivity_grid(flow, grain_diameter_m=preset.material.grain_diameter_m,
                                       diffusion_coefficient=0.0)
    assert transport.walk_dt_s(sm, still) == pytest.approx(dt)
