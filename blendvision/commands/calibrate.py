"""``blendvision calibrate``: pixel <-> drum coordinates from reference points on one frame.

Two forms:

* ``--point PX,PY:XM,YM`` (two or more): similarity (default) or ``--model affine``
  fitted by least squares;
* ``--corner PX[,PY] --bottom PX,PY``: the dissertation's tables 4-1/4-2, the bed
  corner at the wall and the drum bottom, r from Eq. 4-1 with the bed of
  ``--drum-radius-m`` and ``--fill-fraction``.

Writes ``calibration.json``, ``calibration.png`` (the drum outline over the frame)
and ``manifest.json`` into the output folder. A drum axis outside the frame (unless
``--axis-outside-frame``) or an rms residual above a tenth of the drum radius is refused
(exit 1); a residual above 2 % of it is a warning (stderr and calibration.json).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from blendvision import validation
from blendvision.commands.common import add_overwrite_argument, cli_parameters, default_out_dir, output_dir
from blendvision.commands.window import add_orientation_arguments

if TYPE_CHECKING:
    from blendvision.calibration import Calibration

HELP = "calibrate pixel <-> drum coordinates from reference points on a frame (tables 4-1, 4-2)"
EXAMPLE = ("blendvision calibrate sample_frames/drum.avi --corner 225.8,69.3 --bottom 143.5,181.9 "
           "--surface-angle-deg 33 -o results/calibration")


def add_bed_arguments(parser: argparse.ArgumentParser) -> None:
    """--drum-radius-m, --fill-fraction, --surface-angle-deg (shared with ``seed``)."""
    from model.params import EXPERIMENT_DRUM  # numpy: only when this command is run

    group = parser.add_argument_group("drum and bed")
    group.add_argument("--drum-radius-m", type=validation.positive_float, default=EXPERIMENT_DRUM.radius_m, metavar="M",
                       help="inner drum radius, m (default: the experiments' 7.75 in drum, "
                       f"{EXPERIMENT_DRUM.radius_m:.4f} m)")
    group.add_argument("--fill-fraction", type=validation.fraction, default=EXPERIMENT_DRUM.fill_fraction, metavar="F",
                       help="fraction of the cross-section filled (default 1/3)")
    group.add_argument("--surface-angle-deg", type=float, default=0.0, metavar="DEG",
                       help="free-surface inclination, degrees, positive rising to the right "
                       "(default 0: flat, as chapter 4 assumed)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("video", help="video file, single image, folder of frames, or glob pattern")
    parser.add_argument("--frame", type=int, default=0, metavar="N", help="frame to calibrate on (0-based, default 0)")
    form = parser.add_argument_group("reference points (either --point ... or --corner and --bottom)")
    form.add_argument("--point", action="append", default=[], metavar="PX,PY:XM,YM",
                      help="a pixel (column, row) and its drum coordinates (m); repeat, two or more")
    form.add_argument("--model", choices=("similarity", "affine"), default="similarity",
                      help="--point: similarity (rotation + one scale, default) or affine (>= 3 points)")
    form.add_argument("--mirrored", action="store_true",
                      help="the frame is a mirror image of the end-wall view (one flip left undone)")
    form.add_argument("--corner", metavar="PX[,PY]",
                      help="corner of the bed at the wall, right of the drum bottom when upright (the surface's "
                      "lower end if --surface-angle-deg < 0): column (row optional, checked only)")
    form.add_argument("--bottom", metavar="PX,PY", help="bottom of the drum: column, row")
    form.add_argument("--axis-outside-frame", action="store_true",
                      help="accept a drum axis outside the frame: a camera that sees only part of the drum "
                      "(refused by default, where it is usually a misplaced point)")
    add_bed_arguments(parser)
    add_orientation_arguments(parser)
    parser.add_argument("-o", "--out", metavar="DIR",
                        help="output folder (default: <video stem>_calibration next to the video)")
    add_overwrite_argument(parser)


def _numbers(text: str, counts: tuple[int, ...], name: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) not in counts or not all(math.isfinite(v) for v in values):
        want = " or ".join(str(c) for c in counts)
        raise ValueError(f"{name} expects {want} comma-separated numbers, got {text!r}")
    return values


def parse_point_pair(text: str) -> tuple[tuple[float, float], tuple[float, float]]:
    """``"PX,PY:XM,YM"`` -> ((px, py), (xm, ym))."""
    if text.count(":") != 1:
        raise ValueError(f"--point expects PX,PY:XM,YM (pixel, then drum metres), got {text!r}")
    pixel, drum = text.split(":")
    px = _numbers(pixel, (2,), "--point pixel")
    pm = _numbers(drum, (2,), "--point drum")
    return (px[0], px[1]), (pm[0], pm[1])



def describe(calibration: Calibration) -> str:
    text = (f"{calibration.model} calibration: {calibration.px_per_m:.1f} px/m, drum axis at pixel "
            f"({calibration.centre_px[0]:.1f}, {calibration.centre_px[1]:.1f}), drum radius "
            f"{calibration.drum_radius_m:.4f} m, rms residual {calibration.rms_residual_px:.3g} px")
    try:
        a, b, c, d = calibration.axis_equations()
        text += f"; x' = {a:.1f} x + {b:.1f}, y' = {c:.1f} y + {d:.1f} (x, y in m)"
    except ValueError:
        pass
    return text


def options_from_args(args: argparse.Namespace):
    """The :class:`~blendvision.pipelines.calibrate.CalibrateOptions` the flags describe."""
    from blendvision.pipelines.calibrate import CalibrateOptions

    bottom = _numbers(args.bottom, (2,), "--bottom") if args.bottom is not None else None
    return CalibrateOptions(
        frame=args.frame, point_pairs=tuple(parse_point_pair(text) for text in args.point), model=args.model,
        mirrored=args.mirrored,
        corner_px=_numbers(args.corner, (1, 2), "--corner") if args.corner is not None else None,
        bottom_px=(bottom[0], bottom[1]) if bottom is not None else None,
        drum_radius_m=args.drum_radius_m, fill_fraction=args.fill_fraction,
        surface_angle_deg=args.surface_angle_deg, fps=args.fps, flip=args.flip or "none", rotate_deg=args.rotate,
        axis_outside_frame=args.axis_outside_frame,
    )


def run(args: argparse.Namespace) -> int:
    from blendvision.pipelines.calibrate import calibrate_frame

    options = options_from_args(args)
    out = Path(args.out) if args.out else default_out_dir(args.video, "calibration")
    od = output_dir(args, out, [args.video])  # --out checked, the video hashed, before the work
    result = calibrate_frame(args.video, options=options)
    result.save(od, parameters=cli_parameters(args))
    print(f"{describe(result.calibration)}. Written to {out}/calibration.json", file=sys.stdout)
    for warning in result.warnings:  # also in calibration.json["warnings"]
        print(f"warning: {warning}", file=sys.stderr)
    return 0
