"""What every pipeline returns: a summary in the shared, versioned schema, and a saved result.

:class:`Summary` is the one summary.json schema of all commands (docs/formats.md,
``blendvision/schemas/summary.schema.json``): ``schema_version``, ``command`` and a
``warnings`` list of one-line strings, the command's own keys in between, and the
shared key names ``rpm`` (drum speed, rev/min, or null) and ``half_window``
(running window of eq. 3-1, with ``seconds``) wherever they apply.

:class:`SavedResult` gives a result ``save(out_dir)``: its files are written through
:class:`blendvision.outputs.OutputDir` (the output-folder contract: atomic, never over a
user's files, with ``manifest.json``), the same files the command line writes.
"""

from __future__ import annotations

import html
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from blendvision import defaults

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from blendvision.outputs import OutputDir


def summary_dict(command: str, details: Mapping[str, Any], warnings: Iterable[str] = ()) -> dict[str, Any]:
    """A summary in the shared schema: schema_version, command, ``details`` in order, warnings (JSON-able).

    ``warnings`` and any ``details["warnings"]`` are merged (duplicates dropped), so a branch
    that adds its own warnings key keeps it.
    """
    from blendvision.outputs import to_jsonable

    rest = dict(details)
    given = list(warnings)
    extra = rest.pop("warnings", None) or []
    return to_jsonable({
        "schema_version": defaults.SUMMARY_SCHEMA_VERSION,
        "command": command,
        **rest,
        "warnings": [*given, *[w for w in extra if w not in given]],
    })


@dataclass(frozen=True, kw_only=True)
class Summary:
    """A command's summary in the shared schema.

    Parameters
    ----------
    details : mapping
        The command's keys, in the order they are written (documented per command
        in docs/formats.md). Values are JSON-able after
        :func:`blendvision.outputs.to_jsonable` (NaN becomes null).
    warnings : tuple of str
        One-line warnings about the run (also printed by the CLI).
    """

    command: ClassVar[str] = ""
    details: Mapping[str, Any] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """The summary as a JSON-able dict: schema_version, command, the keys, warnings."""
        return summary_dict(self.command, self.details, self.warnings)

    def to_json(self) -> str:
        """The summary.json text (indented, no NaN), as written to disk."""
        return json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n"

    def __getitem__(self, key: str) -> Any:
        """``summary["key"]``: a key of the written summary (``to_dict()``)."""
        return self.to_dict()[key]


#: The headline numbers of each command's result, shown by its ``_repr_html_`` (a notebook's view):
#: (quantity, key in the written summary, dotted for nested keys, unit, what a null means).
HEADLINES: dict[str, tuple[tuple[str, str, str, str], ...]] = {
    "analyze": (
        ("video", "video", "", ""),
        ("frames analysed", "frames_analysed", "", ""),
        ("duration", "duration_s", "s", ""),
        ("frame rate", "fps", "frame/s", ""),
        ("drum speed", "rpm", "rev/min", "not given"),
        ("mixed level", "mixed_level", "1", ""),
        ("cycle time (dominant period)", "cycle_time_s", "s", "no period above the noise"),
        ("blend time (variance)", "blend_time.time_s", "s", "not reached"),
        ("blend time (RSD)", "rsd_blend_time.time_s", "s", "not reached"),
        ("running window, half width", "half_window.seconds", "s", ""),
    ),
    "flow": (
        ("video", "video", "", ""),
        ("frames", "frames.count", "", ""),
        ("drum speed", "rpm", "rev/min", ""),
        ("drum speed, standard uncertainty", "rpm_std", "rev/min", ""),
        ("direction", "direction", "", ""),
        ("drum radius", "drum.radius_px", "px", ""),
        ("surface angle", "surface.angle_deg", "deg", ""),
        ("flowing layer at the centre", "delta0_px", "px", ""),
        ("fastest surface speed", "max_surface_speed_px_s", "px/s", ""),
    ),
    "seed": (
        ("video", "video", "", ""),
        ("frame", "frame", "", ""),
        ("time", "time_s", "s", ""),
        ("drum speed", "rpm", "rev/min", "not given"),
        ("tracers", "n_tracers", "", ""),
        ("marker area", "marker_area_m2", "m²", ""),
        ("tracer surface angle", "tracer_surface_angle_deg", "deg", ""),
    ),
    "simulate": (
        ("preset", "preset", "", "custom"),
        ("flow model", "model", "", ""),
        ("transport", "transport", "", ""),
        ("regime", "regime", "", ""),
        ("drum speed", "rpm", "rev/min", ""),
        ("flowing layer at the centre", "delta0_m", "m", ""),
        ("surface speed", "surface_speed_m_s", "m/s", ""),
        ("mean residence time", "mean_residence_time_s", "s", ""),
        ("cycle time", "cycle_time_s", "s", "no period"),
        ("blend time (variance)", "blend_time.time_s", "s", "not reached"),
        ("mixed level", "mixed_level", "1", ""),
    ),
    "calibrate": (
        ("model", "model", "", ""),
        ("drum radius", "drum_radius_m", "m", ""),
        ("scale", "px_per_m", "px/m", ""),
        ("drum axis", "centre_px", "px", ""),
        ("rms residual", "rms_residual_px", "px", ""),
        ("flip", "flip", "", ""),
        ("rotation", "rotate_deg", "deg", ""),
    ),
}


def _lookup(record: Mapping[str, Any], key: str) -> tuple[bool, Any]:
    """(found, value) of a dotted ``key`` in ``record``."""
    value: Any = record
    for part in key.split("."):
        if not isinstance(value, Mapping) or part not in value:
            return False, None
        value = value[part]
    return True, value


