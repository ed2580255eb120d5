"""Progress of long loops (a leaf: the pipelines, the model and the CLI use it).

:func:`progress` wraps every long loop of the library (frames of ``analyze`` and ``flow``,
steps of ``simulate``). What it shows is chosen by the caller of the public API, through
the ``progress=`` keyword of the long-running calls (:data:`ProgressOption`), which
:func:`progress_shown` sets for the duration of the call:

* ``None`` (default): a bar on stderr when stderr is a terminal, nothing otherwise (the
  command line's behaviour; inside another call with ``progress=`` given, that call's choice);
* ``True``: always a bar, ``tqdm.auto``'s: the widget in a Jupyter notebook (with
  ``ipywidgets``, the ``notebook`` extra), the text bar on stderr elsewhere;
* ``False``: nothing;
* a callable ``(done, total)``: called with ``(0, total)`` before the first item and
  ``(k, total)`` as item ``k`` is handed on. ``total`` is the length known beforehand, or
  None; it may count frames outside the range read, so a loop that runs to its end ends
  with ``(n, n)``, its true length. A call with several loops (``simulate``: advection,
  direct transport, direct count) counts each from 0.

The choice is a context variable, not a global: threads (a Dask batch's jobs) and other
contexts keep the default.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import inspect
import sys
import types
from collections.abc import Callable, Iterable, Iterator
from typing import Any, TypeVar

T = TypeVar("T")
R = TypeVar("R")

#: The ``progress=`` keyword of the long-running API calls (see the module docstring).
ProgressOption = bool | Callable[[int, int | None], object] | None

_SHOWN: contextvars.ContextVar[ProgressOption] = contextvars.ContextVar("blendvision_progress", default=None)


def check_progress(option: ProgressOption) -> ProgressOption:
    """``option`` if it is a valid ``progress=`` value, else TypeError naming what is valid."""
    if option is None or isinstance(option, bool) or callable(option):
        return option
    raise TypeError(f"progress must be None, True, False or a callable(done, total), got {option!r}")


@contextlib.contextmanager
def progress_shown(option: ProgressOption) -> Iterator[None]:
    """Within the block, :func:`progress` shows what ``option`` asks; None keeps the current choice."""
    check_progress(option)
    if option is None:
        yield
        return
    token = _SHOWN.set(option)
    try:
        yield
    finally:
        _SHOWN.reset(token)


def accepting_progress(call: Callable[..., R]) -> Callable[..., R]:
    """``call`` with the keyword-only ``progress=`` (:data:`ProgressOption`) added.

    For the pipelines whose own signature does not carry the keyword yet: the public API
    (``blendvision.analyze_video``, ``blendvision.measure_flow``) is the wrapped call, which
    runs ``call`` inside :func:`progress_shown`. Signature and docstring say so.
    """

    @functools.wraps(call)
    def with_progress(*args: Any, progress: ProgressOption = None, **kwargs: Any) -> R:
        with progress_shown(progress):
            return call(*args, **kwargs)

    signature = inspect.signature(call)
    keyword = inspect.Parameter("progress", inspect.Parameter.KEYWORD_ONLY, default=None,
                                annotation="ProgressOption")
    with_progress.__signature__ = signature.replace(  # type: ignore[attr-defined]
        parameters=[*signature.parameters.values(), keyword])
    with_progress.__doc__ = with_progress_doc(call.__doc__ or "")
    return with_progress


#: The ``progress`` parameter as the long-running calls' docstrings state it.
PROGRESS_DOC = """\
    progress : None, bool or callable(done, total)
        None (default): a bar on stderr when it is a terminal; True: always
        (tqdm.auto: the widget in a Jupyter notebook); False: never; a callable is
        called with the count done and the total (None when unknown), from 0 up
        (:mod:`blendvision.progress`).
