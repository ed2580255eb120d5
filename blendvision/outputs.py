"""The output-folder contract, input provenance and clean termination (no science here).

Every command, and the Python API, writes its results through :class:`OutputDir`:

* ``--out`` is checked before any work (:func:`check_output_target`): a new or empty
  folder is fine; a folder holding an earlier output of the *same* command (its
  ``manifest.json`` says so, and it holds nothing else) is replaced as a whole, but
  only with ``overwrite=True``; anything else that is not empty, an input folder or
  anything inside one, a folder holding an input, or an input file are refused
  (:class:`OutputRefused`, a ``ValueError``: exit code 2).
* Files are written into a staging folder on the destination's own file system
  (next to it, or inside it when ``--out`` is a mount point), and the staging folder
  is renamed into place as a whole when the command succeeded; on any failure,
  interruption or SIGTERM it is deleted and ``--out`` is left as it was. No file of
  an earlier run survives a rerun. A user's folder is never deleted: only an earlier
  output whose every entry its manifest lists.
* The staging folder is private (0700) while it is written; the output folder it
  becomes has the permissions a new folder gets under the user's umask (0755 with
  umask 022, 0750 with 027, 0700 with 077: :func:`published_mode`), and its files those
  of a new file (0644, 0640, 0600). Nothing is ever opened wider than the umask allows.
* Inputs are hashed (SHA-256) when the output folder is set up, before the
  computation reads them, and checked again before the results are committed: an
  input that changed in between raises :class:`InputChangedError` (exit code 1).
  ``manifest.json`` records the inputs (every file of a folder or glob, with its
  hash), the command line, the parameters, the library versions, the decoder count,
  the platform, the working directory and the code's git commit.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import glob as _glob
import hashlib
import json
import math
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from importlib import metadata
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any, TypeVar

from blendvision import __version__
from blendvision.defaults import DECODERS_ENV, decoder_count

if TYPE_CHECKING:
    import pandas as pd

T = TypeVar("T")

#: Name of the manifest every output folder carries.
MANIFEST = "manifest.json"
#: Prefix of staging folders (short, so a 250-character --out name still fits NAME_MAX).
STAGE_PREFIX = ".blendvision-partial-"
#: Prefix under which an earlier output is parked while the new one takes its place.
OLD_PREFIX = ".blendvision-old-"
#: Exit code of a run ended by SIGTERM (128 + 15, the shell convention).
SIGTERM_EXIT_CODE = 128 + signal.SIGTERM
#: Libraries whose versions the manifest records (distribution names).
LIBRARIES = ("opencv-python-headless", "opencv-python", "numpy", "scipy", "pandas", "matplotlib")


class OutputRefused(ValueError):
    """``--out`` cannot be used without losing a file or mixing results (exit code 2)."""


class InputChangedError(RuntimeError):
    """An input changed while the command ran; the results describe no single input (exit code 1)."""


class Terminated(KeyboardInterrupt):
    """Raised in the main thread by SIGTERM (see :func:`terminate_like_interrupt`).

    A ``KeyboardInterrupt`` subclass, so every clean-up that runs on Ctrl-C
    (staging folders, temporary folders) also runs on SIGTERM.
    """


# ------------------------------------------------------------------ signals

def _raise_terminated(signum: int, frame: FrameType | None) -> None:
    raise Terminated(f"terminated by signal {signum}")


@contextlib.contextmanager
def terminate_like_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises :class:`Terminated` in the main thread.

    Outside the main thread (where Python cannot install handlers) it does nothing.
    The previous handler is restored on exit.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Block SIGINT and SIGTERM (delivered after the block) while the outputs are committed."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    blocked = {signal.SIGINT, signal.SIGTERM}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, blocked)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


# ------------------------------------------------------------------ hashing and provenance

def sha256_file(path: str | os.PathLike, *, chunk_bytes: int = 1 << 20) -> str:
    """SHA-256 hex digest of a file, read in chunks (constant memory)."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk_bytes):
            digest.update(block)
    return digest.hexdigest()


def _is_glob(path: str | os.PathLike) -> bool:
    return any(ch in os.fspath(path) for ch in "*?[")


def input_files(path: str | os.PathLike) -> list[Path]:
    """The files an input names: itself, a folder's files, or a glob's matches (sorted)."""
    if _is_glob(path):
        return sorted(Path(q) for q in _glob.glob(os.fspath(path)) if Path(q).is_file())
    p = Path(path)
    if p.is_dir():
        return sorted(q for q in p.iterdir() if q.is_file())
    return [p]


