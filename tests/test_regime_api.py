"""The regime in the simulation pipeline: SimulateOptions.regime/avalanche_mixing, the criterion in
every summary (the recycle's too, with its warning), the avalanche transport of direct runs, and
simulate --regime-map through model.simulation.simulate_regime_map (CLI == API)."""

from __future__ import annotations

import json
import math

import pandas as pd
import pytest
from numpy.testing import assert_allclose

from blendvision.cli import main
from blendvision.metrics import RunningWindow
from blendvision.schema import validate_summary
from model import regime
from model.params import PRESETS
from model.simulation import (
    RECYCLE_AVALANCHING_WARNING,
    RegimeMapOptions,
    SimulateOptions,
    simulate_preset,
    simulate_regime_map,
)

RECYCLE = dict(transport="recycle", n_tracers=150, dt_s=0.02, duration_s=20.0, paths=2,
               running_window=RunningWindow(seconds=2.0))
DIRECT = dict(RECYCLE, transport="direct", direct_tracers=2000, duration_s=6.0)


@pytest.mark.parametrize("preset, expected", [("oil-0.15", "rolling"), ("oil-0.27", "avalanching")])
def test_the_recycle_reports_the_criterion_and_warns_when_it_cannot_avalanche(preset, expected):
    p = PRESETS[preset]
    sim = simulate_preset(preset, options=SimulateOptions(**RECYCLE))
    s = sim.summary.to_dict()
    validate_summary(s)
    crit = regime.regime_criterion(p.drum, p.operation, p.material)
    assert s["regime"] == expected == crit.regime and s["regime_source"] == "criterion"
    assert_allclose(s["regime_criterion"]["ratio"], crit.ratio)
    assert_allclose(s["regime_criterion"]["turn_time_s"], crit.turn_time_s)
    assert s["warnings"].count(RECYCLE_AVALANCHING_WARNING) == (expected == "avalanching")
    assert "avalanche" not in s and sim.surface_angle is None and "surface_angle.png" not in sim.figures()
    assert "\n" not in RECYCLE_AVALANCHING_WARNING and "--transport direct" in RECYCLE_AVALANCHING_WARNING


def test_a_forced_regime_is_reported_as_forced_and_silences_the_criterion():
    s = simulate_preset("oil-0.27", options=SimulateOptions(**RECYCLE, regime="rolling")).summary.to_dict()
    assert s["regime"] == "rolling" and s["regime_source"] == "--regime"
    assert s["regime_criterion"]["regime"] == "avalanching"          # the criterion is still reported
    assert RECYCLE_AVALANCHING_WARNING not in s["warnings"]


def test_an_avalanching_direct_run_uses_the_avalanche_transport(tmp_path):
    """oil-0.27 avalanches by the criterion: its surface follows the sawtooth; the wedge limit on request."""
    assert SimulateOptions().avalanche_mixing == "plug"   # the default: chapter 4's intact cohesive cascades
    sim = simulate_preset("oil-0.27", options=SimulateOptions(**DIRECT, avalanche_mixing="wedge"))
    s = sim.summary.to_dict()
    validate_summary(s)
    crit = sim.criterion
    assert s["regime"] == "avalanching" and s["regime_source"] == "criterion"
    assert s["avalanche"]["mixing"] == "wedge" and RECYCLE_AVALANCHING_WARNING not in s["warnings"]
    assert_allclose(s["avalanche"]["period_s"], crit.turn_time_s)
    assert s["avalanche"]["count"] == int(6.0 // crit.turn_time_s) + 1
    assert list(sim.surface_angle.columns) == ["time_s", "surface_angle_rad", "surface_angle_deg"]
    assert_allclose(sim.surface_angle["surface_angle_deg"].max(), math.degrees(crit.failure_angle_rad), atol=0.05)
    assert_allclose(sim.series["time_s"], sim.surface_angle["time_s"])
    # the experiment's clock: the first avalanche (the start-up failure) after the turn from a horizontal surface
    assert_allclose(sim.series["time_s"].iloc[0], crit.failure_angle_rad / abs(sim.operation.omega_rad_s), rtol=1e-9)
    folder = sim.save(tmp_path / "api")
    assert {"surface_angle.csv", "surface_angle.png"} <= {p.name for p in folder.iterdir()}
    pd.testing.assert_frame_equal(pd.read_csv(folder / "surface_angle.csv"), sim.surface_angle, check_exact=False)


def test_a_rolling_bed_cannot_be_forced_to_avalanche_in_the_direct_transport():
    """oil-0.15 rolls (turn time < avalanche duration): separate avalanches do not exist there."""
    with pytest.raises(ValueError, match="--regime avalanching"):
        simulate_preset("oil-0.15", options=SimulateOptions(**DIRECT, regime="avalanching"))


def test_the_regime_options_are_checked_naming_the_flag():
    with pytest.raises(ValueError, match="--regime"):
        SimulateOptions(regime="slumping")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="--avalanche-mixing"):
        SimulateOptions(avalanche_mixing="stirred")  # type: ignore[arg-type]
    for field, value, flag in (("rpms", (0.0,), "--map-rpms"), ("cohesions_pa", (-1.0,), "--map-cohesions-pa"),
                               ("revolutions", 0.0, "--map-revolutions"), ("n_tracers", 0, "--map-tracers"),
                               ("steps_per_revolution", 0, "--map-steps-per-revolution")):
        with pytest.raises(ValueError, match=flag):
            RegimeMapOptions(**{field: value})


