"""Peak memory per item of ``simulate`` (the figures behind :mod:`blendvision.limits`).

Runs :func:`model.simulation.simulate` on the oil-0.15 preset at two sizes of one option and
reports the slope of the ``tracemalloc`` peak, bytes per item (the fixed cost of a run drops
out of the difference):

* ``--n-tracers``: recycle tracers, 8000 and 32000 (30 s series);
* ``--direct-tracers``: direct-transport tracers, 4000 and 64000 (``--transport direct``, 20 s);
* ``--duration``: series samples at 1/30 s, 200 and 800 s (recycle).

    nice -n 19 python benchmarks/simulate_memory.py [--quick]

``--quick`` uses a quarter of each size (less exact slopes). Measured 2026-12 (numpy 2,
Python 3.11): 316 B per recycle tracer, 173 B per direct tracer, 130 B per series sample.
Rerun 2026-12-17: 315 B per recycle tracer and 293-295 B per series sample (the bound was raised
to 384 B); the direct tracers' slope is no longer resolved (-151 .. -168 B, also at the commit
before that day's changes): the direct run's peak is its streamline tables (~16 MB), not its
tracers, so their 256 B bound is kept as an upper estimate.
"""

from __future__ import annotations

import argparse
import tracemalloc

from blendvision import limits
from model.params import get_preset
from model.simulation import SimulateOptions, simulate


def peak_bytes(**options) -> int:
    """The tracemalloc peak of one simulate run with ``options``."""
    p = get_preset("oil-0.15")
    tracemalloc.start()
    try:
        simulate(p.drum, p.operation, p.material, options=SimulateOptions(paths=0, **options))
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def slope(key: str, sizes: tuple[float, float], per_item, **fixed) -> float:
    lo, hi = (peak_bytes(**{key: size}, **fixed) for size in sizes)
    return (hi - lo) / (per_item(sizes[1]) - per_item(sizes[0]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a quarter of each size")
    args = parser.parse_args()
    k = 0.25 if args.quick else 1.0
    rows = [
        ("--n-tracers", slope("n_tracers", (int(8000 * k), int(32000 * k)), float, duration_s=30.0,
                              transport="recycle"),
         limits.BYTES_PER_SIM_TRACER),
        ("--direct-tracers", slope("direct_tracers", (int(4000 * k), int(64000 * k)), float, n_tracers=500,
                                   transport="direct", duration_s=20.0), limits.BYTES_PER_DIRECT_TRACER),
        ("--duration", slope("duration_s", (200.0, 800.0), lambda d: d * 30.0, n_tracers=500, transport="recycle"),
         limits.BYTES_PER_SERIES_SAMPLE),
    ]
    print(f"{'option':<18} {'measured B/item':>16} {'bound in limits.py':>19}")
    for option, measured, bound in rows:
        print(f"{option:<18} {measured:>16.0f} {bound:>19d}")


if __name__ == "__main__":
    main()
