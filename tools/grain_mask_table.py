"""The grain-scale bed mask on rendered drums: docs/real-footage.md's table (tools/grain_mask_table.py --write).

Each row renders a drum at grain scale (tests/_grain_drum.py: touching or gapped discs in linear
light, sRGB-encoded, blurred, noisy, dark wall between the grains) and reads the marker share of
the grains deep in the bed three ways: exact (the discs' areas), the grain-scale mask
(blendvision.grainmask, grain size estimated from the frame), and gray <= 70 alone.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from _grain_drum import GrainDrum, area_truth  # noqa: E402
from docblock import print_or_write  # noqa: E402  (tools/ is on sys.path: the script's own folder)

from blendvision import grainmask as gm  # noqa: E402

DOC = ROOT / "docs" / "real-footage.md"
START, END = "<!-- grain-mask-table:start -->", "<!-- grain-mask-table:end -->"
#: (grain px, blur sigma px, disc radius / spacing)
CASES = ((9, 0.8, 0.5), (12, 0.8, 0.5), (16, 1.0, 0.5), (20, 1.0, 0.5), (12, 1.2, 0.5), (9, 0.8, 0.47))
TIMES_S = (0.0, 3.0, 7.0, 11.0)


def row(grain_px: float, blur: float, radius_fraction: float) -> tuple[float, float, float, float]:
    """(estimated grain px, exact, grain mask, gray <= 70) marker shares, means over TIMES_S."""
    drum = GrainDrum(size=(720, 480), radius_px=220, grain_px=grain_px, fill_depth_px=40, blur_sigma_px=blur,
                     marker_fraction=0.1, radius_fraction=radius_fraction)
    lattice = drum.lattice()
    w, h = drum.size
    yy, xx = np.mgrid[0:h, 0:w]
    cx, cy = drum.centre
    nx, ny = drum.surface_normal()
    depth = (xx - cx) * nx + (yy - cy) * ny - drum.fill_depth_px
    region = (depth > 2 * grain_px) & (np.hypot(xx - cx, yy - cy) < drum.radius_px - 2 * grain_px)
    sizes, exact, masked, plain = [], [], [], []
    for t in TIMES_S:
        frame = drum.frame(t, np.random.default_rng(1), lattice)
        d = gm.grain_size_px(frame, region, threshold=70)
        bed = frame[region]
        scale = gm.GrainScale(float(d), dark_gray=float(np.median(bed[bed <= 70])),
                              light_gray=float(np.median(bed[bed > 80])))
        marker, grain = scale.split(frame, frame <= 70)
        true_marker, true_grain = area_truth(drum, t, lattice)
        sizes.append(d)
        exact.append(true_marker[region].sum() / true_grain[region].sum())
        masked.append(marker[region].sum() / grain[region].sum())
        plain.append(np.count_nonzero((frame <= 70) & region) / np.count_nonzero(region))
    return float(np.mean(sizes)), float(np.mean(exact)), float(np.mean(masked)), float(np.mean(plain))


def table() -> str:
    lines = ["| grain (px) | blur sigma (px) | grains | grain size read (px) | exact marker share | grain mask | gray <= 70 alone |",
             "|---|---|---|---|---|---|---|"]
    for grain_px, blur, rf in CASES:
        d, exact, masked, plain = row(grain_px, blur, rf)
        kind = "touching" if rf >= 0.5 else f"gaps ({2 * (0.5 - rf):.2f} d)"
        lines.append(f"| {grain_px} | {blur:g} | {kind} | {d:.1f} | {exact:.4f} | {masked:.4f} ({100 * (masked / exact - 1):+.0f} %) "
                     f"| {plain:.4f} ({100 * (plain / exact - 1):+.0f} %) |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    return print_or_write(table, doc=DOC, start=START, end=END, description=__doc__.splitlines()[0],
                          what="grain-mask table", argv=argv)


if __name__ == "__main__":
    raise SystemExit(main())
