"""The regime map's table of docs/model-regime.md: `simulate --preset oil-0.15 --regime-map` with its defaults.

One library call (``model.simulation.simulate_regime_map`` on the presets' drum, the default
axes and numerics, seed 0) printed as a markdown grid of blend time and regime per (cohesion,
rpm) cell, which docs/model-regime.md holds between ``<!-- regimemap:start -->`` and
``<!-- regimemap:end -->`` (``--write`` puts it there). Each cell draws from its own random
generator (``model.regime_map.cell_generator``), so tests/test_docs.py reruns single cells and
checks them against the page.

    python tools/regime_map_table.py [--write]
"""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
from docblock import print_or_write

from model.params import get_preset
from model.simulation import RegimeMapOptions, simulate_regime_map

DOC = Path(__file__).resolve().parents[1] / "docs" / "model-regime.md"
START, END = "<!-- regimemap:start -->", "<!-- regimemap:end -->"
PRESET = "oil-0.15"


def cells(cohesions_pa: tuple[float, ...] | None = None, rpms: tuple[float, ...] | None = None) -> pd.DataFrame:
    """The map's rows (``model.regime_map.MAP_COLUMNS``) for the default axes or a part of them."""
    p = get_preset(PRESET)
    options = RegimeMapOptions()
    if cohesions_pa is not None or rpms is not None:
        options = RegimeMapOptions(cohesions_pa=cohesions_pa or options.cohesions_pa, rpms=rpms or options.rpms)
    return simulate_regime_map(p.drum, p.operation, p.material, options=options, label=PRESET).table


def cell_text(row: pd.Series) -> str:
    """'19.3 R': the blend time (s; '-' when not blended within the run) and R(olling)/A(valanching)."""
    if row["error"]:
        return "error"
    time_s = "-" if math.isnan(row["blend_time_s"]) else f"{row['blend_time_s']:.1f}"
    return f"{time_s} {'A' if row['regime'] == 'avalanching' else 'R'}"


def table(rows: pd.DataFrame | None = None) -> str:
    """The markdown grid: cohesion down, rpm across."""
    rows = cells() if rows is None else rows
    rpms = sorted(set(rows["rpm"]))
    lines = ["| c (Pa) \\ rpm | " + " | ".join(f"{r:g}" for r in rpms) + " |",
             "|---" * (len(rpms) + 1) + "|"]
    for c in sorted(set(rows["cohesion_pa"])):
        at = rows[rows["cohesion_pa"] == c].set_index("rpm")
        lines.append(f"| {c:g} | " + " | ".join(cell_text(at.loc[r]) for r in rpms) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    return print_or_write(table, doc=DOC, start=START, end=END, description=__doc__.splitlines()[0],
                          what="table", argv=argv)


if __name__ == "__main__":
    raise SystemExit(main())
