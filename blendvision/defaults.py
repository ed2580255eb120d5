"""One home for every shared default (a leaf: imports nothing but ``os``, not even numpy).

Each number below is defined here once and imported wherever it is used: the CLI's
help texts, the options dataclasses of the library pipelines, the model and the
comparison. Sources are the dissertation's chapter 3 and chapter 4.
"""

from __future__ import annotations

import os

#: Chapter 3: grey levels 0..70 are marker (black sand, 10-55), above is white (120-240).
#: The marker rule itself is :func:`blendvision.markers.marker_mask` (``gray <= threshold``;
#: re-exported by :mod:`blendvision.concentration`).
MARKER_THRESHOLD_GRAY = 70

#: Camera transfer curves :mod:`blendvision.markers` knows (``--camera-encoding``); the
#: first is the default (video and phone cameras; machine-vision cameras are often linear).
CAMERA_ENCODINGS = ("srgb", "linear")

#: Marker loading of the dissertation's experiments: 5 % black sand (chapter 3).
MARKER_FRACTION = 0.05

#: The dissertation's blend level (chapter 4: blend times "at a variance of less than
#: 3 %"), read with the concentration in percent: 3 %^2 = 3e-4 in fraction units.
DISSERTATION_BLEND_VARIANCE = 3e-4

#: Default blend criterion: running variance below this fraction of the fully
#: segregated variance p(1-p) of the run's own mixed level p. It is the dissertation's
#: level made scale-free: 3e-4 / (0.05 * 0.95) = 0.63 % (see docs/methods.md).
BLEND_FRACTION = DISSERTATION_BLEND_VARIANCE / (MARKER_FRACTION * (1.0 - MARKER_FRACTION))

#: Pharmaceutical blend-uniformity practice: RSD at or below 5 %.
RSD_LIMIT = 0.05

#: Half width of the running window of eq. 3-1, seconds: the dissertation's +-300
#: frames at its camcorder's 30 fps. Frames or drum revolutions are alternatives
#: (:class:`blendvision.metrics.RunningWindow`).
HALF_WINDOW_S = 10.0

#: Sampling of simulated series and E(t), s: the dissertation's camcorder rate (30 fps).
SERIES_DT_S = 1.0 / 30.0

#: ``--auto-window``: the band below the detected free surface, in drum radii (depth,
#: thickness) and fractions of the surface from its lower end (span); docs/methods.md.
AUTO_WINDOW_OFFSET_RADII = 0.3
AUTO_WINDOW_THICKNESS_RADII = 0.1
AUTO_WINDOW_SPAN = (0.35, 0.65)

#: ``seed``: tracers placed from one frame (chapter 4 seeds 150) and the grid over the bed (columns, rows).
SEED_N_TRACERS = 150
SEED_GRID_CELLS = (20, 8)

#: ``flow``: a bed pixel flows when its velocity departs from the rigid rotation
#: omega x r by more than this fraction of the rim speed |omega| R.
FLOW_THRESHOLD_FRACTION = 0.25

#: ``compare``: verdict tolerances, relative to the measured value. The dissertation
#: states none (chapter 4 judges agreement by eye), so these are conventions
#: meant to be set per study. Blend time 15 %: the dissertation's blend times of
#: 35 s and 29 s at 0.10 and 0.15 % oil (chapter 4) differ by 17 %, so a model
#: that passes must at least tell neighbouring materials apart. Cycle time and
#: mixed level 10 %; peak widths and the variance decay rate, the least
#: constrained outputs of a model, 25 %.
COMPARE_TOLERANCES = {
    "cycle_time": 0.10,
    "blend_time": 0.15,
    "peak_width": 0.25,
    "mixed_level": 0.10,
    "decay_rate": 0.25,
}

#: ``compare --simulate``: a simulation it runs lasts the measured record plus this, s (in whole
#: seconds), so that the alignment's shift of the simulated clock leaves the record covered.
COMPARE_SIMULATION_MARGIN_S = 10.0

#: Two statements of one drum's speed agree when they differ by at most this fraction. A speed
#: given to one decimal, as chapter 3's 4.6 rpm, is uncertain by up to 0.05 / 4.6 = 1.1 %; 2 %
#: leaves that rounding twice over. ``compare`` warns of a larger mismatch between the measured
#: and the simulated run; ``simulate --tracers`` refuses an ``--rpm`` that differs more from the
#: speed ``seed`` recorded for the video.
RPM_TOLERANCE = 0.02

#: Version of the summary.json schema shared by every command (docs/formats.md).
SUMMARY_SCHEMA_VERSION = "1.1"

#: Parallel video decoders by default, and the environment variable that overrides it
#: (read by :func:`decoder_count`; here, not in ``_videodecode``, so that manifest.json can
#: record the count without importing the video reader).
DECODERS = 2
DECODERS_ENV = "BLENDVISION_DECODERS"


def decoder_count(decoders: int | None = None) -> int:
    """The number of parallel decoders: ``decoders``, else ``$BLENDVISION_DECODERS``, else ``DECODERS``."""
    name = "decoders"
    if decoders is None:
        text = os.environ.get(DECODERS_ENV, "").strip()
        if not text:
            return DECODERS
        name = f"environment variable {DECODERS_ENV}"
        try:
            decoders = int(text)
        except ValueError:
            raise ValueError(f"{name}={text!r} must be a whole number of decoders >= 1") from None
    if isinstance(decoders, bool) or not isinstance(decoders, int) or decoders < 1:
        raise ValueError(f"{name}={decoders!r} must be a whole number of decoders >= 1")
    return decoders
