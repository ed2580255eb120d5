"""One frame with the analysis window, as a Figure: the placement check of ``blendvision window``
for a notebook (nothing written, nothing shown until the notebook displays it).

:func:`show_window` counts the frame as :func:`blendvision.analyze_video` would with the same
options (:func:`blendvision.pipelines.markersetup.frame_concentration`) and draws the counted
marker pixels, the window and, where the analysis found them, the drum rim and free surface.
"""

from __future__ import annotations

import logging
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from blendvision.markers import check_threshold
from blendvision.pipelines.analyze import AnalyzeOptions
from blendvision.pipelines.markersetup import frame_concentration, marker_setup
from blendvision.pipelines.windows import AutoWindow, WindowSpec, resolve_window

if TYPE_CHECKING:
    from matplotlib.figure import Figure

log = logging.getLogger(__name__)

#: Colours (matplotlib RGB): the window outline and the counted marker pixels, as ``blendvision window`` draws them.
WINDOW_RGB = (0.0, 220 / 255, 0.0)
MARKER_RGB = (1.0, 0.0, 0.0)
#: Colours of the drum rim and the free surface.
RIM_COLOR = "tab:cyan"
SURFACE_COLOR = "tab:orange"


def show_window(source: str | os.PathLike[str], window: WindowSpec, frame: int = 0, *,
                options: AnalyzeOptions = AnalyzeOptions()) -> Figure:
    """Frame ``frame`` of ``source`` with the window and the marker pixels it counts, as a Figure.

    Parameters
    ----------
    source : path
        A video file, a folder of frames or a glob pattern.
    window : window file, AnalysisWindow, PolygonWindow, BandWindow or AutoWindow
        The analysis window (:mod:`blendvision.pipelines.windows`); an AutoWindow is placed
        from ``frame`` on.
    frame : int
        The frame's 0-based index.
    options : AnalyzeOptions
        As for :func:`blendvision.analyze_video`: threshold, marker rule, orientation, fps.
        The marker rule is decided on this frame, as an analysis starting here would decide it.

    Returns
    -------
    matplotlib.figure.Figure
        The frame (gray, 0 black) in pixel coordinates (x = column, y = row, pixel centres
        at whole numbers), the counted marker pixels in red, the window as a polygon patch
        labelled "window", and the drum rim and free surface (labelled lines) when the bed
        mask or the automatic window found them; the title gives the frame's time and
        concentration. Not drawn on screen, no file written (``fig.savefig`` writes one).

    Raises
    ------
    ValueError, FileNotFoundError
        No such frame, an unreadable source, a window outside the frame.
    """
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Polygon

    from blendvision.video import Orientation, read_frame

    o = options
    orientation = Orientation(flip=o.flip, rotate_deg=o.rotate_deg)  # type: ignore[arg-type]
    shown = read_frame(source, frame, fps=o.fps, orientation=orientation)
    height, width = shown.gray.shape[:2]
    win, auto_record = resolve_window(window, (width, height), video=source, fps=o.fps,
                                      orientation=orientation, first_frame=frame)
    setup = marker_setup(o.markers, source, shown.gray, win, threshold=check_threshold(o.threshold_gray),
                         orientation=orientation, rim_px=window.rim_px if isinstance(window, AutoWindow) else None)
    rgb = None
    if setup.classes is not None:
        from blendvision.video.color import read_color_frame

        rgb = read_color_frame(source, frame, fps=o.fps, orientation=orientation).gray
    row, counted = frame_concentration(setup, win, shown, rgb=rgb, encoding=o.markers.camera_encoding)
    for w in setup.warnings:
        log.warning("%s", w)

    fig = Figure(figsize=(7.0, 7.0 * height / width + 0.8), layout="constrained")
    ax = fig.add_subplot()
    gray = shown.gray
    top = np.iinfo(gray.dtype).max if np.issubdtype(gray.dtype, np.integer) else None
    ax.imshow(gray, cmap="gray", vmin=0, vmax=top, interpolation="nearest")
    overlay = np.zeros((height, width, 4))
    overlay[counted] = (*MARKER_RGB, 1.0)
    ax.imshow(overlay, interpolation="nearest")
    ax.add_patch(Polygon(np.asarray(win.polygon_px, float), closed=True, fill=False, edgecolor=WINDOW_RGB,
                         linewidth=1.5, label="window"))
    rim, surface = _rim_and_surface(setup.record.get("bed_mask") or auto_record or {})
    if rim is not None:
        ax.add_patch(Circle(rim[0], rim[1], fill=False, edgecolor=RIM_COLOR, linestyle="--", linewidth=1.0,
                            label="drum rim"))
    if surface is not None:
        (x0, y0), (x1, y1) = surface
        ax.plot([x0, x1], [y0, y1], color=SURFACE_COLOR, linewidth=1.0, label="free surface")
    ax.set_xlim(-0.5, width - 0.5)
    ax.set_ylim(height - 0.5, -0.5)
    ax.set_xlabel("x (px)")
    ax.set_ylabel("y (px)")
    ax.legend(loc="upper right", fontsize="small")
    ax.set_title(f"{Path(source).name}, frame {shown.index} (t = {shown.time_s:.3f} s): "
                 f"{row['marker_px']:.4g} marker px of {row['window_px']:.4g}, concentration {row['concentration']:.4f}",
                 fontsize="medium")
    return fig


def _rim_and_surface(record: dict[str, Any]) -> tuple[tuple[tuple[float, float], float] | None,
                                                     tuple[tuple[float, float], tuple[float, float]] | None]:
    """((centre, radius), surface endpoints on the rim) from a record with ``drum`` and ``surface``
    (the bed mask's, or the automatic window's); None for what it does not hold."""
    from blendvision.surface import DrumCircle, SurfaceLine

    drum_json, line_json = record.get("drum"), record.get("surface")
    if not drum_json:
        return None, None
    (cx, cy), radius = drum_json["centre_px"], drum_json["radius_px"]
    drum = DrumCircle(float(cx), float(cy), float(radius))
    rim = ((drum.centre_x_px, drum.centre_y_px), drum.radius_px)
    if not line_json:
        return rim, None
    line = SurfaceLine(angle_rad=math.radians(line_json["angle_deg"]), y_centre_px=float(line_json["y_centre_px"]),
                       centre_x_px=float(line_json["centre_x_px"]))
    try:
        return rim, line.endpoints(drum)
    except ValueError:  # the surface misses the rim: no line to draw
        return rim, None