def _shown(value: Any) -> str:
    """A summary value as text: numbers to 4 significant digits, lists as ``(a, b)``."""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return f"{value:.4g}" if math.isfinite(value) else str(value)
    if isinstance(value, (list, tuple)):
        return "(" + ", ".join(_shown(v) for v in value) + ")"
    return str(value)


def headline_rows(command: str | None, record: Mapping[str, Any]) -> list[tuple[str, str, str]]:
    """(quantity, value, unit) of the command's :data:`HEADLINES` found in ``record``, as text."""
    rows = []
    for label, key, unit, null in HEADLINES.get(command or "", ()):
        found, value = _lookup(record, key)
        if found:
            rows.append((label, (null or "-") if value is None else _shown(value), "" if value is None else unit))
    return rows


def html_table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    """An HTML table of text cells, every cell escaped."""
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def warnings_html(warnings: Sequence[str]) -> str:
    """The warnings as a collapsed list (escaped); empty text when there are none."""
    if not warnings:
        return ""
    items = "".join(f"<li>{html.escape(w)}</li>" for w in warnings)
    return f"<details><summary>{len(warnings)} warning{'s' if len(warnings) > 1 else ''}</summary><ul>{items}</ul></details>"


class SavedResult:
    """Mixin of the frozen result dataclasses: ``save(out_dir)`` through OutputDir, and a notebook view.

    A subclass defines :meth:`write` (the files) and :meth:`_inputs` (files to hash
    in the manifest) and carries its ``options`` (written as the manifest's parameters).
    The manifest's ``command`` (which output ``overwrite=True`` may replace) is the
    summary's, or :attr:`command` for a result without a summary.

    ``_repr_html_`` (what Jupyter shows for a result) is a table of the headline numbers
    with their units (:data:`HEADLINES`, read from the written summary, :meth:`_record`),
    the warnings, and the folder the result was last saved to (:attr:`saved_to`).
    """

    #: The command whose output this is, when the result has no summary naming it.
    command: ClassVar[str] = ""

    def _command(self) -> str | None:
        return getattr(getattr(self, "summary", None), "command", "") or self.command or None

    def write(self, out: OutputDir) -> None:  # pragma: no cover - every subclass defines it
        raise NotImplementedError

    def _inputs(self) -> Iterable[str | os.PathLike[str]]:
        return ()

    def _parameters(self, given: Mapping[str, Any] | None) -> dict[str, Any]:
        from blendvision.outputs import to_jsonable

        options = getattr(self, "options", None)
        return {**(given or {}), "options": None if options is None else to_jsonable(options)}

    def figures(self) -> dict[str, Figure]:
        """The result's figures by file name (matplotlib Figures, not drawn on screen)."""
        return {}

    @property
    def saved_to(self) -> Path | None:
        """The folder the last :meth:`save` of this result wrote (absolute), None before.

        Where a result went, not what it is: not a field, so equality, ``replace`` and
        the files ignore it.
        """
        return self.__dict__.get("_saved_to")

    def _record(self) -> Mapping[str, Any]:
        """The result's written summary (summary.json, seed.json ...) as a dict; {} without one."""
        summary = getattr(self, "summary", None)
        return summary.to_dict() if isinstance(summary, Summary) else {}

    def _html_body(self) -> str:
        """The notebook view's body: the headline table and the warnings."""
        record = self._record()
        rows = headline_rows(self._command(), record)
        table = html_table(("quantity", "value", "unit"), rows) if rows else ""
        return table + warnings_html([str(w) for w in record.get("warnings", [])])

    def _repr_html_(self) -> str:
        """The result in a notebook: what it is, its headline numbers with units, warnings, where it was saved."""
        command = self._command()
        title = f"<strong>{html.escape(type(self).__name__)}</strong>"
        if command:
            title += f" (<code>blendvision {html.escape(command)}</code>)"
        saved = self.saved_to
        where = (f"saved to <code>{html.escape(str(saved))}</code>" if saved is not None
                 else "not saved: <code>save(out_dir)</code> writes its files")
        return f"<div><p>{title}</p>{self._html_body()}<p>{where}</p></div>"

    def save(self, out_dir: str | os.PathLike[str] | OutputDir, *, argv: list[str] | None = None,
             parameters: Mapping[str, Any] | None = None, overwrite: bool = False) -> Path:
        """Write the result's files into ``out_dir`` atomically (plus manifest.json); returns it.

        The output-folder contract of :mod:`blendvision.outputs` applies (docs/guarantees.md):
        a new or empty folder is used; a folder holding an earlier output of the same
        command is replaced as a whole, only with ``overwrite=True``; any other folder that
        is not empty, an input, or a folder holding or inside an input is refused
        (:class:`blendvision.outputs.OutputRefused`, a ``ValueError``). A SIGTERM while the
        files are written cleans up like Ctrl-C.

        ``out_dir`` may also be an :class:`~blendvision.outputs.OutputDir` built before the
        computation (the CLI does so: ``--out`` is checked and the inputs hashed before the
        work, and checked unchanged before the files are committed). ``argv``: the command
        line recorded in the manifest (default: the Python call); ``parameters``: recorded
        in the manifest beside the options (the CLI's flags).
        """
        from blendvision.outputs import OutputDir, terminate_like_interrupt

        if isinstance(out_dir, OutputDir):
            out = out_dir
            out.parameters = self._parameters(parameters)
        else:
            command = self._command()
            out = OutputDir(out_dir, argv=argv or [f"blendvision.{command or 'api'} (Python API)"], command=command,
                            inputs=list(self._inputs()), parameters=self._parameters(parameters),
                            overwrite=overwrite)
        with terminate_like_interrupt(), out:
            self.write(out)
        object.__setattr__(self, "_saved_to", Path(os.path.abspath(out.dest)))  # not a field: see saved_to
        return out.dest
