"""The API in a notebook (issue 29): ``progress=``, ``show_window``, results' ``_repr_html_``.

Permissions of the output folders (the other part of the item) are tested with the output-folder
contract, in tests/test_integrity_outputs.py.
"""

from __future__ import annotations

import dataclasses
import inspect
import io
import os
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon
from numpy.testing import assert_allclose

import blendvision as bv
from blendvision.metrics import RunningWindow
from blendvision.results import HEADLINES
from blendvision.window import load_window
from model.simulation import SimulateOptions, simulate_preset

ROOT = Path(__file__).resolve().parent.parent
VIDEO = ROOT / "sample_frames" / "drum.avi"
WINDOW = ROOT / "sample_frames" / "window.json"
CALIBRATION = ROOT / "sample_frames" / "calibration.json"
#: A short analysis of the sample (15 fps, 288 x 192: not square, so a transposed axis shows).
SHORT = bv.AnalyzeOptions(stop_frame=150, running_window=RunningWindow(seconds=2.0), rpm=9.2)
#: A cheap simulation of the sample's drum.
SMALL_SIM = SimulateOptions(n_tracers=100, duration_s=20.0, transport="recycle")


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


class _Calls:
    """A progress callable that records its calls."""

    def __init__(self) -> None:
        self.calls: list[tuple[int, int | None]] = []

    def __call__(self, done: int, total: int | None) -> None:
        self.calls.append((done, total))

    def loops(self) -> list[list[tuple[int, int | None]]]:
        """The calls split into loops (each starts at 0)."""
        out: list[list[tuple[int, int | None]]] = []
        for call in self.calls:
            if call[0] == 0:
                out.append([])
            out[-1].append(call)
        return out


def _assert_counts_up_to_the_total(loop: list[tuple[int, int | None]]) -> None:
    done = [d for d, _ in loop]
    assert done[0] == 0 and loop[-1][0] == loop[-1][1], loop[-3:]  # from 0, ending at its total
    steps = np.diff(done)
    assert np.all(steps >= 0) and np.all(steps[:-1] == 1), done  # one by one (the last call may restate it)


# ------------------------------------------------------------------ progress=

def test_a_progress_callable_counts_every_frame_of_an_analysis_up_to_the_total():
    calls = _Calls()
    bv.analyze_video(str(VIDEO), str(WINDOW), options=SHORT, progress=calls)
    [loop] = calls.loops()
    _assert_counts_up_to_the_total(loop)
    assert loop[-1] == (150, 150)  # the frames analysed, although the file holds 900


def test_a_progress_callable_counts_every_simulation_loop_up_to_its_total():
    calls = _Calls()
    simulate_preset("oil-0.15", rpm=9.2, options=SMALL_SIM, progress=calls)
    loops = calls.loops()
    assert loops and all(len(loop) > 10 for loop in loops)
    for loop in loops:
        _assert_counts_up_to_the_total(loop)
    # the recycle's advection stops once every tracer has crossed: its end, not an interruption
    assert loops[0][-1][0] < loops[0][1][1]


def test_a_loop_that_ends_early_by_design_ends_at_its_count_and_an_interrupted_one_does_not():
    from blendvision.progress import finish_early, progress, progress_shown

    def run(stop_at: int, *, early: bool, **where) -> None:
        steps = progress(range(10), total=10, label="advect", **where)
        for k in steps:
            if k == stop_at:
                if early:
                    finish_early(steps)
                break
        del steps  # closed, as when the consumer's frame ends

    screen = _Terminal()
    run(3, early=True, stream=screen)
    assert "4/4" in screen.getvalue() and "100%" in screen.getvalue() and "interrupted" not in screen.getvalue()
    screen = _Terminal()
    run(3, early=False, stream=screen)
    assert "interrupted at 4/10" in screen.getvalue()
    for early, last in ((True, (4, 4)), (False, (4, 10))):
        calls = _Calls()
        with progress_shown(calls):
            run(3, early=early)
        assert calls.calls == [(k, 10) for k in range(5)] + ([last] if early else [])
    finish_early(iter(range(3)))  # anything else: left alone


def test_compare_hands_its_progress_to_the_simulations_it_runs():
    calls = _Calls()
    analysis = bv.analyze_video(str(VIDEO), str(WINDOW), options=SHORT)
    bv.compare_runs([analysis], options=bv.CompareRunsOptions(
        simulate_models=("parabolic",), presets=("oil-0.15",), simulate_tracers=100), progress=calls)
    assert calls.loops()
    for loop in calls.loops():
        _assert_counts_up_to_the_total(loop)


