"""Predicted against measured blend times for the four oil levels (docs/model-transport.md).

Runs the direct transport (model.transport) with its defaults for each preset
of table 3-1 and prints the markdown table that docs/model-transport.md holds
between the markers ``<!-- predictions:begin -->`` and ``<!-- predictions:end -->`` (``--write`` puts it there);
tests/test_predictions.py checks that the two agree.

    python tools/predictions.py [--n-tracers N] [--write]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from model import regime, rtd, tracers, transport
from model.flow import build_flow_field
from model.params import PRESETS, get_preset, resolve_setup
from model.reach import window_reach
from model.simulation import DEFAULT_DIRECT_TRACERS, corner_markers
from model.streamline import streamline_map

from docblock import write_block

#: Chapter 4 (figure 4-11 text): 35 s at 0.10 % oil and ~29 s at 0.15 %, variance < 3 %.
#: 0.00 % and 0.27 % are plotted (figure 3-7) but not given as numbers in the text.
MEASURED_BLEND_TIME_S: dict[str, float | None] = {"oil-0.00": None, "oil-0.10": 35.0, "oil-0.15": 29.0,
                                                  "oil-0.27": None}
#: Settings of the table: simulate's own tracer count, so a row is what `simulate` gives.
N_TRACERS = DEFAULT_DIRECT_TRACERS
DURATION_S = 120.0
SEED = 0


#: Issue 11's dry drum of another size: R = 0.1 m, d = 4 mm, 4.5 rpm, fill 1/3 (phi 33 deg, no cohesion,
#: 1500 kg/m^3: a dry sand of coarse grains).
OTHER_DRUM = "dry, R 0.1 m, d 4 mm, 4.5 rpm"


def setup(name: str):
    """(drum, operation, material) of a preset or of :data:`OTHER_DRUM`."""
    if name == OTHER_DRUM:
        return resolve_setup(None, radius_m=0.1, fill_fraction=1.0 / 3.0, rpm=4.5, grain_diameter_m=4e-3,
                             bulk_density_kg_m3=1500.0, phi_deg=33.0, cohesion_pa=0.0)
    preset = get_preset(name)
    return preset.drum, preset.operation, preset.material


#: The corner markers without the start-up slough (``simulate --no-initial-slough``), for comparison.
NO_SLOUGH = "corner, no slough"
#: Rows of the table: (flow model, marker placement). The characteristics model has no
#: plastic region without cohesion, so it has no oil-0.00 row.
CASES = (("parabolic", "corner"), ("parabolic", "strip"), ("characteristics", "corner"),
         ("characteristics", "strip"))


def prediction(name: str, *, n_tracers: int = N_TRACERS, model: str = "parabolic",
               placement: str = "corner") -> dict:
    """Blend time and the window's numbers for one preset, direct transport with its defaults.

    ``placement``: "corner" (the experiment's and the dissertation's first set: the downhill
    corner of the bed, 5 %, after the start-up slough) or "strip" (its third set: a sector through
    the bed at the finish line). Every row runs the rolling transport (oil-0.27's avalanching
    regime is in docs/model-regime.md).
    """
    drum, operation, material = setup(name)
    flow = build_flow_field(model, drum=drum, operation=operation, material=material)
    rng = np.random.default_rng(SEED)
    if placement in ("corner", NO_SLOUGH):
        # the experiment's start: the corner markers go through the start-up slough (as `simulate` does)
        criterion = regime.regime_criterion(drum, operation, material)
        markers, slough = corner_markers(flow, criterion, n_tracers, rng=rng, initial_slough=placement == "corner")
        start_s = 0.0 if slough is None else slough["clock_start_s"]   # the experiment's clock, as simulate
    else:
        markers = tracers.finish_sector(n_tracers, flow=flow, rng=rng)
        start_s = 0.0
    polygon, _ = transport.experiment_window_m(flow)
    sm = streamline_map(flow)
    reach = window_reach(sm, sm.window_table(polygon), x_m=markers["x_m"], y_m=markers["y_m"],
                         weights=markers["weight"])
    series, info, _ = transport.direct_blend(markers, flow, window_polygon_m=polygon, duration_s=DURATION_S,
                                        rng=np.random.default_rng(SEED + 1),
                                        grain_diameter_m=material.grain_diameter_m,
                                        half_window_s=rtd.DEFAULT_HALF_WINDOW_S, start_s=start_s)
    return {"blend_time_s": info["blend_time"]["time_s"], "level_blend_time_s": info["level_blend_time"],
            "at_first_window": info["blend_time"]["at_first_window"],
            "mixed_level": info["mixed_level"], "marker_fraction": info["marker_fraction"],
            "dominant_period_s": info["dominant_period_s"], "epsilon_deg": float(np.degrees(flow.epsilon_rad)),
            "delta0_mm": 1e3 * flow.delta0_m, "reach_share": reach.marker_share,
            "peak_heights": cycle_maxima(series, info["dominant_period_s"])}


def cycle_maxima(series: pd.DataFrame, period_s: float | None) -> list[float]:
    """The window's highest concentration over the first half cycle from the start t0 (the start and
    any first arrival), then over each of the next two cycles, [t0 + (k - 1/2) T, t0 + (k + 1/2) T) for
    k = 1, 2 (T the cycle time, the dominant period): the first pass and the markers' first two returns, read off
    the series itself rather than the peak finder's list (which may or may not count the first
    sample as a peak). Empty without a dominant period."""
    if not period_s:
        return []
    t = series["time_s"].to_numpy(dtype=float)
    c = series["concentration"].to_numpy(dtype=float)
    t0 = t[0]
    edges = [t0, t0 + 0.5 * period_s, t0 + 1.5 * period_s, t0 + 2.5 * period_s]
    return [float(c[(t >= lo) & (t < hi)].max()) for lo, hi in zip(edges[:-1], edges[1:]) if np.any((t >= lo) & (t < hi))]


def _fmt(value: float | None, digits: int = 1) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


HEADER = ("| model | markers | preset | surface (deg) | delta0 (mm) | markers on window streamlines | "
          "window mean conc. | window max: first half cycle, one and two cycles later (conc.) | cycle time (s), dominant period | predicted blend time (s) | "
          "with level check (s) | measured (s) |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|---|")


def table_rows(names: list[str], *, n_tracers: int = N_TRACERS, model: str = "parabolic",
               placement: str = "corner") -> list[str]:
    """One markdown row per preset name for one flow model and marker placement."""
    lines = []
    for name in names:
        p = prediction(name, n_tracers=n_tracers, model=model, placement=placement)
        bt = _fmt(p["blend_time_s"])
        if p["at_first_window"]:
            bt = f"<= {bt} (first window)"
        measured = MEASURED_BLEND_TIME_S.get(name)
        lines.append(f"| {model} | {placement} | {name} | {p['epsilon_deg']:.1f} | {p['delta0_mm']:.1f} | "
                     f"{p['reach_share']:.2f} | {p['mixed_level']:.4f} | "
                     f"{', '.join(f'{h:.2f}' for h in p['peak_heights']) or '-'} | {_fmt(p['dominant_period_s'], 2)} | {bt} | "
                     f"{_fmt(p['level_blend_time_s'])} | "
                     f"{_measured_cell(name, measured)} |")
    return lines


def _measured_cell(name: str, measured: float | None) -> str:
    if name == OTHER_DRUM:
        return "no measurement"
    return "figure 3-7 only" if measured is None else f"{measured:g}"


def table(*, n_tracers: int = N_TRACERS) -> str:
    """The markdown table of predicted against measured blend times for the presets."""
    rows = [HEADER]
    for model, placement in CASES:
        names = [n for n in sorted(PRESETS) if model == "parabolic" or get_preset(n).material.cohesion_pa > 0]
        rows += table_rows(names, n_tracers=n_tracers, model=model, placement=placement)
    rows += table_rows(["oil-0.10", "oil-0.15"], n_tracers=n_tracers, model="parabolic", placement=NO_SLOUGH)
    rows += table_rows([OTHER_DRUM], n_tracers=n_tracers, model="parabolic", placement="strip")
    return "\n".join(rows)


DOC = Path(__file__).resolve().parents[1] / "docs" / "model-transport.md"
START, END = "<!-- predictions:begin -->", "<!-- predictions:end -->"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-tracers", type=int, default=N_TRACERS)
    parser.add_argument("--write", action="store_true", help=f"put the table into {DOC}")
    args = parser.parse_args()
    text = table(n_tracers=args.n_tracers)
    if not args.write:
        print(text)
        return
    write_block(DOC, START, END, text)


if __name__ == "__main__":
    main()