def describe_input(path: str | os.PathLike) -> dict[str, Any]:
    """Path, size and SHA-256 of an input file; for a folder or glob, of every file it holds.

    A folder or glob also gets one combined ``sha256`` over its files' names and hashes.
    """
    p = Path(path)
    if p.is_dir() or _is_glob(path):
        files = input_files(path)
        listed: list[dict[str, Any]] = [{"name": q.name if p.is_dir() else str(q), "size_bytes": q.stat().st_size,
                   "sha256": sha256_file(q)} for q in files]
        digest = hashlib.sha256()
        for item, q in zip(listed, files):
            digest.update(q.name.encode())
            digest.update(str(item["sha256"]).encode())
        return {"path": str(p), "files": len(files), "size_bytes": sum(int(f["size_bytes"]) for f in listed),
                "sha256": digest.hexdigest(), "listing": listed}
    return {"path": str(p), "size_bytes": p.stat().st_size, "sha256": sha256_file(p)}


def _stat_key(path: Path) -> tuple[int, ...]:
    st = path.stat()
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)


def input_state(path: str | os.PathLike) -> tuple[tuple[str, tuple[int, ...]], ...]:
    """Identity of an input's files (device, inode, size, mtime, ctime): any write or rename changes it.

    ``ctime`` cannot be set back by a user, so an unchanged state means unchanged content.
    """
    return tuple((str(q), _stat_key(q)) for q in input_files(path))


def library_versions() -> dict[str, str | None]:
    """Versions of the installed libraries results depend on, and OpenCV's FFmpeg build."""
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in LIBRARIES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    try:
        import cv2

        versions["opencv"] = cv2.__version__
        versions["ffmpeg"] = ffmpeg_build(cv2.getBuildInformation())
    except ImportError:  # pragma: no cover - OpenCV is a dependency
        versions["opencv"] = None
    return versions


def ffmpeg_build(build_information: str) -> str | None:
    """The FFmpeg libraries' versions from ``cv2.getBuildInformation()``, e.g.
    ``"avcodec 59.37.100, avformat 59.27.100, ..."``; None when OpenCV was built without FFmpeg."""
    found: list[str] = []
    in_video_io = False
    for raw in build_information.splitlines():
        line = raw.strip()
        if line.startswith("Video I/O"):
            in_video_io = True
            continue
        if in_video_io and line.startswith("FFMPEG:") and "NO" in line.split(":", 1)[1].split():
            return None
        if in_video_io and line.startswith(("avcodec:", "avformat:", "avutil:", "swscale:", "avresample:")):
            name, value = line.split(":", 1)
            version = value.replace("YES", "").strip(" ()")
            found.append(f"{name} {version}".strip())
    return ", ".join(found) or None


def code_commit() -> str:
    """The git commit of the blendvision code being run (``+dirty`` if modified), else ``"unknown"``."""
    package = Path(__file__).resolve().parent
    try:
        top = subprocess.run(["git", "-C", str(package), "rev-parse", "--show-toplevel"], capture_output=True,
                             text=True, timeout=10, check=True).stdout.strip()
        if Path(top).resolve() != package.parent:
            return "unknown"  # installed inside somebody else's repository
        commit = subprocess.run(["git", "-C", top, "rev-parse", "HEAD"], capture_output=True, text=True,
                                timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", top, "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return f"{commit}+dirty" if dirty else commit or "unknown"


def decoders_record() -> dict[str, Any]:
    """The decoder count video reading uses, and the environment variable that set it."""
    try:
        count: int | None = decoder_count()
    except ValueError:
        count = None
    return {"count": count, "env": DECODERS_ENV, "env_value": os.environ.get(DECODERS_ENV)}


def environment_record() -> dict[str, Any]:
    """What the manifest records about the machine and code (besides inputs and parameters)."""
    return {
        "libraries": library_versions(),
        "decoders": decoders_record(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "working_directory": os.getcwd(),
        "code_commit": code_commit(),
    }


def _in_background(fn: Callable[[], T]) -> Callable[[], T]:
    """Start ``fn()`` in a daemon thread; the returned function waits for its result (or
    re-raises its exception). A daemon, so a failed command does not wait for it at exit."""
    box: dict[str, Any] = {}

    def run() -> None:
        try:
            box["value"] = fn()
        except BaseException as exc:  # re-raised by result()
            box["error"] = exc

    thread = threading.Thread(target=run, name="blendvision-hash", daemon=True)
    thread.start()

    def result() -> T:
        thread.join()
        if "error" in box:
            raise box["error"]
        return box["value"]

    return result


def to_jsonable(value: Any) -> Any:
    """Convert dataclasses, numpy scalars/arrays, paths and NaN into JSON-safe values.

    NaN and infinities become ``None`` (JSON has no NaN).
    """
    import numpy as np  # here, not at the top: the CLI starts without numpy/pandas
    import pandas as pd

    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return to_jsonable(dataclasses.asdict(value))
    if isinstance(value, Mapping):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, set)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, os.PathLike):
        return str(value)
    if isinstance(value, pd.DataFrame):
        return to_jsonable(value.to_dict(orient="records"))
    return value


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


