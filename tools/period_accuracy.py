"""Accuracy of the period estimators on series of known period: docs/methods.md's table
(tools/period_accuracy.py --write).

The package has had three estimators of a concentration series' cycle time: the first peak of
the autocorrelation (``metrics.first_autocorrelation_peak_s``), the least-squares spacing of the
first autocorrelation peaks (``metrics.autocorrelation_period_s``, the rule of
``metrics.dominant_period``) and the median spacing of the concentration peaks' apexes
(``metrics.apex_spacing`` of ``metrics.find_peaks``). Each is run here on synthetic decaying
periodic series whose period is known exactly:

* **recycle**: the concentration of a recycle whose passes have a gamma-distributed time of
  mean T and relative spread ``cv`` (0.05, 0.10, 0.15): c(t) = p T sum_k E^{*k}(t - t0), the
  k-th pass a gamma of shape k/cv^2, so the peaks widen as sqrt(k), decay and merge into the
  mixed level p (eq. 2-88 with a gamma E(t)); its apexes are exactly T apart;
* **widening pulses**: Gaussian peaks exactly T apart whose full width at half maximum grows
  linearly over the record from 0.1-0.3 T to 0.5-1.0 T (random per series), areas equal;

with periods drawn uniformly from 3-7 s (so that a period is not a whole number of samples, which
would favour the estimators that stay on the sample grid), records of 30, 60 and 120 s, sampled at
30 fps (video) or 10 Hz (a simulation), a random phase t0, p = 0.05, and either no noise or binomial
counting noise of a window of 200 grains (the bundled sample's window holds about 200):
c = Binomial(200, c) / 200 sample by sample. 15 periods x 3 lengths x 4 shapes: 180 series per row,
the same periods, phases and shapes in every row (one seed).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy import stats

ROOT = Path(__file__).resolve().parent.parent
from docblock import print_or_write  # noqa: E402  (tools/ is on sys.path: the script's own folder)

from blendvision import metrics  # noqa: E402

DOC = ROOT / "docs" / "methods.md"
START, END = "<!-- period-accuracy:start -->", "<!-- period-accuracy:end -->"
PERIOD_RANGE_S = (3.0, 7.0)
N_PERIODS = 15
LENGTHS_S = (30.0, 60.0, 120.0)
SHAPES = ("recycle cv 0.05", "recycle cv 0.10", "recycle cv 0.15", "widening pulses")
SAMPLINGS_HZ = (30.0, 10.0)
GRAINS = (None, 200)
MIXED_LEVEL = 0.05
#: An error beyond this (or no value) is a failure: another harmonic, a lock on noise.
GROSS = 0.10

Estimator = Callable[[np.ndarray, np.ndarray], "float | None"]
ESTIMATORS: dict[str, Estimator] = {
    "first autocorrelation peak": metrics.first_autocorrelation_peak_s,
    "autocorrelation peak spacing (the rule)": metrics.autocorrelation_period_s,
    "apex spacing": lambda t, c: metrics.apex_spacing(metrics.find_peaks(t, c))["apex_spacing_s"],
}


def recycle_series(t: np.ndarray, period_s: float, cv: float, t0: float) -> np.ndarray:
    """p T sum_k gamma(k / cv^2, scale T cv^2) at t - t0: a recycle with gamma passes of mean T."""
    shape, scale = 1.0 / cv**2, period_s * cv**2
    c = np.zeros_like(t)
    for k in range(1, int((t[-1] - t0) / period_s) + 6):
        c += stats.gamma.pdf(t - t0, k * shape, scale=scale)
    return MIXED_LEVEL * period_s * c


def pulse_series(t: np.ndarray, period_s: float, first_fwhm_s: float, last_fwhm_s: float,
                 t0: float) -> np.ndarray:
    """Gaussian peaks at t0 + k T of equal area, widths growing linearly over the record."""
    c = np.zeros_like(t)
    length = t[-1] - t[0]
    for k in range(int((t[-1] - t0) / period_s) + 3):
        centre = t0 + k * period_s
        sigma = (first_fwhm_s + (last_fwhm_s - first_fwhm_s) * max(centre, 0.0) / length) / 2.3548
        c += np.exp(-0.5 * ((t - centre) / sigma) ** 2) / (sigma * np.sqrt(2.0 * np.pi))
    return MIXED_LEVEL * period_s * c


def series(shape: str, period_s: float, length_s: float, rate_hz: float, grains: int | None,
           rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """One synthetic series (time_s, concentration) of known period ``period_s``."""
    t = np.arange(0.0, length_s, 1.0 / rate_hz)
    if shape.startswith("recycle"):
        c = recycle_series(t, period_s, float(shape.split()[-1]), rng.uniform(-0.5, 0.5) * period_s)
    else:
        c = pulse_series(t, period_s, rng.uniform(0.1, 0.3) * period_s, rng.uniform(0.5, 1.0) * period_s,
                         rng.uniform(0.3, 1.0) * period_s)
    c = np.clip(c, 0.0, 1.0)
    if grains is not None:
        c = rng.binomial(grains, c) / grains
    return t, c


def errors(rate_hz: float, grains: int | None, *, seed: int = 0) -> dict[str, np.ndarray]:
    """Relative error (estimate / T - 1; NaN: no value) of every estimator on one row's series."""
    rng = np.random.default_rng(seed)
    found: dict[str, list[float]] = {name: [] for name in ESTIMATORS}
    floor_rejected = 0
    for length_s in LENGTHS_S:
        for shape in SHAPES:
            for _ in range(N_PERIODS):
                period_s = rng.uniform(*PERIOD_RANGE_S)
                t, c = series(shape, period_s, length_s, rate_hz, grains, rng)
                for name, estimate in ESTIMATORS.items():
                    value = estimate(t, c)
                    found[name].append(np.nan if value is None else value / period_s - 1.0)
                floor_rejected += metrics.dominant_period(t, c)["period_s"] is None
    out = {name: np.array(e) for name, e in found.items()}
    out["rejected by the noise floor"] = np.array([floor_rejected])
    return out