"""


def with_progress_doc(doc: str) -> str:
    """``doc`` (numpydoc, indented 4) with :data:`PROGRESS_DOC` as the last of its Parameters."""
    at = doc.find("\n    Returns\n")
    if at < 0:
        return doc.rstrip() + "\n\n" + PROGRESS_DOC
    return doc[:at].rstrip() + "\n" + PROGRESS_DOC + doc[at:]


def progress(items: Iterable[T], *, total: int | None = None, label: str = "",
             stream: Any = None) -> Iterator[T]:
    """Yield ``items`` unchanged, showing the progress as the caller chose (:func:`progress_shown`).

    The bar (tqdm: count, percentage, rate and time left) is by default off when the
    stream is not a TTY (files, CI, tests), so logs stay clean. When the iteration stops
    before the end (Ctrl-C, an error, or the consumer stopping early) the bar ends with
    "interrupted at N/TOTAL", never as if it had finished; a consumer whose loop ends early
    by design says so with :func:`finish_early`. ``total`` is what is known before the loop
    (a container's frame count, which may count frames outside the range read, or be off);
    when the loop ends at N other than ``total``, the bar ends at N/N and a callable gets
    ``(N, N)``, so a finished loop always ends at its total. tqdm rather than a hand-written
    bar: it estimates the rate and time left robustly, redraws correctly on resized
    terminals, and has the notebook widget (``tqdm.auto``).
    """
    shown = _SHOWN.get()
    out = sys.stderr if stream is None else stream
    if shown is False or (shown is None and not out.isatty()):
        return _counted(items, total, None)
    if callable(shown):
        return _counted(items, total, shown)
    return _bar(items, total=total, label=label, out=out, notebook=shown is True)


class _Finished:
    """What :func:`finish_early` sends into a progress iterator."""


_FINISHED = _Finished()


def finish_early(steps: Iterable[Any]) -> None:
    """Tell the progress of ``steps`` (a :func:`progress` iterator) that its loop ends here by design.

    For a consumer that stops before the items run out because the work is done (the
    recycle's advection once every tracer has crossed): the bar ends at N/N instead of
    "interrupted at N/TOTAL", a callable gets ``(N, N)``. Anything else is left alone (a
    plain ``range`` when no progress wrapper was given).
    """
    if (isinstance(steps, types.GeneratorType) and steps.gi_code in _PROGRESS_CODES
            and inspect.getgeneratorstate(steps) == inspect.GEN_SUSPENDED):
        with contextlib.suppress(StopIteration):
            steps.send(_FINISHED)


def _counted(items: Iterable[T], total: int | None,
             report: Callable[[int, int | None], object] | None) -> Iterator[T]:
    """``items``, calling ``report(done, total)`` from 0 as each is handed on (as the bar counts),
    and ``report(n, n)`` when the loop ended at ``n`` other than ``total`` (see :func:`progress`)."""
    if report is not None:
        report(0, total)
    done = 0
    for done, item in enumerate(items, start=1):
        if report is not None:
            report(done, total)
        if (yield item) is _FINISHED:
            break
    if report is not None and done != total:
        report(done, done)


def _bar(items: Iterable[T], *, total: int | None, label: str, out: Any, notebook: bool) -> Iterator[T]:
    """``items`` with a tqdm bar on ``out`` (``tqdm.auto``'s with ``notebook``: the widget in Jupyter)."""
    if notebook:
        from tqdm.auto import tqdm
    else:
        from tqdm import tqdm

    bar = tqdm(total=total, desc=label, file=out, unit="frame" if label in ("analyze", "flow") else "it",
               dynamic_ncols=True, leave=True)
    finished = False
    try:
        for item in items:
            bar.update(1)
            if (yield item) is _FINISHED:
                break
        finished = True
        if bar.total != bar.n:  # ended: at its true length
            bar.total = bar.n
            bar.refresh()
    finally:
        if not finished:
            bar.set_postfix_str(f"interrupted at {bar.n}/{total if total else '?'}", refresh=True)
        bar.close()


_PROGRESS_CODES = (_counted.__code__, _bar.__code__)
