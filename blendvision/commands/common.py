"""Shared plumbing for the sub-commands: default folders, option checks, progress.

Nothing scientific lives here. Every command that writes files does so through
:class:`blendvision.outputs.OutputDir` (re-exported here), the output-folder
contract shared with the Python API: see that module and docs/guarantees.md.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from blendvision.errors import AnalysisError  # noqa: F401  re-exported: the commands' historical home
from blendvision.outputs import (  # noqa: F401  re-exported: the commands' historical home
    InputChangedError,
    OutputDir,
    OutputRefused,
    check_out_dir,
    check_output_target,
    describe_input,
    sha256_file,
    to_jsonable,
)
from blendvision.progress import progress  # noqa: F401  re-exported


def default_out_dir(source: str | os.PathLike, suffix: str) -> Path:
    """Default output folder next to an input: ``<stem>_<suffix>``.

    A video ``data/run.avi`` gives ``data/run_<suffix>``; a frame folder
    ``data/frames`` gives ``data/frames_<suffix>``; a glob ``data/frames/*.png``
    gives ``data/frames_<suffix>`` (named after the folder the pattern lists).
    """
    p = Path(source)
    if p.is_dir():
        return p.parent / f"{p.name}_{suffix}"
    if any(ch in p.name for ch in "*?["):
        return p.parent.parent / f"{p.parent.resolve().name}_{suffix}"
    return p.parent / f"{p.stem}_{suffix}"


def check_positive(name: str, value: float | None) -> None:
    """Raise ValueError naming the option unless ``value`` is None or a finite number > 0."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive number, got {value:g}")


def cli_parameters(args: Any) -> dict[str, Any]:
    """The parsed flags of a command (argparse Namespace) for manifest.json."""
    return {k: v for k, v in vars(args).items() if not k.startswith("_") and k != "argv"}


def add_overwrite_argument(parser: argparse.ArgumentParser) -> None:
    """``--overwrite``: replace an earlier output of the same command in ``--out`` as a whole."""
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an earlier output of this command in the output folder as a whole "
                        "(refused without it; other folders that are not empty are always refused)")


def output_dir(args: argparse.Namespace, out: str | os.PathLike[str],
               inputs: Iterable[str | os.PathLike[str]] = ()) -> OutputDir:
    """The command's output folder, set up before the work: ``--out`` is checked against the
    output-folder contract (refused with exit code 2 before anything long runs) and the inputs
    are hashed from now on; the pipeline's ``result.save(...)`` then writes through it."""
    return OutputDir(out, argv=getattr(args, "argv", None), command=getattr(args, "command", None), inputs=inputs,
                     overwrite=getattr(args, "overwrite", False))
