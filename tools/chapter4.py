"""The chapter-4 table of docs/validation.md: both flow models on the four presets of table 3-1.

Every row is one library call (``model.simulation.simulate_preset``) with the settings below;
the script prints the markdown table that docs/validation.md holds between
``<!-- chapter4:start -->`` and ``<!-- chapter4:end -->`` (``--write`` puts it there), and
tests/test_docs.py reruns one row and checks it against the page.

    python tools/chapter4.py [--write]
"""

from __future__ import annotations

from pathlib import Path

from model import ModelError
from model.simulation import DISSERTATION_BLEND_TIME_S, SimulateOptions, simulate_preset

from docblock import print_or_write

DOC = Path(__file__).resolve().parents[1] / "docs" / "validation.md"
START, END = "<!-- chapter4:start -->", "<!-- chapter4:end -->"
#: Settings of every row: strip tracers (eq. 2-84), the default dt and series, and the direct count
#: of a marker sector as a cross-check. 4000 tracers keep the whole table to a few minutes.
N_TRACERS = 4000
#: (model, layer rule, preset, with the direct-count cross-check)
ROWS = (
    *(("parabolic", "sum", p, True) for p in ("oil-0.00", "oil-0.10", "oil-0.15", "oil-0.27")),
    *(("parabolic", "sokolovskii", p, False) for p in ("oil-0.10", "oil-0.15", "oil-0.27")),
    *(("characteristics", "sum", p, True) for p in ("oil-0.00", "oil-0.10", "oil-0.15", "oil-0.27")),
)
HEADER = ("| model (layer rule) | preset | surface at failure (deg) | layer delta0 (mm) | closure | "
          "mean cycle (s) | blend time (s) | direct count: blend time (s) / mixed level | dissertation (s) |\n"
          "|---|---|---|---|---|---|---|---|---|")


def _time(entry: dict) -> str:
    return "never" if entry["time_s"] is None else f"{entry['time_s']:.1f}"


def row(model: str, layer_rule: str, preset: str, direct: bool) -> str:
    """One markdown row of the table (a refused run says why)."""
    label = {"parabolic": f"parabolic ({layer_rule}{', default' if layer_rule == 'sum' else ''})",
             "characteristics": "characteristics"}[model]
    measured = DISSERTATION_BLEND_TIME_S.get(preset)
    cite = "–" if measured is None else f"~{measured:g}"
    # the dissertation's own method: the recycle (eq. 2-88) with strip tracers
    options = SimulateOptions(transport="recycle", flow_model=model, layer_rule=layer_rule, n_tracers=N_TRACERS,
                              direct_count=N_TRACERS if direct else 0)
    try:
        s = simulate_preset(preset, options=options).summary.to_dict()
    except (ModelError, ValueError) as exc:
        reason = "c = 0 has no plastic region (use parabolic)" if "c > 0" in str(exc) else str(exc)
        return f"| {label} | {preset} | – | – | refused: {reason} | – | – | | {cite} |"
    closure = "flux balance in the plastic region (eq. 2-6)" if model == "characteristics" else s["closure"]
    dc = s.get("direct_count") or {}
    count = f"{_time(dc['blend_time'])} / {dc['mixed_level']:.3f}" if dc else ""
    return (f"| {label} | {preset} | {s['failure_angle_deg']:.1f} | {s['delta0_m'] * 1e3:.1f} | {closure} | "
            f"{s['mean_residence_time_s']:.2f} | {_time(s['blend_time'])} | {count} | {cite} |")


def table() -> str:
    return "\n".join([HEADER, *(row(*r) for r in ROWS)])


def main(argv: list[str] | None = None) -> int:
    return print_or_write(table, doc=DOC, start=START, end=END, description=__doc__.splitlines()[0],
                          what="table", argv=argv)


if __name__ == "__main__":
    raise SystemExit(main())
