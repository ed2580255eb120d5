"""Progress of long loops on a terminal (a leaf: the pipelines, the model and the CLI use it)."""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from typing import Any, TypeVar

T = TypeVar("T")


def progress(items: Iterable[T], *, total: int | None = None, label: str = "",
             stream: Any = None) -> Iterator[T]:
    """Yield ``items`` unchanged, drawing a progress bar on stderr when it is a terminal.

    The bar (tqdm: count, percentage, rate and time left) is off when the stream is not a
    TTY (files, CI, tests), so logs stay clean. When the iteration stops before the end
    (Ctrl-C, an error, or the consumer stopping early) the bar ends with "interrupted at
    N/TOTAL", never as if it had finished. tqdm rather than a hand-written bar: it estimates
    the rate and time left robustly and redraws correctly on resized terminals.
    """
    out = sys.stderr if stream is None else stream
    if not out.isatty():
        yield from items
        return
    from tqdm import tqdm

    bar = tqdm(total=total, desc=label, file=out, unit="frame" if label in ("analyze", "flow") else "it",
               dynamic_ncols=True, leave=True)
    finished = False
    try:
        for item in items:
            bar.update(1)
            yield item
        finished = True
    finally:
        if not finished:
            bar.set_postfix_str(f"interrupted at {bar.n}/{total if total else '?'}", refresh=True)
        bar.close()
