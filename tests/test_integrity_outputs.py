"""The output-folder contract (issue 13, item 1): never lose a user's file, never mix runs."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pandas as pd
import pytest

from _integrity import SYNTH, make_synth, manifest, one_line_error, run_cli, snapshot
from blendvision import outputs
from blendvision.outputs import OutputDir, OutputRefused


@pytest.fixture(scope="module")
def synth_run(tmp_path_factory) -> Path:
    return make_synth(tmp_path_factory.mktemp("synth") / "run")


def test_a_rerun_is_refused_without_overwrite_and_leaves_the_folder_as_it_was(tmp_path, capsys):
    out = make_synth(tmp_path / "out")
    before = snapshot(out)
    line = one_line_error(["synth", out, *SYNTH, "--seed", "3"], capsys)
    assert "--overwrite" in line and "blendvision synth" in line
    assert snapshot(out) == before


def test_overwrite_replaces_the_earlier_output_as_a_whole(tmp_path, capsys):
    out = make_synth(tmp_path / "out", "--stills", "3,4")
    assert (out / "frame_000003.png").exists()
    code, _, err = run_cli(["synth", out, *SYNTH, "--overwrite"], capsys)
    assert code == 0, err
    assert not (out / "frame_000003.png").exists()  # no stale file of the earlier run survives
    assert sorted(p.name for p in out.iterdir()) == sorted(manifest(out)["outputs"] + ["manifest.json"])
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no staging or parked folder left


def test_a_users_folder_is_never_deleted_or_mixed(tmp_path, capsys):
    user = tmp_path / "user"
    (user / "truth.csv").mkdir(parents=True)  # a folder with the name of an output file
    (user / "truth.csv" / "notes.txt").write_text("mine")
    before = snapshot(user)
    for extra in ([], ["--overwrite"]):
        line = one_line_error(["synth", user, *SYNTH, *extra], capsys)
        assert "not empty" in line
    assert snapshot(user) == before


def test_another_commands_output_is_refused_even_with_overwrite(synth_run, tmp_path, capsys):
    before = snapshot(synth_run)
    line = one_line_error(["simulate", "--out", synth_run, "--overwrite"], capsys)
    assert "blendvision synth" in line and "simulate" in line
    line = one_line_error(["analyze", synth_run / "drum.avi", "--window", synth_run / "window.json",
                           "--out", synth_run, "--overwrite"], capsys)
    assert "input" in line or "blendvision synth" in line
    assert snapshot(synth_run) == before


def test_an_input_folder_or_anything_inside_it_is_refused(synth_run, tmp_path, capsys):
    before = snapshot(synth_run)
    frames = make_synth(tmp_path / "png", "--format", "png") / "frames"
    frames_before = snapshot(frames)
    for out in (frames, frames / "sub"):
        line = one_line_error(["analyze", frames, "--fps", "10", "--window", synth_run / "window.json",
                               "--half-window", "2", "--out", out], capsys)
        assert "input" in line
    line = one_line_error(["analyze", frames, "--fps", "10", "--window", synth_run / "window.json",
                           "--half-window", "2", "--out", tmp_path], capsys)  # a folder holding an input
    assert "holds the input" in line
    assert snapshot(frames) == frames_before
    # compare --out the measured folder (an input folder)
    measured = tmp_path / "measured"
    measured.mkdir()
    (measured / "concentration.csv").write_text("time_s,concentration\n0,0.1\n1,0.2\n")
    line = one_line_error(["compare", "--measured", measured, "--simulated", measured, "--out", measured / "report"],
                          capsys)
    assert "inside the input folder" in line
    assert snapshot(synth_run) == before


def test_an_input_file_as_output_is_refused(synth_run, tmp_path, capsys):
    before = snapshot(synth_run)
    make_synth(tmp_path / "s2", "--stills", "0")
    image = tmp_path / "s2" / "frame_000000.png"
    image_bytes = image.read_bytes()
    line = one_line_error(["window", image, "--window", synth_run / "window.json", "-o", image], capsys)
    assert "is the input" in line
    assert image.read_bytes() == image_bytes
    # an existing (non-input) file only with --overwrite
    target = tmp_path / "preview.png"
    target.write_bytes(b"keep")
    line = one_line_error(["window", synth_run / "drum.avi", "--window", synth_run / "window.json",
                           "-o", target], capsys)
    assert "--overwrite" in line and target.read_bytes() == b"keep"
    code, _, err = run_cli(["window", synth_run / "drum.avi", "--window", synth_run / "window.json",
                            "-o", target, "--overwrite"], capsys)
    assert code == 0, err and target.read_bytes() != b"keep"
    assert snapshot(synth_run) == before


def test_synth_name_cannot_escape_the_output_folder(tmp_path, capsys):
    line = one_line_error(["synth", tmp_path / "a" / "b", *SYNTH, "--name", "../../escaped"], capsys)
    assert "--name" in line
    assert list(tmp_path.iterdir()) == []


def test_out_is_checked_before_the_computation(synth_run, tmp_path, capsys, monkeypatch):
    from blendvision.pipelines import seed  # the computation lives in the pipeline

    def never(*args, **kwargs):
        raise AssertionError("the computation ran before --out was checked")

    monkeypatch.setattr(seed, "seed_tracers", never)
    line = one_line_error(["seed", synth_run / "drum.avi", "--calibration", synth_run / "calibration.json",
                           "--frame", "0", "-o", synth_run / "calibration.json"], capsys)
    assert "calibration.json" in line


def test_a_failed_overwrite_keeps_the_earlier_output_and_leaves_no_staging(tmp_path):
    dest = tmp_path / "out"
    with OutputDir(dest, command="x", argv=["x"]) as od:
        od.write_json("a.json", {"run": 1})
    before = snapshot(dest)
    with pytest.raises(RuntimeError, match="boom"):
        with OutputDir(dest, command="x", argv=["x"], overwrite=True) as od:
            od.write_json("a.json", {"run": 2})
            raise RuntimeError("boom")
    assert snapshot(dest) == before
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_staging_is_on_the_targets_own_file_system(tmp_path):
    dest = tmp_path / "deep" / "out"
    with OutputDir(dest, command="x", argv=["x"]) as od:
        stage = od.path("a.json").parent
        assert stage.parent == dest.parent  # next to the target: the final rename is within one device
        assert os.stat(stage).st_dev == os.stat(dest.parent).st_dev
        od.write_json("a.json", {})
    assert (dest / "a.json").exists() and not stage.exists()


def test_a_mount_point_as_out_is_written_in_place(tmp_path, monkeypatch):
    mount = tmp_path / "mnt"
    mount.mkdir()
    monkeypatch.setattr(outputs, "_is_mount", lambda path: path == mount.resolve())
    with OutputDir(mount, command="x", argv=["x"]) as od:
        assert od.path("a.json").parent.parent == mount.resolve()  # staged inside the mount
        od.write_json("a.json", {"run": 1})
    assert sorted(p.name for p in mount.iterdir()) == ["a.json", "manifest.json"]
    with OutputDir(mount, command="x", argv=["x"], overwrite=True) as od:
        od.write_json("b.json", {"run": 2})
    assert sorted(p.name for p in mount.iterdir()) == ["b.json", "manifest.json"]
    assert mount.is_dir()


def test_a_250_character_out_name_is_legal(tmp_path):
    dest = tmp_path / ("x" * 250)
    with OutputDir(dest, command="x", argv=["x"]) as od:
        od.write_json("a.json", {})
    assert json.loads((dest / "a.json").read_text()) == {}


def test_an_earlier_output_with_foreign_files_is_refused(tmp_path):
    dest = tmp_path / "out"
    with OutputDir(dest, command="x", argv=["x"]) as od:
        od.write_json("a.json", {})
    (dest / "mine.txt").write_text("user file")
    with pytest.raises(OutputRefused, match="mine.txt"):
        OutputDir(dest, command="x", argv=["x"], overwrite=True)
    assert (dest / "mine.txt").read_text() == "user file"


# ------------------------------------------------------------------ permissions (issue 29): the user's umask

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def umask():
    """``umask(mask)`` sets the process's umask for the test; the original comes back after it."""
    original = os.umask(0o022)
    os.umask(original)
    yield os.umask
    os.umask(original)


