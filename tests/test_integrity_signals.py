"""SIGTERM is handled like SIGINT (issue 13, item 5): clean up every staging and temp folder, exit 143."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from blendvision.outputs import SIGTERM_EXIT_CODE, STAGE_PREFIX


def _start(argv: list[str], tmp: Path) -> subprocess.Popen:
    env = {**os.environ, "TMPDIR": str(tmp), "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "blendvision.cli", *map(str, argv)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(predicate, proc: subprocess.Popen, timeout_s: float = 60.0) -> None:
    t0 = time.monotonic()
    while not predicate():
        if proc.poll() is not None:
            pytest.fail(f"the command ended (exit {proc.returncode}) before the test could signal it: "
                        f"{proc.stderr.read() if proc.stderr else ''}")
        if time.monotonic() - t0 > timeout_s:
            proc.kill()
            pytest.fail("timed out waiting for the command to start writing")
        time.sleep(0.05)


def test_sigterm_during_synth_removes_the_staging_folder_and_exits_143(tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    out = work / "out"
    proc = _start(["synth", out, "--frame-size", "320x240", "--duration", "600", "--fps", "25"], tmp_path)
    _wait_for(lambda: any(p.name.startswith(STAGE_PREFIX) for p in work.iterdir()), proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == SIGTERM_EXIT_CODE == 143, err
    assert err.strip().splitlines() == ["blendvision synth: error: terminated"]
    assert list(work.iterdir()) == []  # no staging folder, no output


def test_sigterm_during_compare_removes_its_temp_folder(tmp_path):
    """compare --simulate simulates in memory (the library call); SIGTERM during the simulation
    leaves no temp folder, no staging folder and no output, and exits 143."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    measured = tmp_path / "measured"
    measured.mkdir()
    rows = "\n".join(f"{i / 30:.6f},0.05" for i in range(30 * 600))
    (measured / "concentration.csv").write_text("time_s,concentration\n" + rows + "\n")
    out = tmp_path / "report"
    proc = _start(["-v", "compare", "--measured", measured, "--simulate", "parabolic", "--presets", "oil-0.15",
                   "--out", out], tmp)
    lines: list[str] = []
    assert proc.stderr is not None
    reader = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)  # type: ignore[arg-type]
    reader.start()
    _wait_for(lambda: any("simulating oil-0.15 with the parabolic model" in line for line in lines), proc)
    time.sleep(0.1)  # into the simulation (it takes about half a second: a longer wait races its end)
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=60)
    reader.join(timeout=10)
    for stream in (proc.stdout, proc.stderr):
        if stream is not None:
            stream.close()
    err = "".join(lines)
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1] == "blendvision compare: error: terminated"
    assert list(tmp.iterdir()) == []  # no /tmp/blendvision-compare-* or any other temp folder
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