def test_the_regime_map_of_the_cli_is_the_api_s(tmp_path):
    out = tmp_path / "cli"
    assert main(["simulate", "--preset", "oil-0.15", "--regime-map", "--map-cohesions-pa", "0,104",
                 "--map-rpms", "20", "--map-tracers", "100", "--map-revolutions", "0.5",
                 "--map-steps-per-revolution", "60", "--half-window-s", "0.5", "--seed", "3",
                 "--out", str(out)]) == 0
    p = PRESETS["oil-0.15"]
    result = simulate_regime_map(p.drum, p.operation, p.material, label="oil-0.15", options=RegimeMapOptions(
        cohesions_pa=(0.0, 104.0), rpms=(20.0,), n_tracers=100, revolutions=0.5, steps_per_revolution=60,
        half_window_s=0.5, seed=3))
    cli = pd.read_csv(out / "regime_map.csv")
    numbers = ["cohesion_pa", "rpm", "ratio", "turn_time_s", "avalanche_time_s", "blend_time_s", "mixed_level"]
    assert list(cli["regime"]) == list(result.table["regime"]) == ["rolling", "rolling"]  # 20 rpm rolls
    assert_allclose(cli[numbers].to_numpy(dtype=float), result.table[numbers].to_numpy(dtype=float))
    summary = json.loads((out / "summary.json").read_text())
    validate_summary(summary)
    api = result.summary.to_dict()
    assert summary["command"] == api["command"] == "regime-map"
    assert {k: v for k, v in summary.items() if k != "seconds"} == {k: v for k, v in api.items() if k != "seconds"}
    assert summary["regimes"] == {"rolling": int((cli["regime"] == "rolling").sum()),
                                  "avalanching": int((cli["regime"] == "avalanching").sum())}
    api_folder = result.save(tmp_path / "api")
    assert {p.name for p in api_folder.iterdir()} == {p.name for p in out.iterdir()}


def test_a_steep_avalanching_bed_whose_window_leaves_the_camera_quadrant_says_so():
    """c = 150 Pa at 1 rpm: no band under the layer and under the sawtooth's steepest surface fits in
    chapter 4's camera quadrant; the window goes on the downhill half and the summary warns."""
    s = simulate_preset("oil-0.15", cohesion_pa=150.0, rpm=1.0,
                        options=SimulateOptions(direct_tracers=500, duration_s=70.0)).summary.to_dict()
    assert s["regime"] == "avalanching"
    assert s["window_m"]["in_camera_quadrant"] is False
    assert any(w.startswith("direct transport: no default window fits under the layer in chapter 4's camera quadrant")
               for w in s["warnings"])


def test_the_summary_names_the_walk_step_used_or_says_there_is_none():
    """Rolling: the step given is the step reported. Avalanching: no walk, so no step, and a --walk-dt given
    is said to be unused (a warning), not silently dropped."""
    options = SimulateOptions(direct_tracers=300, duration_s=25.0, walk_dt_s=0.07)
    rolling = simulate_preset("oil-0.15", options=options).summary.to_dict()
    assert rolling["regime"] == "rolling"
    assert rolling["direct_transport"]["dt_s"] == 0.07 and rolling["direct_transport"]["dt_source"] == "--walk-dt"
    assert not any("--walk-dt" in w for w in rolling["warnings"])
    avalanching = simulate_preset("oil-0.27", options=options).summary.to_dict()
    assert avalanching["regime"] == "avalanching"
    assert avalanching["direct_transport"]["dt_s"] is None
    assert avalanching["direct_transport"]["dt_source"].startswith("not used")
    assert "--walk-dt 0.07 is not used: the avalanching transport has no walk step" in avalanching["warnings"]
