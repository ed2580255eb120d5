"""Regenerate the sample demonstration of docs/validation-compare.md.

Usage (from the repository root)::

    python tools/demo_compare.py            # print the demonstration (Markdown)
    python tools/demo_compare.py --write    # replace it in docs/validation-compare.md

Runs, in a temporary folder, exactly the commands shown in the document: ``analyze``
on the bundled sample, ``simulate`` (parabolic, oil-0.15, 9.2 rpm, 70 s), ``compare``
with default options, and ``compare --align xcorr`` (refused). The Markdown between
the ``demo:begin`` and ``demo:end`` markers of the document is this script's output,
and ``tests/test_demo_compare.py`` checks that they agree, so no number in the
document can drift from what the commands give.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "validation-compare.md"
BEGIN, END = "<!-- demo:begin (tools/demo_compare.py) -->", "<!-- demo:end -->"

COMMANDS = (
    ("analyze", "sample_frames/drum.avi", "--window", "sample_frames/window.json", "--rpm", "9.2",
     "--half-window-s", "10", "--out", "{tmp}/sample"),
    ("simulate", "--model", "parabolic", "--preset", "oil-0.15", "--rpm", "9.2", "--duration", "70",
     "--transport", "recycle", "--out", "{tmp}/sim"),
    ("compare", "--measured", "{tmp}/sample", "--simulated", "{tmp}/sim", "--out", "{tmp}/report"),
    ("compare", "--measured", "{tmp}/sample", "--simulated", "{tmp}/sim", "--align", "xcorr",
     "--out", "{tmp}/report-xcorr"),
)


def run_demo() -> tuple[str, dict[str, Any], str]:
    """Run the commands; return (Markdown, comparison.json of the default compare, its stdout)."""
    from blendvision.cli import main

    with tempfile.TemporaryDirectory(prefix="blendvision-demo-") as tmp:
        codes, outs, errs = [], [], []
        for command in COMMANDS:
            argv = [a.format(tmp=tmp).replace("sample_frames/", f"{ROOT}/sample_frames/") for a in command]
            out, err = io.StringIO(), io.StringIO()
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                codes.append(main(argv))
            outs.append(out.getvalue())
            errs.append(err.getvalue())
        if codes[:3] != [0, 0, 0]:
            raise RuntimeError(f"demo commands failed: exit codes {codes}: {errs}")
        doc = json.loads(Path(tmp, "report", "comparison.json").read_text())
        refusal = errs[3].strip().replace(f"{tmp}/", "results/")
    return markdown(doc, refused=(codes[3], refusal)), doc, outs[2]


def _f(value: Any, digits: int = 3) -> str:
    return "–" if value is None else f"{value:.{digits}g}"


def markdown(doc: dict[str, Any], *, refused: tuple[int, str]) -> str:
    """The demonstration as Markdown: commands, alignment, cycle times, verdict table, warnings, xcorr refusal."""
    from model.report import cycle_times_text

    (pair,) = doc["pairs"]
    a = pair["alignment"]
    lines = ["```"]
    lines += ["blendvision " + " ".join(c).replace("{tmp}/", "results/") for c in COMMANDS[:3]]
    lines += ["```", "",
              f"Alignment: **{a['method']}**, offset {a['offset_s']:.2f} s "
              f"(the simulated first peak lands at {a['first_simulated_apex_s']:.2f} s "
              "on the measured clock, inside the record).", "",
              f"Cycle times, as `compare` prints them: {cycle_times_text(pair)}.", "",
              "| quantity | measured ± U | simulated | relative difference | tolerance | verdict |",
              "|---|---|---|---|---|---|"]
    for r in pair["verdict"]:
        unit = "" if r["unit"] == "1" else f" ({r['unit']})"
        rel = "–" if r["relative_difference"] is None else f"{r['relative_difference']:+.1%}"
        lines.append(f"| {r['quantity']}{unit} | {_f(r['measured'])} ± {_f(r['uncertainty'], 2)} | "
                     f"{_f(r['simulated'])} | {rel} | {r['tolerance']:.0%} | {r['status']} |")
    lines += ["", "Warnings:", ""]
    lines += [f"- {w}" for w in pair["warnings"]] or ["- none"]
    v = pair["variance_discrepancy"]
    lines += ["", f"RMS Δlog10 of the variance: {_f(v['rms_log10'])} as computed, "
              f"{_f(v['rms_log10_above_floor'])} with both variances clipped at the counting-noise floor "
              f"({_f(pair['noise_floor']['normalised'])} in (c/p)², about "
              f"{pair['noise_floor']['grains']:.0f} grains in the window).", "",
              f"`--align xcorr` on the same pair: exit {refused[0]}, `{refused[1]}`"]
    return "\n".join(lines) + "\n"


def replace_block(text: str, block: str) -> str:
    """``text`` with the part between the demo markers replaced by ``block``."""
    start, end = text.index(BEGIN) + len(BEGIN), text.index(END)
    return text[:start] + "\n" + block + text[end:]


def block_of(text: str) -> str:
    """The part of ``text`` between the demo markers."""
    return text[text.index(BEGIN) + len(BEGIN):text.index(END)].lstrip("\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"replace the demonstration in {DOC}")
    args = parser.parse_args(argv)
    block, _, _ = run_demo()
    if args.write:
        DOC.write_text(replace_block(DOC.read_text(encoding="utf-8"), block), encoding="utf-8")
    else:
        sys.stdout.write(block)
    return 0


if __name__ == "__main__":
    sys.exit(main())