@pytest.mark.parametrize("call", ["analyze", "flow", "simulate"])
def test_progress_false_shows_nothing_even_on_a_terminal_and_none_shows_the_bar_there(call, monkeypatch):
    run = {
        "analyze": lambda **kw: bv.analyze_video(str(VIDEO), str(WINDOW), options=SHORT, **kw),
        "flow": lambda **kw: bv.measure_flow(str(VIDEO), options=bv.FlowOptions(start_frame=0, stop_frame=12),
                                             **kw),
        "simulate": lambda **kw: simulate_preset("oil-0.15", rpm=9.2, options=SMALL_SIM, **kw),
    }[call]
    screen = _Terminal()
    monkeypatch.setattr(sys, "stderr", screen)
    run(progress=False)
    assert screen.getvalue() == ""
    run()  # None: today's behaviour, a bar on a terminal
    assert "100%" in screen.getvalue()


def test_progress_true_shows_the_bar_where_stderr_is_not_a_terminal(monkeypatch):
    log = io.StringIO()  # a notebook's stderr is not a terminal either (there tqdm.auto draws the widget)
    monkeypatch.setattr(sys, "stderr", log)
    bv.analyze_video(str(VIDEO), str(WINDOW), options=SHORT)
    assert log.getvalue() == ""  # None: nothing off a terminal
    bv.analyze_video(str(VIDEO), str(WINDOW), options=SHORT, progress=True)
    assert "analyze" in log.getvalue() and "150/150" in log.getvalue() and "100%" in log.getvalue()


def test_a_progress_that_is_not_an_option_is_refused_before_any_work():
    for call in (lambda: bv.analyze_video("no-such-video.avi", str(WINDOW), progress="yes"),
                 lambda: simulate_preset("oil-0.15", options=SMALL_SIM, progress=1),
                 lambda: bv.compare_runs(["no-such-run"], ["no-such-sim"], progress="tqdm")):
        with pytest.raises(TypeError, match="progress must be None, True, False or a callable"):
            call()


def test_the_progress_keyword_is_in_the_signatures_and_docstrings():
    for call in (bv.analyze_video, bv.measure_flow, bv.simulate, bv.simulate_preset, bv.compare_runs):
        parameter = inspect.signature(call).parameters["progress"]
        assert parameter.kind is inspect.Parameter.KEYWORD_ONLY and parameter.default is None, call
        assert "progress :" in (call.__doc__ or "") or "``progress``" in (call.__doc__ or ""), call


# ------------------------------------------------------------------ show_window

