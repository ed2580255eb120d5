"""Time the direct transport (model.transport): tracers advected and diffused, counted in the window.

Target (issue 11): 10^5 tracers, 120 s of direct transport with diffusion, on one
core, under 10 s. Also times N/4 and N/16 tracers and 1/2, 1/4 of the duration,
so the growth with tracers and with duration is reported (ratios in the same
process). Each run reports CPU time (``time.process_time``, the figure to quote on
a shared machine), wall time, the walk's work (tracers in the layer summed over the
steps) and the cost per such tracer-step. ``--engine both`` times the numpy and the
numba layer step (model.walk_kernels) back to back and checks they agree; numba's
first call (compiling, or loading its cache) is timed on its own. Run single-threaded:

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/transport_speed.py [--n-tracers 100000]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from model import regime, transport, walk_kernels
from model.flow import build_flow_field
from model.params import PRESETS, get_preset
from model.simulation import corner_markers


def _run(flow, material, criterion, n: int, duration_s: float, dt_s: float | None, engine: str
         ) -> tuple[float, float, transport.DirectTransport]:
    """(CPU s, wall s, result) of one direct transport of n corner tracers (after the start-up slough,
    as ``simulate`` places them)."""
    markers, _ = corner_markers(flow, criterion, n, rng=np.random.default_rng(0))
    polygon, _ = transport.experiment_window_m(flow)
    c0, w0 = time.process_time(), time.perf_counter()
    moved = transport.direct_transport(markers, flow, window_polygon_m=polygon, duration_s=duration_s,
                                       rng=np.random.default_rng(1), grain_diameter_m=material.grain_diameter_m,
                                       dt_s=dt_s, engine=engine)
    return time.process_time() - c0, time.perf_counter() - w0, moved


def _line(label: str, cpu: float, wall: float, moved: transport.DirectTransport, base: float | None) -> str:
    per = cpu / max(moved.layer_steps, 1) * 1e9
    ratio = "(baseline)" if base is None else f"({cpu / base:5.2f} x baseline)"
    return (f"{label}: CPU {cpu:7.2f} s, wall {wall:7.2f} s, {moved.layer_steps:.3g} layer tracer-steps, "
            f"{per:5.0f} ns each {ratio}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="oil-0.15", choices=sorted(PRESETS))
    parser.add_argument("--model", default="parabolic", choices=("parabolic", "characteristics"))
    parser.add_argument("--n-tracers", type=int, default=100_000)
    parser.add_argument("--duration", type=float, default=120.0)
    parser.add_argument("--dt", type=float, default=None,
                        help="walk step (s; default: simulate's, model.transport.walk_dt_s)")
    parser.add_argument("--engine", default="auto", choices=("auto", "numpy", "numba", "both"))
    parser.add_argument("--quick", action="store_true", help="only the scaling points, not the full run")
    args = parser.parse_args()
    preset = get_preset(args.preset)
    flow = build_flow_field(args.model, drum=preset.drum, operation=preset.operation, material=preset.material)
    criterion = regime.regime_criterion(preset.drum, preset.operation, preset.material)
    n, d = args.n_tracers, args.duration
    if args.dt is None:
        from model.streamline import streamline_map

        grid = transport.diffusivity_grid(flow, grain_diameter_m=preset.material.grain_diameter_m)
        args.dt = transport.walk_dt_s(streamline_map(flow), grid)
    engines = ["numpy", "numba"] if args.engine == "both" else [args.engine]
    numba_version = walk_kernels.numba.__version__ if walk_kernels.AVAILABLE else "not installed"
    print(f"{platform.python_implementation()} {platform.python_version()}, numpy {np.__version__}, "
          f"numba {numba_version}; {args.model} {args.preset}, dt {args.dt:.4g} s; "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    if "numba" in engines or (args.engine == "auto" and walk_kernels.AVAILABLE):
        cpu, wall, _ = _run(flow, preset.material, criterion, 1000, 1.0, args.dt, "numba")
        print(f"numba first call (compile, or load the cache; 10^3 tracers for 1 s): CPU {cpu:.2f} s, wall {wall:.2f} s")
    full = {}
    for engine in engines:
        print(f"engine {engine}:")
        cpu, wall, moved = _run(flow, preset.material, criterion, n // 16, d / 4, args.dt, engine)
        base = cpu
        print(_line(f"  N/16 = {n // 16:>7d} tracers, {d / 4:6.1f} s", cpu, wall, moved, None))
        for k, (nn, dd) in enumerate([(n // 4, d / 4), (n // 16, d / 2), (n, d)]):
            if args.quick and k == 2:
                break
            cpu, wall, moved = _run(flow, preset.material, criterion, nn, dd, args.dt, engine)
            print(_line(f"  N    = {nn:>7d} tracers, {dd:6.1f} s", cpu, wall, moved, base))
            full[engine] = moved
    if len(full) == 2:
        a, b = full["numpy"], full["numba"]
        same = (np.array_equal(a.x_m, b.x_m) and np.array_equal(a.y_m, b.y_m)
                and np.array_equal(a.counts["inside_weight_m2"], b.counts["inside_weight_m2"]))
        print(f"numpy and numba results identical: {same}")


if __name__ == "__main__":
    main()
