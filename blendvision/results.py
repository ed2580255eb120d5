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

import json
import os
from collections.abc import Iterable, Mapping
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


class SavedResult:
    """Mixin of the frozen result dataclasses: ``save(out_dir)`` through OutputDir.

    A subclass defines :meth:`write` (the files) and :meth:`_inputs` (files to hash
    in the manifest) and carries its ``options`` (written as the manifest's parameters).
    The manifest's ``command`` (which output ``overwrite=True`` may replace) is the
    summary's, or :attr:`command` for a result without a summary.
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
        return out.dest