def test_show_window_draws_the_window_and_counts_as_analyze_does(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    before = sorted((ROOT / "sample_frames").iterdir())
    fig = bv.show_window(str(VIDEO), str(WINDOW), 100)
    assert isinstance(fig, Figure)
    [ax] = fig.axes
    [window] = [p for p in ax.patches if isinstance(p, Polygon) and p.get_label() == "window"]
    polygon = np.asarray(load_window(WINDOW, frame_size=(288, 192)).polygon_px, float)
    assert_allclose(window.get_xy()[:len(polygon)], polygon)  # pixel coordinates, x = column, y = row
    assert ax.get_xlim() == (-0.5, 287.5) and ax.get_ylim() == (191.5, -0.5)  # 288 wide, 192 high
    assert any(isinstance(p, Circle) and p.get_label() == "drum rim" for p in ax.patches)
    assert [line.get_label() for line in ax.lines] == ["free surface"]
    # the marker pixels it paints are those analyze counts in this frame, started here
    analysis = bv.analyze_video(str(VIDEO), str(WINDOW), options=bv.AnalyzeOptions(
        start_frame=100, stop_frame=110, running_window=RunningWindow(frames=2)))
    row = analysis.table.iloc[0]
    assert f"concentration {row['concentration']:.4f}" in ax.get_title()
    painted = ax.images[1].get_array()
    assert painted.shape == (192, 288, 4) and np.count_nonzero(painted[..., 3]) > 0
    assert list(tmp_path.iterdir()) == [] and sorted((ROOT / "sample_frames").iterdir()) == before  # no file


def test_show_window_takes_the_analysis_options_and_an_automatic_window():
    flipped = bv.show_window(str(VIDEO), bv.AutoWindow(), 30, options=bv.AnalyzeOptions(flip="horizontal"))
    [window] = [p for p in flipped.axes[0].patches if p.get_label() == "window"]
    assert window.get_xy()[:, 0].mean() < 144  # the sample's bed lies right of the axis: flipped, left of it


def test_show_window_refuses_a_frame_the_video_does_not_have():
    with pytest.raises(ValueError, match="frame"):
        bv.show_window(str(VIDEO), str(WINDOW), 5000)


# ------------------------------------------------------------------ _repr_html_

class _Cells(HTMLParser):
    """The text of every table row's cells, and all text."""

    def __init__(self) -> None:
        super().__init__()
        self.rows: list[list[str]] = []
        self.text: list[str] = []
        self._cell: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        if tag == "tr":
            self.rows.append([])
        elif tag in ("td", "th"):
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self.rows[-1].append("".join(self._cell))
            self._cell = None

    def handle_data(self, data):
        self.text.append(data)
        if self._cell is not None:
            self._cell.append(data)


def _parsed(markup: str) -> _Cells:
    cells = _Cells()
    cells.feed(markup)
    cells.close()
    return cells


@pytest.fixture(scope="module")
def results() -> dict[str, object]:
    analysis = bv.analyze_video(str(VIDEO), str(WINDOW), options=SHORT)
    simulation = simulate_preset("oil-0.15", rpm=9.2, options=SMALL_SIM)
    return {
        "analyze": analysis,
        "simulate": simulation,
        "compare": bv.compare_runs([analysis], [simulation]),
        "flow": bv.measure_flow(str(VIDEO), options=bv.FlowOptions(start_frame=0, stop_frame=12)),
        "seed": bv.seed_from_video(str(VIDEO), str(CALIBRATION), options=bv.SeedOptions(frame=0, rpm=9.2)),
        "calibrate": bv.calibrate_frame(str(VIDEO), options=bv.CalibrateOptions(
            corner_px=(225.84,), bottom_px=(143.5, 181.9), surface_angle_deg=33.0)),
    }


def test_an_analysis_shows_its_numbers_with_units_and_where_it_was_saved(results, tmp_path):
    analysis = results["analyze"]
    s = analysis.summary
    rows = {r[0]: r[1:] for r in _parsed(analysis._repr_html_()).rows}
    assert rows["drum speed"] == ["9.2", "rev/min"]
    assert rows["mixed level"] == [f"{s.mixed_level:.4g}", "1"]
    assert rows["cycle time (dominant period)"] == [f"{s.cycle_time_s:.4g}", "s"]
    assert rows["frames analysed"] == ["150", ""]
    assert rows["running window, half width"] == ["2", "s"]
    assert rows["blend time (RSD)"] == (["not reached", ""] if s.rsd_blend_time_s is None
                                        else [f"{s.rsd_blend_time_s:.4g}", "s"])
    assert "not saved" in analysis._repr_html_() and analysis.saved_to is None
    out = analysis.save(tmp_path / "run <1> & co")
    text = "".join(_parsed(analysis._repr_html_()).text)
    assert analysis.saved_to == Path(os.path.abspath(out)) and f"saved to {analysis.saved_to}" in text
    assert "&lt;1&gt; &amp; co" in analysis._repr_html_()  # the folder's name, escaped
    assert dataclasses.replace(analysis).saved_to is None  # where it went is not part of the value


def test_the_view_escapes_every_text(results):
    analysis = results["analyze"]
    odd = dataclasses.replace(analysis, summary=dataclasses.replace(
        analysis.summary, warnings=("x < y & <script>alert(1)</script>",),
        details={**analysis.summary.details, "video": "<b>drum</b>.avi"}))
    markup = odd._repr_html_()
    assert "<script>" not in markup and "<b>drum" not in markup
    assert "x &lt; y &amp; &lt;script&gt;" in markup and "&lt;b&gt;drum&lt;/b&gt;.avi" in markup
    cells = _parsed(markup)
    assert ["video", "<b>drum</b>.avi", ""] in cells.rows and "x < y & <script>alert(1)</script>" in cells.text


@pytest.mark.parametrize("command", sorted(HEADLINES))
def test_every_result_shows_each_of_its_headline_numbers(results, command):
    """Every key of HEADLINES is in the command's summary (a renamed key would vanish from the view)."""
    result = results[command]
    rows = {r[0]: r[1:] for r in _parsed(result._repr_html_()).rows}
    assert set(rows) == {"quantity"} | {label for label, *_ in HEADLINES[command]}
    assert rows["quantity"] == ["value", "unit"]


def test_a_comparison_shows_the_verdict_table(results):
    comparison = results["compare"]
    verdict = comparison.summary.pairs[0]["verdict"]
    rows = _parsed(comparison._repr_html_()).rows
    by_quantity = {r[0]: r for r in rows if r}
    for item in verdict:
        row = by_quantity[item["quantity"]]
        assert row[1] == item["unit"] and row[7] == item["status"]
    assert "compare" in comparison._repr_html_()
