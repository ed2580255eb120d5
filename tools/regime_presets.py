"""The results table of docs/model-regime.md: the four presets as `simulate --transport direct` runs them.

Each row is one library call (``model.simulation.simulate_preset`` with ``transport="direct"`` and
the defaults otherwise: regime auto, corner markers after the start-up slough, the default window,
20 000 tracers, 120 s, seed 0). Prints the markdown table that docs/model-regime.md holds between
``<!-- regimepresets:start -->`` and ``<!-- regimepresets:end -->`` (``--write`` puts it there);
tests/test_docs.py reruns the oil-0.27 row and checks it against the page.

    python tools/regime_presets.py [--write]
"""

from __future__ import annotations

from pathlib import Path

from model.params import PRESETS
from model.simulation import SimulateOptions, simulate_preset

from docblock import print_or_write

DOC = Path(__file__).resolve().parents[1] / "docs" / "model-regime.md"
START, END = "<!-- regimepresets:start -->", "<!-- regimepresets:end -->"
HEADER = ("| preset | regime | blend time (s) | with level check (s) | mixed level | surface angle |\n"
          "|---|---|---|---|---|---|")


def _time(value: float | None) -> str:
    return "never" if value is None else f"{value:.1f}"


def row(preset: str, mixing: str = "plug") -> str:
    """One markdown row: regime, blend times, mixed level and the surface angle of one preset."""
    s = simulate_preset(preset, options=SimulateOptions(transport="direct", avalanche_mixing=mixing)).summary.to_dict()
    regime = s["regime"]
    if regime == "avalanching":
        a = s["avalanche"]["surface_angle"]
        regime = f"avalanching, `{s['avalanche']['mixing']}`"
        surface = (f"{a['min_deg']:.1f}..{a['max_deg']:.1f} deg, mean {a['mean_deg']:.1f}, range {a['range_deg']:.1f}, "
                   f"period {a['period_s']:.3f} s")
    else:
        surface = f"{s['failure_angle_deg']:.1f} deg, fixed"
    bt = s["blend_time"]
    first = " (first window)" if bt.get("at_first_window") else ""
    return (f"| {preset} | {regime} | {_time(bt['time_s'])}{first} | "
            f"{_time(s['direct_transport']['level_blend_time_s'])} | {s['mixed_level']:.4f} | {surface} |")


def table() -> str:
    # the avalanching preset also in the other limit of the wedge's inner mixing (--avalanche-mixing wedge)
    return "\n".join([HEADER, *(row(p) for p in sorted(PRESETS)), row("oil-0.27", "wedge")])


def main(argv: list[str] | None = None) -> int:
    return print_or_write(table, doc=DOC, start=START, end=END, description=__doc__.splitlines()[0],
                          what="table", argv=argv)


if __name__ == "__main__":
    raise SystemExit(main())
