"""Mutation check: apply small deliberate bugs one at a time and see whether the tests catch them.

Each mutant is a one-line change in a copy of the source tree (the working tree is never
touched); the relevant test files run against the copy (``PYTHONPATH`` puts it first). A mutant
is *killed* when a test fails. The score is killed / total.

    python tools/mutations.py                 # all mutants
    python tools/mutations.py --only rk2 k2   # some of them
    python tools/mutations.py --list

The first eight are the mutants that survived the review of issue 10; the rest guard other rules.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Mutant:
    name: str
    path: str
    old: str
    new: str
    tests: tuple[str, ...]


MUTANTS = (
    Mutant("marker-rule", "blendvision/markers.py", "    return g <= t\n", "    return g < t\n",
           ("tests/test_concentration.py", "tests/test_cli_analyze.py")),
    Mutant("rk2-to-euler", "model/advect.py", "            vx, vy = self.flow.velocity(xm, ym)\n", "",
           ("tests/test_advect.py",)),
    Mutant("rtd-bins-at-start", "model/rtd.py", "    edges = np.append(grid - dt_s / 2, grid[-1] + dt_s / 2)\n",
           "    edges = np.append(grid, grid[-1] + dt_s)\n", ("tests/test_rtd.py",)),
    Mutant("cycle-mean", "blendvision/metrics.py", '        "apex_spacing_s": float(np.median(gaps)),\n',
           '        "apex_spacing_s": float(gaps.mean()),\n', ("tests/test_metrics.py",)),
    Mutant("period-first-lag", "blendvision/metrics.py",
           "    period = autocorrelation_period_s(t, x, min_prominence=min_prominence)\n",
           "    period = first_autocorrelation_peak_s(t, x, min_prominence=min_prominence)\n", ("tests/test_metrics.py",)),
    Mutant("slices-left-rectangles", "model/stability.py", "np.abs(dx) * 0.5 * (column[:-1] + column[1:])",
           "np.abs(dx) * column[:-1]", ("tests/test_stability.py",)),
    Mutant("k2-default-10pc", "model/parabolic.py", "DEFAULT_K2_FRACTION = 0.05\n", "DEFAULT_K2_FRACTION = 0.10\n",
           ("tests/test_parabolic.py", "tests/test_flow.py")),
    Mutant("blend-fixed-p", "blendvision/pipelines/analyze.py",
           "level = metrics.blend_variance_threshold(mixed_level_p, blend_fraction=self.blend_fraction)",
           "level = metrics.blend_variance_threshold(0.05, blend_fraction=self.blend_fraction)",
           ("tests/test_cli_analyze.py", "tests/test_metrics.py")),
    Mutant("half-window-halved", "blendvision/defaults.py", "HALF_WINDOW_S = 10.0\n", "HALF_WINDOW_S = 5.0\n",
           ("tests/test_cli_analyze.py", "tests/test_metrics.py")),
    # further rules
    Mutant("blend-time-strict", "blendvision/metrics.py", "    above = np.flatnonzero(mv >= threshold)\n",
           "    above = np.flatnonzero(mv > threshold)\n", ("tests/test_metrics.py",)),
    Mutant("marker-fraction-default", "blendvision/defaults.py", "MARKER_FRACTION = 0.05\n",
           "MARKER_FRACTION = 0.10\n", ("tests/test_metrics.py", "tests/test_rtd.py")),
    Mutant("recycle-without-tbar", "model/rtd.py", "    c = marker_fraction * mean_residence_time_s * total\n",
           "    c = marker_fraction * total\n", ("tests/test_rtd.py",)),
    Mutant("mixed-level-tail", "blendvision/metrics.py", "def mixed_level(concentration: npt.ArrayLike, *, tail_fraction: float = 0.2)",
           "def mixed_level(concentration: npt.ArrayLike, *, tail_fraction: float = 0.5)", ("tests/test_metrics.py",)),
    Mutant("threshold-default", "blendvision/defaults.py", "MARKER_THRESHOLD_GRAY = 70\n",
           "MARKER_THRESHOLD_GRAY = 60\n", ("tests/test_concentration.py", "tests/test_cli_analyze.py")),
)


#: Run with every mutant: the tests of the rules themselves (tests/test_rules.py).
ALWAYS = ("tests/test_rules.py",)


def copy_tree(dest: Path) -> None:
    ignore = shutil.ignore_patterns(".git", ".venv*", "__pycache__", "*.egg-info", "results", ".pytest_cache")
    for name in ("blendvision", "model", "tests", "sample_frames", "pyproject.toml", "tools", "docs", "README.md"):
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=ignore)
        elif src.exists():
            shutil.copy2(src, dest / name)


def run_mutant(m: Mutant, work: Path, *, timeout_s: float) -> tuple[str, float]:
    target = work / m.path
    original = target.read_text()
    if original.count(m.old) != 1:
        return "not-applicable", 0.0
    target.write_text(original.replace(m.old, m.new))
    t0 = time.perf_counter()
    try:
        tests = [t for t in (*m.tests, *ALWAYS) if (work / t).exists()]
        done = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-rfE", "-p", "no:cacheprovider", *tests],
                              cwd=work, capture_output=True, text=True, timeout=timeout_s,
                              env={**os.environ, "PYTHONPATH": str(work)})
        failed = [line.split()[1] for line in done.stdout.splitlines() if line.startswith(("FAILED", "ERROR"))]
        verdict = f"killed by {failed[0]}" if done.returncode != 0 and failed else (
            "killed" if done.returncode != 0 else "SURVIVED")
    except subprocess.TimeoutExpired:
        verdict = "killed (timeout)"
    finally:
        target.write_text(original)
    return verdict, time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", metavar="NAME", help="run only these mutants (name prefixes)")
    parser.add_argument("--list", action="store_true")
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds per mutant (default 600)")
    args = parser.parse_args(argv)
    mutants = [m for m in MUTANTS if not args.only or any(m.name.startswith(p) for p in args.only)]
    if args.list:
        for m in mutants:
            print(f"{m.name:<26} {m.path}")
        return 0
    with tempfile.TemporaryDirectory(prefix="blendvision-mutants-") as tmp:
        work = Path(tmp)
        copy_tree(work)
        results = []
        for m in mutants:
            verdict, seconds = run_mutant(m, work, timeout_s=args.timeout)
            results.append((m, verdict))
            print(f"{m.name:<26} {seconds:6.1f} s  {verdict}", flush=True)
    applicable = [v for _, v in results if v != "not-applicable"]
    killed = sum(v.startswith("killed") for v in applicable)
    print(f"mutation score: {killed}/{len(applicable)} killed"
          + (f" ({100 * killed / len(applicable):.0f} %)" if applicable else ""))
    return 0 if killed == len(applicable) else 1


if __name__ == "__main__":
    sys.exit(main())
