"""Limits up front (issue 13, item 6): memory estimates refused with one line naming the option."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from _integrity import make_synth, one_line_error
from blendvision import limits


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    return make_synth(tmp_path_factory.mktemp("lim") / "s")


def _refused_fast(argv, capsys, option: str) -> str:
    t0 = time.perf_counter()
    line = one_line_error(argv, capsys)
    assert time.perf_counter() - t0 < 10.0  # refused before any work, not after growing to gigabytes
    assert option in line and "memory" in line and limits.MEMORY_LIMIT_ENV in line
    return line


def test_seed_tracers_and_grid(run, tmp_path, capsys):
    base = ["seed", run / "drum.avi", "--calibration", run / "calibration.json", "--frame", "0",
            "-o", tmp_path / "o"]
    _refused_fast([*base, "--n-tracers", "100000000"], capsys, "--n-tracers 100000000")
    _refused_fast([*base, "--grid-cells", "100000,100000"], capsys, "--grid-cells 100000,100000")
    assert not (tmp_path / "o").exists()


def test_synth_frame_size(tmp_path, capsys):
    _refused_fast(["synth", tmp_path / "o", "--frame-size", "100000x100000"], capsys, "--frame-size 100000x100000")
    assert list(tmp_path.iterdir()) == []


def test_compare_grid_step(tmp_path, capsys):
    for name in ("m", "s"):
        (tmp_path / name).mkdir()
        rows = "\n".join(f"{i / 30:.6f},0.05" for i in range(30 * 60))
        (tmp_path / name / ("concentration.csv" if name == "m" else "series.csv")).write_text(
            "time_s,concentration\n" + rows + "\n")
    _refused_fast(["compare", "--measured", tmp_path / "m", "--simulated", tmp_path / "s", "--dt", "1e-6",
                   "--out", tmp_path / "o"], capsys, "--dt 1e-06")
    assert not (tmp_path / "o").exists()


def test_the_bound_is_documented_and_can_be_raised(monkeypatch):
    assert limits.memory_limit_bytes() == limits.DEFAULT_MEMORY_LIMIT_BYTES == 4 * 1024**3
    n = 33_554_432  # 4 GiB / 128 B per tracer
    limits.check_tracers("--n-tracers", n)  # exactly at the bound: allowed
    with pytest.raises(ValueError, match="--n-tracers"):
        limits.check_tracers("--n-tracers", n + 1)
    monkeypatch.setenv(limits.MEMORY_LIMIT_ENV, "64G")
    assert limits.memory_limit_bytes() == 64 * 1024**3
    limits.check_tracers("--n-tracers", n + 1)
    monkeypatch.setenv(limits.MEMORY_LIMIT_ENV, "lots")
    with pytest.raises(ValueError, match=limits.MEMORY_LIMIT_ENV):
        limits.memory_limit_bytes()


def test_the_estimates_are_the_documented_products():
    with pytest.raises(ValueError, match="--frame-size 8192x8193"):
        limits.check_frame_size("--frame-size", (8192, 8193))  # 8192*8193*64 B > 4 GiB
    limits.check_frame_size("--frame-size", (8192, 8192))  # exactly 4 GiB
    limits.check_grid("--grid-cells", (4096, 5461))  # 4096*5461*192 B < 4 GiB
    with pytest.raises(ValueError, match="--grid-cells"):
        limits.check_grid("--grid-cells", (4096, 5462))


def test_simulate_dt_is_bounded_by_the_drum_period(tmp_path, capsys):
    line = one_line_error(["simulate", "--dt", "100", "--out", tmp_path / "o"], capsys)
    assert "--dt 100" in line and "steps per drum revolution" in line
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(("extra", "option"), [
    (["--n-tracers", "100000000"], "--n-tracers 100000000"),
    (["--transport", "direct", "--direct-tracers", "100000000"], "--direct-tracers 100000000"),
    (["--direct-count", "100000000"], "--direct-count 100000000"),
    (["--duration", "1e9"], "--duration 1e+09"),
    (["--series-dt", "1e-9"], "--duration 120"),  # the series length: duration / series-dt samples
])
def test_simulate_tracers_and_series_length(tmp_path, capsys, extra, option):
    line = _refused_fast(["simulate", *extra, "--out", tmp_path / "o"], capsys, option)
    if "--series-dt" in extra:
        assert "--series-dt 1e-09" in line and "1.2e+11 samples" in line
    assert not (tmp_path / "o").exists()


def test_simulate_estimates_are_the_documented_products():
    from model.simulation import SimulateOptions

    n = limits.DEFAULT_MEMORY_LIMIT_BYTES // limits.BYTES_PER_SIM_TRACER
    SimulateOptions(transport="recycle", n_tracers=n)  # exactly at the bound: allowed
    with pytest.raises(ValueError, match=f"--n-tracers {n + 1} needs"):
        SimulateOptions(transport="recycle", n_tracers=n + 1)
    # a tracer file brings its own tracers: --n-tracers is not used then
    SimulateOptions(transport="recycle", n_tracers=n + 1, tracers="tracers.csv")
    d = limits.DEFAULT_MEMORY_LIMIT_BYTES // limits.BYTES_PER_DIRECT_TRACER
    SimulateOptions(transport="direct", direct_tracers=d)
    with pytest.raises(ValueError, match="--direct-tracers"):
        SimulateOptions(transport="direct", direct_tracers=d + 1)
    SimulateOptions(transport="recycle", direct_tracers=d + 1)  # the recycle alone does not run the direct transport
    samples = limits.DEFAULT_MEMORY_LIMIT_BYTES // limits.BYTES_PER_SERIES_SAMPLE  # duration/dt + 1 of them
    SimulateOptions(duration_s=(samples - 1) * 0.5, series_dt_s=0.5)
    with pytest.raises(ValueError, match="--duration"):
        SimulateOptions(duration_s=samples * 0.5, series_dt_s=0.5)
