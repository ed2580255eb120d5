"""Time the whole model prediction: the library call ``model.simulation.simulate``.

Stability + flow field, 100 000 strip tracers through one cycle (until every
tracer crossed the finish line), F(t)/E(t), the 120 s recycle series with its
running variance and blend time: exactly what ``blendvision simulate`` runs, with
its defaults (tip scaling off) unless ``--tip-scaling``. The figures and files are
not part of the timing. Target (DESIGN.md): a few seconds on 2 cores.

    python benchmarks/model_speed.py [--preset oil-0.15] [--model parabolic] [--n-tracers 100000]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from model.params import PRESETS
from model.simulation import SimulateOptions, simulate_preset


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="oil-0.15", choices=sorted(PRESETS))
    parser.add_argument("--model", default="parabolic", choices=("parabolic", "characteristics"))
    parser.add_argument("--n-tracers", type=int, default=100_000)
    parser.add_argument("--dt", type=float, default=0.01)
    parser.add_argument("--duration", type=float, default=120.0)
    parser.add_argument("--tip-scaling", action="store_true", help="the eq. 2-9 tip scaling (off in simulate)")
    args = parser.parse_args()
    # the recycle pipeline (eq. 2-88) this benchmark has always timed; the direct transport has its own
    # (benchmarks/transport_speed.py)
    options = SimulateOptions(transport="recycle", flow_model=args.model, n_tracers=args.n_tracers, dt_s=args.dt,
                              duration_s=args.duration, tip_scaling=args.tip_scaling, paths=0)
    t0 = time.perf_counter()
    sim = simulate_preset(args.preset, options=options)
    total = time.perf_counter() - t0
    s = sim.summary
    adv = s.details["advection"]
    print(f"{args.model} {args.preset}, {args.n_tracers} tracers, dt {args.dt} s, tip scaling "
          f"{'on' if args.tip_scaling else 'off'} ({platform.processor() or platform.machine()}, "
          f"numpy {np.__version__})")
    print(f"  total {total:.3f} s; steps {adv['steps']} ({adv['time_s']:.2f} s simulated), "
          f"{adv['steps'] * args.n_tracers / total / 1e6:.1f} M tracer-steps/s over the whole call; "
          f"mean cycle {s.mean_residence_time_s:.2f} s; blend time {s.blend_time_s} s; "
          f"surface {s.details['failure_angle_deg']:.1f} deg")


if __name__ == "__main__":
    main()