# ------------------------------------------------------------------ permissions

#: Where Linux states the process's umask without changing it (kernel 4.7 and later).
_PROC_STATUS = "/proc/self/status"


def umask() -> int:
    """The process's file-mode creation mask (e.g. ``0o022``).

    Read from /proc where it is stated; elsewhere ``os.umask`` is the only way, which sets
    a mask to read the old one: it sets 077 for that instant, so a file another thread
    creates meanwhile is at worst more private, never less.
    """
    try:
        with open(_PROC_STATUS) as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o077)
    os.umask(mask)
    return mask


def published_mode(*, folder: bool) -> int:
    """Permission bits of a new folder (0777) or file (0666) under the umask: 0755 / 0644 with umask 022."""
    return (0o777 if folder else 0o666) & ~umask()


def publish(path: str | os.PathLike[str], *, folder: bool) -> None:
    """Give a finished output that was private while it was written (``mkdtemp``'s 0700,
    ``mkstemp``'s 0600) the permissions of :func:`published_mode`, before it is renamed
    into place. Only the rwx bits change: a set-group-ID bit inherited from a shared
    parent folder stays."""
    special = os.stat(path).st_mode & 0o7000
    os.chmod(path, special | published_mode(folder=folder))


# ------------------------------------------------------------------ the --out checks

def check_out_dir(dest: str | os.PathLike) -> Path:
    """Check that the output folder ``dest`` can be created; returns it as a Path.

    Raises NotADirectoryError when ``dest`` or one of its existing parents is a
    file, and PermissionError when the nearest existing parent is not writable,
    so a command can refuse a bad ``--out`` before a long analysis.
    """
    path = Path(dest)
    if path.exists() and not path.is_dir():
        raise NotADirectoryError(f"--out {path} exists and is not a folder")
    ancestor = path.resolve().parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise NotADirectoryError(f"--out {path}: {ancestor} is a file, not a folder")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise PermissionError(f"--out {path}: cannot write in {ancestor}")
    return path


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def _input_roots(inputs: Iterable[str | os.PathLike]) -> list[tuple[str, Path, bool]]:
    """(as given, resolved path, is a folder) of each input; a glob counts as its folder."""
    roots = []
    for given in inputs:
        p = Path(given)
        if _is_glob(given):
            roots.append((os.fspath(given), p.parent.resolve(), True))
        elif p.exists():
            roots.append((os.fspath(given), p.resolve(), p.is_dir()))
    return roots


def check_not_an_input(target: str | os.PathLike, inputs: Iterable[str | os.PathLike], *,
                       option: str = "--out") -> None:
    """Refuse an output ``target`` that is an input file, or lies in (or holds) an input folder."""
    t = Path(target).resolve()
    for given, root, is_dir in _input_roots(inputs):
        if t == root:
            raise OutputRefused(f"{option} {target} is the input {given}: choose another {option}")
        if is_dir and _inside(t, root):
            raise OutputRefused(f"{option} {target} lies inside the input folder {given}: choose another {option}")
        if _inside(root, t):
            raise OutputRefused(f"{option} {target} holds the input {given}: choose another {option}")


