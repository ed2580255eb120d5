"""The ``blendvision`` command line.

Thin by design: each sub-command lives in ``blendvision.commands.<name>`` and
exposes ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``.
This module only builds the parser, configures logging and turns exceptions
into one line on stderr with the documented exit codes:

* 0 success,
* 1 the analysis failed (``blendvision.commands.common.AnalysisError``) or the
  model could not produce a result (``model.ModelError``),
* 2 bad usage or bad input (argparse errors, ``ValueError``, ``OSError``: a missing
  file, a folder that cannot be written, an ``--out`` the output-folder contract refuses),
* 1 also when an input changed while the command ran (``blendvision.outputs.InputChangedError``),
* 130 interrupted (SIGINT), 143 terminated (SIGTERM); both clean up like a failure.

``--debug`` re-raises instead, so the full traceback is shown.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import os
import sys

# OpenCV's and FFmpeg's own console messages ("[ WARN:0@...] global cap.cpp ...", "[ffv1 @ ...]")
# would precede our one-line errors; the library turns their failures into exceptions and
# counts damaged frames itself. OpenCV's are turned off here (set OPENCV_LOG_LEVEL to see them);
# FFmpeg's are left at OpenCV's default (errors, on descriptor 2), where the analyze pipeline
# reads the decoder's errors from its one decode, and :func:`main` keeps them off the terminal
# (``--verbose --verbose`` logs them; blendvision.ffmpeglog).
os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")
import difflib
from collections.abc import Iterator, Sequence
from types import ModuleType
from typing import NoReturn

from blendvision import __version__

#: Sub-command modules, in the order ``--help`` lists them.
COMMANDS = (
    "synth",
    "window",
    "analyze",
    "flow",
    "calibrate",
    "seed",
    "simulate",
    "compare",
    "batch",
)

#: Bad usage or input: exit code 2. OSError covers the rest of the file-system errors
#: (a folder that cannot be written, a file that cannot be read).
INPUT_ERRORS = (ValueError, OSError)


def _load_commands(names: Sequence[str] = COMMANDS) -> dict[str, ModuleType]:
    """Import the command modules that exist (missing ones are skipped).

    A command module imports only argparse and leaf modules at its top (its help text and
    defaults); the science is imported inside ``add_arguments``/``run``, so start-up stays fast.
    """
    modules = {}
    for name in names:
        try:
            modules[name] = importlib.import_module(f"blendvision.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"blendvision.commands.{name}":
                raise
    return modules


class OneLineErrorParser(argparse.ArgumentParser):
    """argparse parser whose usage errors are one line on stderr (exit 2); usage via --help."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)\n")


def _epilog(module: ModuleType) -> str | None:
    example = getattr(module, "EXAMPLE", None)
    return f"example:\n  {example}" if example else None


def build_parser(*, only: str | None = None) -> argparse.ArgumentParser:
    """The full parser; with ``only``, the options of that sub-command alone are added (fast start-up)."""
    parser = OneLineErrorParser(
        prog="blendvision",
        description="Measure blending in rotating-drum blenders from video and "
        "predict it from material flow properties.",
        epilog="example:\n  blendvision analyze sample_frames/drum.avi --window sample_frames/window.json",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"blendvision {__version__}")
    parser.add_argument("--debug", action="store_true", help="show full tracebacks on errors")
    parser.add_argument(
        "-v", "--verbose", action="count", default=0, help="more log output (-v info, -vv debug)"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module in _load_commands().items():
        p = sub.add_parser(name, help=module.HELP, description=module.HELP, epilog=_epilog(module),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        if only is None or only == name:
            module.add_arguments(p)
        p.set_defaults(_run=module.run)
        parser._blendvision_subparsers = getattr(parser, "_blendvision_subparsers", {})  # type: ignore[attr-defined]
        parser._blendvision_subparsers[name] = p  # type: ignore[attr-defined]
    return parser


def _command_in(argv: Sequence[str]) -> str | None:
    """The sub-command named in ``argv`` (the first word that is not a global option)."""
    for token in argv:
        if token in COMMANDS:
            return token
        if not token.startswith("-"):
            return None
    return None


def _misspelled_option(parser: argparse.ArgumentParser, command: str | None, argv: Sequence[str]) -> str | None:
    """A one-line error for the first unknown ``--option`` in ``argv``, naming the closest known one."""
    subparsers = getattr(parser, "_blendvision_subparsers", {})
    known = set(parser._option_string_actions)
    if command is not None and command in subparsers:
        known |= set(subparsers[command]._option_string_actions)
    for token in argv:
        if token == "--":
            break
        if not token.startswith("--") or token == "--":
            continue
        name = token.split("=", 1)[0]
        if name in known or any(k.startswith(name) for k in known if k.startswith("--")):
            continue  # exact, or an abbreviation argparse accepts
        close = difflib.get_close_matches(name, sorted(k for k in known if k.startswith("--")), n=1, cutoff=0.6)
        hint = f"; did you mean {close[0]}?" if close else ""
        prog = f"blendvision {command}" if command else "blendvision"
        return f"{prog}: error: unrecognized option {name}{hint} (see {prog} --help)"
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the process exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    command = _command_in(argv)
    parser = build_parser(only=command or "")
    misspelled = _misspelled_option(parser, command, argv)
    if misspelled:
        print(misspelled, file=sys.stderr)
        return 2
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits 2 on usage errors, 0 on --help/--version
        return int(exc.code or 0)
    logging.basicConfig(
        level=(logging.WARNING, logging.INFO, logging.DEBUG)[min(args.verbose, 2)],
        format="%(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
        force=True,
    )
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    from blendvision.commands.common import AnalysisError
    from blendvision.outputs import SIGTERM_EXIT_CODE, InputChangedError, Terminated, terminate_like_interrupt
    from model import ModelError

    args.argv = ["blendvision", *argv]
    prefix = f"blendvision {args.command}: error:"
    try:
        with terminate_like_interrupt(), _ffmpeg_console_muted():  # SIGTERM cleans up like Ctrl-C
            return int(args._run(args) or 0)
    except INPUT_ERRORS as exc:
        if args.debug:
            raise
        print(f"{prefix} {_one_line(exc)}", file=sys.stderr)
        return 2
    except (AnalysisError, ModelError, InputChangedError) as exc:
        if args.debug:
            raise
        print(f"{prefix} {_one_line(exc)}", file=sys.stderr)
        return 1
    except Terminated:
        print(f"{prefix} terminated", file=sys.stderr)
        return SIGTERM_EXIT_CODE
    except KeyboardInterrupt:
        print(f"{prefix} interrupted", file=sys.stderr)
        return 130


@contextlib.contextmanager
def _ffmpeg_console_muted() -> Iterator[None]:
    """FFmpeg's console lines kept off standard error while a command runs (logged at debug level)."""
    from blendvision.ffmpeglog import DecoderTap

    tap = DecoderTap()
    try:
        with tap:
            yield
    finally:
        for message in tap.messages[:20]:
            logging.getLogger("blendvision.ffmpeg").debug("%s", message)


def _one_line(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    if isinstance(exc, FileNotFoundError) and exc.filename and exc.filename not in text:
        text = f"{text}: {exc.filename}"
    return " ".join(text.split())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
