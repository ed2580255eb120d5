"""The calibration pipeline: pixel <-> drum coordinates from reference points on one frame.

:func:`calibrate_frame` reads one frame and builds a :class:`blendvision.calibration.Calibration`
from reference point pairs (similarity or affine least squares) or from the dissertation's bed
reference (the corner of the bed at the wall and the drum bottom, tables 4-1/4-2, eq. 4-1).
``blendvision calibrate`` is this call plus argument parsing and :meth:`CalibrationResult.save`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from blendvision.calibration import (
    RESIDUAL_REFUSE_RADII,
    RESIDUAL_WARN_RADII,
    Calibration,
    fit_calibration,
    from_bed_reference,
)
from blendvision.errors import AnalysisError
from blendvision.results import SavedResult
from model.params import EXPERIMENT_DRUM

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from blendvision.outputs import OutputDir

Point = tuple[float, float]


@dataclass(frozen=True, kw_only=True)
class CalibrateOptions:
    """Options of :func:`calibrate_frame` (the flags of ``blendvision calibrate``).

    Either ``point_pairs`` (two or more ``((px, py), (x_m, y_m))``) or ``corner_px`` (the bed
    corner's column, optionally with its row) and ``bottom_px`` (the drum bottom, pixels).
    ``axis_outside_frame``: accept a drum axis that maps outside the frame (a camera that sees
    only part of the drum, as chapter 3's saw "only the lower right corner"); refused otherwise.
    """

    frame: int = 0
    point_pairs: tuple[tuple[Point, Point], ...] = ()
    model: str = "similarity"
    mirrored: bool = False
    corner_px: tuple[float, ...] | None = None
    bottom_px: Point | None = None
    drum_radius_m: float = EXPERIMENT_DRUM.radius_m
    fill_fraction: float = EXPERIMENT_DRUM.fill_fraction
    surface_angle_deg: float = 0.0
    fps: float | None = None
    flip: str = "none"
    rotate_deg: int = 0
    axis_outside_frame: bool = False

    def __post_init__(self) -> None:
        if self.frame < 0:
            raise ValueError(f"--frame must be >= 0, got {self.frame}")
        if not (math.isfinite(self.drum_radius_m) and self.drum_radius_m > 0):
            raise ValueError(f"--drum-radius-m must be > 0, got {self.drum_radius_m:g}")
        if not 0.0 < self.fill_fraction < 1.0:
            raise ValueError(f"--fill-fraction must lie in (0, 1), got {self.fill_fraction:g}")
        if not abs(self.surface_angle_deg) < 90.0:
            raise ValueError(f"--surface-angle-deg must lie in (-90, 90), got {self.surface_angle_deg:g}")
        bed_form = self.corner_px is not None or self.bottom_px is not None
        if bed_form and self.point_pairs:
            raise ValueError("give either --point pairs or --corner and --bottom, not both")
        if bed_form and (self.corner_px is None or self.bottom_px is None):
            raise ValueError("the bed-reference form needs both --corner and --bottom")
        if not bed_form and len(self.point_pairs) < 2:
            raise ValueError(f"give two or more --point PX,PY:XM,YM pairs (or --corner and --bottom), "
                             f"got {len(self.point_pairs)}")

    def bed(self, epsilon_rad: float | None = None) -> Any:
        """The bed region of the drum/bed options (at ``epsilon_rad``, default the given surface angle)."""
        from blendvision.seeding import BedRegion

        eps = math.radians(self.surface_angle_deg) if epsilon_rad is None else epsilon_rad
        return BedRegion.from_fill(self.drum_radius_m, self.fill_fraction, epsilon_rad=eps)


@dataclass(frozen=True, kw_only=True)
class CalibrationResult(SavedResult):
    """The result of :func:`calibrate_frame`: the calibration, the frame and the bed it draws.

    ``warnings``: one-line warnings about the fit (:func:`fit_warnings`), also written to
    calibration.json's ``warnings``.
    """

    command: ClassVar[str] = "calibrate"  # manifest.json's command (this result has no summary)

    source: str
    calibration: Calibration
    gray: Any
    bed: Any
    options: CalibrateOptions
    warnings: tuple[str, ...] = ()

    def figures(self) -> dict[str, Figure]:
        return {"calibration.png": calibration_figure(self.gray, self.calibration, bed=self.bed)}

    def _record(self) -> dict[str, Any]:
        """calibration.json (this result's summary)."""
        return {**self.calibration.to_json(), "warnings": list(self.warnings)}

    def write(self, out: OutputDir) -> None:
        out.write_json("calibration.json", self._record())
        for name, fig in self.figures().items():
            out.write_figure(name, fig)

    def _inputs(self) -> list[str]:
        return [self.source]


def fit_warnings(calibration: Calibration, frame_size: tuple[int, int], *,
                 axis_outside_frame: bool = False) -> tuple[str, ...]:
    """Check a fitted calibration against its frame: refuse what maps no drum, warn of a loose fit.

    Raises AnalysisError when the drum axis maps outside the frame (unless
    ``axis_outside_frame``) or the rms residual exceeds :data:`RESIDUAL_REFUSE_RADII` of the
    drum radius. Returns the warnings: reference pixels outside the frame, a residual above
    :data:`RESIDUAL_WARN_RADII` of the radius.
    """
    width, height = frame_size
    cx, cy = calibration.centre_px
    radius_px = calibration.radius_px
    if not axis_outside_frame and not calibration.axis_in_frame(frame_size):
        hint = (" (--corner is the bed's corner to the right of --bottom in the upright view)"
                if calibration.model == "bed-reference" else "")
        raise AnalysisError(f"the drum axis maps to pixel ({cx:.1f}, {cy:.1f}), outside the {width}x{height} "
                            f"frame: check the reference points{hint}, or give --axis-outside-frame for a "
                            "camera that sees only part of the drum")
    share = calibration.residual_radii
    numbers = (f"rms residual {calibration.rms_residual_px:.3g} px is {100 * share:.3g} % of the drum radius "
               f"({radius_px:.1f} px)")
    if share > RESIDUAL_REFUSE_RADII:
        raise AnalysisError(f"the reference points fit no one drum: {numbers}, more than the "
                            f"{100 * RESIDUAL_REFUSE_RADII:g} % refused; check each point")
    warnings = []
    off = calibration.points_off_frame(frame_size)
    if off:
        warnings.append(f"reference pixel(s) {[[round(v, 1) for v in p] for p in off]} lie outside the "
                        f"{width}x{height} frame: check them if that was not intended")
    if share > RESIDUAL_WARN_RADII:
        warnings.append(f"{numbers}, more than {100 * RESIDUAL_WARN_RADII:g} %: the reference points agree less "
                        "well than the rim can be found; check them (--model affine for non-square pixels)")
    return tuple(warnings)


def calibrate_frame(source: str | os.PathLike[str], *,
                    options: CalibrateOptions) -> CalibrationResult:
    """Pixel <-> drum calibration from reference points on frame ``options.frame`` of ``source``.

    The bed in the figure is drawn at the surface angle the calibration was built with.

    Raises
    ------
    ValueError
        Reference points that give no map, or a map that puts the drum entirely off the frame.
    AnalysisError
        A drum axis outside the frame (without ``axis_outside_frame``), or reference points
        that fit no one drum (:func:`fit_warnings`).

    Examples
    --------
    >>> import blendvision as bv
    >>> r = bv.calibrate_frame("sample_frames/drum.avi", options=bv.CalibrateOptions(
    ...     corner_px=(225.84, 69.32), bottom_px=(143.5, 181.9), surface_angle_deg=33.0))  # doctest: +SKIP
    >>> r.calibration.px_per_m  # doctest: +SKIP
    """
    from blendvision.video import Orientation, read_frame

    o = options
    name = str(source)
    # the frame rate does not matter for one frame; a still-image folder still needs one
    fps = o.fps if o.fps is not None else (1.0 if Path(name).is_dir() or "*" in name else None)
    orientation = Orientation(flip=o.flip, rotate_deg=o.rotate_deg)  # type: ignore[arg-type]
    frame = read_frame(source, o.frame, fps=fps, orientation=orientation)
    height, width = frame.gray.shape
    orient: dict[str, Any] = {"flip": o.flip, "rotate_deg": o.rotate_deg}
    if o.corner_px is not None and o.bottom_px is not None:
        geometry = o.bed().geometry
        calibration = from_bed_reference(
            o.corner_px[0], o.bottom_px, an_m=geometry.an_m, beta0_rad=geometry.beta0_rad,
            surface_angle_rad=math.radians(o.surface_angle_deg),
            corner_y_px=o.corner_px[1] if len(o.corner_px) == 2 else None,
            mirrored=o.mirrored, frame_size=(width, height), **orient,
        )
    else:
        calibration = fit_calibration([p for p, _ in o.point_pairs], [m for _, m in o.point_pairs],
                                      drum_radius_m=o.drum_radius_m, model=o.model,  # type: ignore[arg-type]
                                      mirrored=o.mirrored, frame_size=(width, height), **orient)
    calibration.check_frame((width, height), warn_points=False)  # fit_warnings says it, after its refusals
    warnings = fit_warnings(calibration, (width, height), axis_outside_frame=o.axis_outside_frame)
    used = (calibration.reference or {}).get("surface_angle_rad")
    return CalibrationResult(source=name, calibration=calibration, gray=frame.gray, bed=o.bed(used), options=o,
                             warnings=warnings)


def calibration_figure(gray: Any, calibration: Calibration, *, bed: Any = None, title: str = "") -> Figure:
    """The frame with the drum wall (and bed) outline, centre and reference points drawn on it."""
    import numpy as np
    from matplotlib.figure import Figure

    height, width = gray.shape
    fig = Figure(figsize=(7.0, 7.0 * height / width + 0.6), layout="constrained")
    ax = fig.add_subplot()
    ax.imshow(gray, cmap="gray", vmin=0, vmax=255, interpolation="nearest")
    wall = calibration.drum_outline_px()
    ax.plot(wall[:, 0], wall[:, 1], color="lime", lw=1.2, label="drum wall")
    if bed is not None:
        outline = bed.outline_m()
        x, y = calibration.to_pixel(outline[:, 0], outline[:, 1])
        ax.plot(x, y, color="deepskyblue", lw=1.0, ls="--",
                label=f"bed (surface at {math.degrees(bed.epsilon_rad):.1f} deg)")
    cx, cy = calibration.centre_px
    ax.plot([cx], [cy], marker="+", color="lime", ms=12, ls="none", label="drum axis")
    if calibration.points_px:
        given = np.asarray(calibration.points_px)
        mapped = np.column_stack(calibration.to_pixel(*np.asarray(calibration.points_m).T))
        ax.plot(given[:, 0], given[:, 1], "x", color="red", ms=9, label="reference pixels")
        ax.plot(mapped[:, 0], mapped[:, 1], "o", mfc="none", color="yellow", ms=9, label="fitted")
    ax.set_xlim(-0.5, width - 0.5)
    ax.set_ylim(height - 0.5, -0.5)
    ax.set_xlabel("x (px, column)")
    ax.set_ylabel("y (px, row)")
    ax.set_title(title or f"{calibration.model} calibration, {calibration.px_per_m:.0f} px/m, "
                 f"rms residual {calibration.rms_residual_px:.2f} px", fontsize=9)
    ax.legend(loc="upper right", fontsize=7, framealpha=0.7)
    return fig
