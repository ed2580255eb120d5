"""``blendvision seed``: simulation tracers from the markers of one frame (figure 4-5).

Reads the frame (``--frame N``, or ``--auto-frame``: the first frame after the
markers stop sliding), keeps the marker pixels inside the bed, bins them on a
grid in drum coordinates and places ``--n-tracers`` tracers by marker density.
Writes ``tracers.csv`` (the tracer table ``blendvision simulate --tracers``
reads), ``cells.csv``, ``seed.json`` (with the video and its drum speed ``--rpm``,
which ``simulate --tracers`` runs at), ``seeding.png``, ``manifest.json`` and,
with ``--auto-frame``, ``marker_counts.csv``.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from blendvision import validation
from blendvision.commands.common import add_overwrite_argument, cli_parameters, default_out_dir, output_dir
from blendvision.commands.window import add_threshold_argument, threshold_from_args
from blendvision.defaults import SEED_GRID_CELLS as DEFAULT_GRID_CELLS
from blendvision.defaults import SEED_N_TRACERS as DEFAULT_N_TRACERS

HELP = "seed simulation tracers from the marker pixels of a frame (chapter 4, figure 4-5)"
EXAMPLE = ("blendvision seed sample_frames/drum.avi --calibration sample_frames/calibration.json --frame 45 "
           "--surface-angle-deg 33 --rpm 9.2 --preset oil-0.00 -o results/seed")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from model.params import EXPERIMENT_DRUM, PRESETS  # numpy: only when this command is run

    parser.add_argument("video", help="video file, single image, folder of frames, or glob pattern")
    parser.add_argument("--calibration", required=True, metavar="FILE",
                        help="calibration.json from `blendvision calibrate` (also sets --flip/--rotate)")
    pick = parser.add_argument_group("which frame (one of)").add_mutually_exclusive_group(required=True)
    pick.add_argument("--frame", type=int, metavar="N", help="frame number (0-based)")
    pick.add_argument("--auto-frame", action="store_true",
                      help="the first frame after the markers stop sliding (marker count settles)")
    auto = parser.add_argument_group("--auto-frame search")
    auto.add_argument("--max-frames", type=int, default=300, metavar="N",
                      help="search the first N frames (default 300)")
    auto.add_argument("--settle-frames", type=int, default=5, metavar="N",
                      help="frames the count must stay still for (default 5)")
    auto.add_argument("--settle-tolerance", type=validation.fraction, default=0.02, metavar="F",
                      help="still = frame-to-frame change below F of the count (default 0.02)")
    add_threshold_argument(parser)
    from blendvision.commands.markeropts import add_marker_arguments

    add_marker_arguments(parser)
    parser.add_argument("--n-tracers", type=validation.whole_number, default=DEFAULT_N_TRACERS, metavar="N",
                        help=f"number of tracers (default {DEFAULT_N_TRACERS}, as chapter 4)")
    parser.add_argument("--grid-cells", default=",".join(map(str, DEFAULT_GRID_CELLS)), metavar="NX,NY",
                        help="grid over the bed: columns,rows (default %(default)s)")
    parser.add_argument("--seed", type=validation.seed, default=0, help="random seed of the placement (default 0)")
    bed = parser.add_argument_group("bed (the drum radius comes from the calibration)")
    bed.add_argument("--fill-fraction", type=float, default=EXPERIMENT_DRUM.fill_fraction, metavar="F",
                     help="fraction of the cross-section filled (default 1/3)")
    bed.add_argument("--surface-angle-deg", default="auto", metavar="DEG|auto",
                     help="the frame's free-surface inclination, degrees, positive rising to the right; "
                     "auto (default) fits it on the frame (blendvision.surface)")
    turn = parser.add_argument_group("simulation bed (tracers are turned about the drum axis onto it; one of)")
    pick = turn.add_mutually_exclusive_group()
    pick.add_argument("--target-surface-angle-deg", type=float, metavar="DEG",
                      help="surface angle of the simulation (simulate's summary: failure_angle_deg)")
    pick.add_argument("--preset", choices=sorted(PRESETS),
                      help="turn onto the failure angle of this preset (model.stability), as "
                      "`blendvision simulate --preset` will use")
    parser.add_argument("--rpm", type=validation.positive_float, default=None, metavar="RPM",
                        help="drum speed of the video (rev/min), recorded in seed.json: `simulate --tracers` "
                        "runs at it and refuses another --rpm; --preset's failure angle is taken at it")
    parser.add_argument("--fps", type=validation.positive_float, default=None,
                        help="frame rate; required for image folders, overrides the container's")
    parser.add_argument("-o", "--out", metavar="DIR",
                        help="output folder (default: <video stem>_seed next to the video)")
    add_overwrite_argument(parser)



def _grid(text: str) -> tuple[int, int]:
    try:
        values = tuple(int(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 2 or min(values) < 1:
        raise ValueError(f"--grid-cells expects two whole numbers >= 1, NX,NY, got {text!r}")
    return values[0], values[1]


def _surface_angle_deg(text: str) -> float | None:
    """--surface-angle-deg: a number in (-90, 90), or None for auto."""
    if text == "auto":
        return None
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not abs(value) < 90.0:
        raise ValueError(f"--surface-angle-deg must be 'auto' or a number in (-90, 90), got {text!r}")
    return value


def options_from_args(args: argparse.Namespace):
    """The :class:`~blendvision.pipelines.seed.SeedOptions` the flags describe."""
    from blendvision.commands.markeropts import marker_options_from_args
    from blendvision.pipelines.seed import SeedOptions

    return SeedOptions(
        frame=None if args.auto_frame else args.frame, max_frames=args.max_frames,
        settle_frames=args.settle_frames, settle_tolerance=args.settle_tolerance,
        threshold_gray=threshold_from_args(args), n_tracers=args.n_tracers, grid_cells=_grid(args.grid_cells),
        seed=args.seed, fill_fraction=args.fill_fraction, surface_angle_deg=_surface_angle_deg(args.surface_angle_deg),
        target_surface_angle_deg=args.target_surface_angle_deg, preset=args.preset, fps=args.fps, rpm=args.rpm,
        markers=marker_options_from_args(args),
    )


def run(args: argparse.Namespace) -> int:
    from blendvision.pipelines.seed import seed_from_video

    options = options_from_args(args)  # the memory bounds are checked here, before any work
    out = Path(args.out) if args.out else default_out_dir(args.video, "seed")
    od = output_dir(args, out, [args.video, args.calibration])  # --out checked, inputs hashed
    result = seed_from_video(args.video, args.calibration, options=options)
    result.save(od, parameters=cli_parameters(args))
    s = result.summary.details
    speed = "" if s["rpm"] is None else f", drum at {s['rpm']:g} rpm"
    print(f"Frame {s['frame']} (t = {s['time_s']:.3f} s{speed}): {s['marker_px_in_bed']} marker pixels in the bed "
          f"-> {s['n_tracers']} tracers in {s['cells_with_tracers']} cells. "
          f"Written to {out}/tracers.csv", file=sys.stdout)
    for warning in result.summary.warnings:  # also in seed.json["warnings"]
        print(f"warning: {warning}", file=sys.stderr)
    return 0