def sample_row() -> str:
    """The estimators on the bundled sample's exact series (truth.csv) against its known window cycle."""
    import json

    import pandas as pd

    truth = pd.read_csv(ROOT / "sample_frames" / "truth.csv")
    known = json.loads((ROOT / "sample_frames" / "scene.json").read_text())["known"]["window_cycle_s"]
    t, c = truth["time_s"].to_numpy(), truth["concentration"].to_numpy()
    cells = []
    for name, estimate in ESTIMATORS.items():
        value = estimate(t, c)
        cells.append(f"{name} {value:.3f} s ({100 * (value / known - 1):+.1f} %)" if value is not None
                     else f"{name}: none")
    return (f"The bundled sample (sample_frames/truth.csv, 15 fps, 60 s; scene.json's mean window cycle "
            f"{known:.3f} s): " + "; ".join(cells) + ".")


def table() -> str:
    lines = ["| sampling | counting noise | estimator | median abs. error | 95th percentile | largest | "
             "mean error (bias) | failures (none or > 10 %) |",
             "|---|---|---|---|---|---|---|---|"]
    rejected = []
    for rate_hz in SAMPLINGS_HZ:
        for grains in GRAINS:
            found = errors(rate_hz, grains)
            n = found["rejected by the noise floor"][0]
            rejected.append(int(n))
            for name in ESTIMATORS:
                e = found[name]
                ok = np.isfinite(e)
                a = np.abs(e[ok])
                fails = int((~ok).sum() + (a > GROSS).sum())
                lines.append(
                    f"| {rate_hz:g} Hz | {'none' if grains is None else f'{grains} grains'} | {name} | "
                    f"{100 * np.median(a):.2f} % | {100 * np.percentile(a, 95):.2f} % | {100 * a.max():.1f} % | "
                    f"{100 * e[ok].mean():+.2f} % | {fails} of {e.size} |")
    lines.append("")
    lines.append(f"{N_PERIODS * len(LENGTHS_S) * len(SHAPES)} series per row. The rule's noise "
                 f"floor (3/sqrt(n)) turned down {sum(rejected)} of them. " + sample_row())
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    return print_or_write(table, doc=DOC, start=START, end=END, description=__doc__.splitlines()[0],
                          what="period-accuracy table", argv=argv)


if __name__ == "__main__":
    sys.exit(main())