def _mode(path: Path) -> int:
    return path.stat().st_mode & 0o7777


@pytest.mark.parametrize("mask, folder, file", [(0o022, 0o755, 0o644), (0o027, 0o750, 0o640),
                                                 (0o077, 0o700, 0o600), (0o002, 0o775, 0o664)],
                         ids=["umask-022", "umask-027", "umask-077", "umask-002"])
def test_an_output_folder_and_its_files_follow_the_umask(tmp_path, umask, mask, folder, file):
    umask(mask)
    dest = tmp_path / "out"
    with OutputDir(dest, command="x", argv=["x"]) as od:
        stage = od.path("a.json").parent
        assert _mode(stage) == 0o700  # private while it is written, whatever the umask
        od.write_json("a.json", {})
        od.write_csv("t.csv", pd.DataFrame({"a": [1]}))
    assert _mode(dest) == folder
    assert {p.name: _mode(p) for p in dest.iterdir()} == {"a.json": file, "t.csv": file, "manifest.json": file}
    with OutputDir(dest, command="x", argv=["x"], overwrite=True) as od:  # a replaced output: the same
        od.write_json("b.json", {})
    assert _mode(dest) == folder and _mode(dest / "b.json") == file


def test_an_output_in_a_shared_set_group_id_folder_keeps_the_bit(tmp_path, umask):
    umask(0o002)
    shared = tmp_path / "group"
    shared.mkdir()
    shared.chmod(0o2775)
    with OutputDir(shared / "out", command="x", argv=["x"]) as od:
        od.write_json("a.json", {})
    assert _mode(shared / "out") == 0o2775  # new folders inherit the set-group-ID bit; publishing keeps it


@pytest.mark.parametrize("mask, file", [(0o022, 0o644), (0o077, 0o600)], ids=["umask-022", "umask-077"])
def test_the_window_preview_follows_the_umask(tmp_path, umask, capsys, mask, file):
    umask(mask)
    png = tmp_path / "w.png"
    code, _, err = run_cli(["window", ROOT / "sample_frames" / "drum.avi", "--window",
                            ROOT / "sample_frames" / "window.json", "-o", png], capsys)
    assert code == 0, err
    assert _mode(png) == file
    assert [p.name for p in tmp_path.iterdir()] == ["w.png"]  # no temporary file left


def test_the_umask_is_read_without_proc_as_well(tmp_path, umask, monkeypatch):
    umask(0o027)
    assert outputs.umask() == 0o027
    monkeypatch.setattr(outputs, "_PROC_STATUS", str(tmp_path / "no-such-file"))
    assert outputs.umask() == 0o027
    assert os.umask(0o027) == 0o027  # and left as it was
    assert outputs.published_mode(folder=True) == 0o750 and outputs.published_mode(folder=False) == 0o640
