"""Wall time of a 24-simulation sweep through ``blendvision batch`` on 1 and on 2 local workers.

The sweep is the preset oil-0.15 over 4 speeds x 3 fills x 2 cohesions (24 jobs, each a full
``simulate`` folder with figures). Each worker count runs into a fresh output folder, with
its own LocalCluster (start-up included: that is what a user waits for). Reported: the wall
time per worker count and the ratio t(1 worker) / t(2 workers); 2.0 would be perfect scaling.

    python benchmarks/batch_sweep.py [--tracers 100] [--duration 20] [--rounds 1]

On a machine shared with other work the ratio says as much about the other work as about
the batch; run it on an idle machine for a clean number.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

PLAN = """
[[sweep]]
name = "s"
kind = "simulation"
preset = "oil-0.15"
transport = "recycle"   # as when the figures in docs/batch.md were measured (the default is now direct)
n_tracers = {tracers}
duration_s = {duration}
half_window_s = 3.0
paths = 2
[sweep.grid]
rpm = [3.0, 4.6, 6.0, 8.0]
fill_fraction = [0.25, 0.333, 0.4]
cohesion_pa = [20.0, 40.0]
"""


def run(plan_path: Path, out: Path, workers: int) -> float:
    from blendvision.batch import run_batch
    from blendvision.batchplan import load_plan

    plan = load_plan(plan_path)
    t0 = time.perf_counter()
    result = run_batch(plan, out, workers=workers, show_progress=False)
    elapsed = time.perf_counter() - t0
    if result.failed:
        raise SystemExit(f"{len(result.failed)} jobs failed: {result.failed[0].error}")
    assert result.count("done") == 24
    return elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tracers", type=int, default=100)
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--rounds", type=int, default=1, help="alternating rounds (1, 2, 1, 2, ...)")
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(prefix="batch_sweep_"))
    try:
        plan = root / "plan.toml"
        plan.write_text(PLAN.format(tracers=args.tracers, duration=args.duration))
        times: dict[int, list[float]] = {1: [], 2: []}
        for r in range(args.rounds):
            for workers in (1, 2):
                out = root / f"out_{workers}_{r}"
                times[workers].append(run(plan, out, workers))
                shutil.rmtree(out)
                print(f"round {r + 1}: {workers} worker(s): {times[workers][-1]:.1f} s", flush=True)
        t1, t2 = min(times[1]), min(times[2])
        print(f"24 simulations ({args.tracers} tracers, {args.duration:g} s): 1 worker {t1:.1f} s, "
              f"2 workers {t2:.1f} s, ratio {t1 / t2:.2f} (cores here: {os.cpu_count()}, "
              f"load average {os.getloadavg()[0]:.1f})")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