def read_manifest(folder: Path) -> dict[str, Any] | None:
    """The folder's manifest.json as a dict, or None when it has none (or it is unreadable)."""
    try:
        data = json.loads((folder / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def manifest_command(manifest: Mapping[str, Any]) -> str | None:
    """The command that wrote a manifest (``command``, else the command line's second word)."""
    command = manifest.get("command")
    if isinstance(command, str):
        return command
    line = manifest.get("command_line")
    if isinstance(line, list) and len(line) > 1 and isinstance(line[1], str) \
            and Path(str(line[0])).name == "blendvision":
        return line[1]
    return None


def _visible(folder: Path) -> list[Path]:
    return sorted(q for q in folder.iterdir() if not q.name.startswith((STAGE_PREFIX, OLD_PREFIX)))


def check_output_target(dest: str | os.PathLike, *, command: str | None, inputs: Iterable[str | os.PathLike] = (),
                        overwrite: bool = False) -> bool:
    """Check ``--out`` before any work; returns True when it holds an earlier output to replace.

    Raises
    ------
    NotADirectoryError, PermissionError
        ``dest`` is a file, lies under a file, or cannot be written.
    OutputRefused
        ``dest`` is not empty and is not an earlier output of ``command`` (or is one,
        without ``overwrite``); or it is, lies in, or holds an input.
    """
    path = check_out_dir(dest)
    check_not_an_input(path, inputs)
    if not path.is_dir():
        return False
    entries = _visible(path)
    if not entries:
        return False
    manifest = read_manifest(path)
    who = "" if command is None else f"`blendvision {command}` "
    if manifest is None:
        raise OutputRefused(f"--out {dest} is a folder that is not empty and holds no blendvision output "
                            "(no manifest.json): choose a new or empty folder")
    made_by = manifest_command(manifest)
    if made_by != command:
        raise OutputRefused(f"--out {dest} holds the output of `blendvision {made_by or 'unknown'}`, not of "
                            f"{who or 'this command '}: choose a new or empty folder")
    listed = manifest.get("outputs")
    listed_names = set(listed) if isinstance(listed, list) else set()
    extra = [q.name for q in entries if q.name != MANIFEST and q.name not in listed_names]
    if extra:
        raise OutputRefused(f"--out {dest} holds an earlier {who}output and also files it did not write "
                            f"({', '.join(extra[:3])}{', ...' if len(extra) > 3 else ''}): choose a new or "
                            "empty folder")
    if not overwrite:
        raise OutputRefused(f"--out {dest} holds an earlier {who}output: give --overwrite to replace it "
                            "as a whole, or choose a new folder")
    return True


def check_output_file(target: str | os.PathLike, *, inputs: Iterable[str | os.PathLike] = (),
                      overwrite: bool = False, option: str = "-o") -> Path:
    """Check a single output file (``window -o``): never an input; an existing file only with ``overwrite``."""
    path = Path(target)
    check_not_an_input(path, inputs, option=option)
    if path.is_dir():
        raise OutputRefused(f"{option} {target} is a folder, not a file")
    if path.exists() and not overwrite:
        raise OutputRefused(f"{option} {target} exists: give --overwrite to replace it, or choose another name")
    return path


def check_output_name(name: str, *, option: str) -> str:
    """A file name to write inside the output folder: one path component, no separators or ``..``."""
    if not name or name in (".", "..") or "/" in name or "\\" in name or "\0" in name:
        raise ValueError(f"{option} must be a plain file name (no folders), got {name!r}")
    return name


def _is_mount(path: Path) -> bool:
    return path.is_dir() and (os.path.ismount(path) or path.stat().st_dev != path.resolve().parent.stat().st_dev)


# ------------------------------------------------------------------ the output folder

class OutputDir:
    """Write a command's outputs atomically into ``dest`` (see the module docstring).

    Construct it before the computation (``--out`` is checked and the inputs are
    hashed then); write through it as a context manager (:meth:`path`,
    :meth:`write_csv`, :meth:`write_json`, :meth:`write_figure`). On a clean exit
    ``manifest.json`` is added and the staging folder takes the place of ``dest``
    as a whole; on an exception the staging folder is deleted and ``dest`` is left
    as it was.
    """

    def __init__(
        self,
        dest: str | os.PathLike,
        *,
        argv: Sequence[str] | None = None,
        inputs: Iterable[str | os.PathLike] = (),
        parameters: Mapping[str, Any] | None = None,
        command: str | None = None,
        overwrite: bool = False,
    ) -> None:
        self.argv = list(sys.argv if argv is None else argv)
        if command is None and len(self.argv) > 1 and Path(self.argv[0]).name == "blendvision":
            command = self.argv[1]
        self.command = command
        self.inputs = [Path(p) for p in inputs]
        self.dest = Path(dest)
        self._replace = check_output_target(self.dest, command=command, inputs=self.inputs, overwrite=overwrite)
        self.parameters = dict(parameters or {})
        self.extra: dict[str, Any] = {}
        self._stage: Path | None = None
        self._start = _now()
        self._t0 = time.perf_counter()
        present = [p for p in self.inputs if p.exists() or _is_glob(p)]
        self._states = {str(p): input_state(p) for p in present}
        # hash the inputs now, while the command computes (hashlib releases the GIL); a file whose
        # state moved before its hash was done is marked, as its hash may not be what was opened
        self._described = _in_background(lambda: [self._hash_as_opened(p) for p in present])

    def _hash_as_opened(self, path: Path) -> dict[str, Any]:
        described = describe_input(path)
        if input_state(path) != self._states[str(path)]:
            described["changed_while_hashing"] = True
        return described

    def __enter__(self) -> OutputDir:
        target = self.dest.resolve()
        self._in_place = target.is_dir() and _is_mount(target)  # a mount point cannot be renamed
        home = target if self._in_place else target.parent
        try:
            home.mkdir(parents=True, exist_ok=True)
            self._stage = Path(tempfile.mkdtemp(prefix=STAGE_PREFIX, dir=home))
        except OSError as exc:
            raise PermissionError(f"--out {self.dest}: cannot write there ({exc.strerror or exc})") from exc
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: Any) -> None:
        assert self._stage is not None
        try:
            if exc_type is None:
                self._write_manifest()
                self._check_inputs_unchanged()
                with _signals_deferred():
                    self._commit()
        finally:
            shutil.rmtree(self._stage, ignore_errors=True)

    def _check_inputs_unchanged(self) -> None:
        described = {d["path"]: d for d in self._described()}
        for p in self.inputs:
            key = str(p)
            if key not in self._states:
                continue
            if input_state(p) == self._states[key]:
                continue
            # touched, replaced or rewritten: the content decides (when the hash is of the opened file)
            hashed_as_opened = not described[key].get("changed_while_hashing")
            if not hashed_as_opened or describe_input(p)["sha256"] != described[key]["sha256"]:
                raise InputChangedError(f"input {p} changed while the command ran; nothing was written "
                                        "(run again on a file that is not being modified)")

    def _commit(self) -> None:
        assert self._stage is not None
        target = self.dest.resolve()
        if self._in_place:  # a mount point: move the entries (the earlier output's first)
            if self._replace:
                self._remove_earlier_output(target)
            for item in sorted(self._stage.iterdir()):
                os.rename(item, target / item.name)
            return
        publish(self._stage, folder=True)  # private while written; the umask's once complete
        old: Path | None = None
        if target.exists():
            if self._replace or not _visible(target):
                old = Path(tempfile.mkdtemp(prefix=OLD_PREFIX, dir=target.parent))
                os.rename(target, old / "out")
        try:
            os.rename(self._stage, target)
        except BaseException:
            if old is not None:
                os.rename(old / "out", target)
                old.rmdir()
            raise
        if old is not None:
            self._remove_earlier_output(old / "out")
            os.rmdir(old / "out")
            old.rmdir()

    def _remove_earlier_output(self, folder: Path) -> None:
        """Delete what an earlier output's manifest lists (checked before the run), nothing else."""
        manifest = read_manifest(folder) or {}
        names = [n for n in manifest.get("outputs", []) if isinstance(n, str)] + [MANIFEST]
        for name in names:
            check_output_name(name, option="manifest output")
            q = folder / name
            if q.is_dir() and not q.is_symlink():
                shutil.rmtree(q)
            elif q.exists() or q.is_symlink():
                q.unlink()

    def path(self, name: str) -> Path:
        """Staging path of an output file; the file appears in ``dest`` on success."""
        assert self._stage is not None, "use OutputDir as a context manager"
        return self._stage / check_output_name(name, option="output name")

    def write_csv(self, name: str, frame: pd.DataFrame, **kwargs: Any) -> Path:
        p = self.path(name)
        frame.to_csv(p, index=False, **kwargs)
        return p

    def write_json(self, name: str, data: Any) -> Path:
        p = self.path(name)
        p.write_text(json.dumps(to_jsonable(data), indent=2, allow_nan=False) + "\n")
        return p

    def write_figure(self, name: str, fig: Any, *, dpi: int = 120) -> Path:
        import matplotlib.pyplot as plt

        p = self.path(name)
        fig.savefig(p, dpi=dpi)
        plt.close(fig)
        return p

    def _write_manifest(self) -> None:
        assert self._stage is not None
        manifest = {
            "command": self.command,
            "command_line": self.argv,
            "package": "blendvision",
            "version": __version__,
            "inputs": self._described(),
            "parameters": self.parameters,
            "outputs": sorted(p.name for p in self._stage.iterdir()),
            "start_time": self._start,
            "end_time": _now(),
            "elapsed_s": time.perf_counter() - self._t0,
            **environment_record(),
            **self.extra,
        }
        self.write_json(MANIFEST, manifest)
