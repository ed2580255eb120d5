"""blendvision: measure blending in rotating-drum blenders from video.

The experiment side (frames, windows, concentration, metrics, calibration,
seeding) lives here; the simulation side is the sibling package ``model``.

The pipelines are one call each (imported lazily, so ``import blendvision`` stays cheap):

>>> import blendvision as bv
>>> bv.AnalyzeOptions().threshold_gray
70

* :func:`analyze_video` (``blendvision analyze``), :func:`measure_flow` (``flow``), :func:`calibrate_frame` (``calibrate``),
  :func:`seed_from_video` (``seed``), :func:`compare_runs` (``compare``), :func:`simulate`
  and :func:`simulate_preset` (``simulate``, from :mod:`model.simulation`).
* The long-running ones (analyze, flow, simulate, compare) take ``progress=`` (None: a bar on
  a terminal only; True: always, the widget in a notebook; False; or a callable(done, total):
  :mod:`blendvision.progress`); their results show as a table in a notebook (``_repr_html_``).
* :func:`show_window`: one frame with the window and the marker pixels it counts, as a Figure.
"""

from __future__ import annotations

import importlib
import importlib.util
import logging
import sys
from pathlib import Path
from typing import Any

__version__ = "0.1.0"


def _bind_model_package() -> None:
    """Make ``import model`` mean the model package installed beside blendvision.

    ``model`` is a top-level name, so a ``model.py`` (or ``model/``) in the user's working
    folder, which Python searches first, would shadow it. The package is bound here by
    its location next to this file instead; a user's own ``model`` module that was
    imported earlier is replaced in ``sys.modules`` (with a warning) but stays usable
    through the name the user bound it to.
    """
    ours = Path(__file__).resolve().parent.parent / "model"
    init = ours / "__init__.py"
    current = sys.modules.get("model")
    if current is not None and Path(getattr(current, "__file__", None) or "/").resolve() == init.resolve():
        return
    if not init.is_file():  # an unusual install; fall back to the ordinary import
        return
    if current is not None:
        logging.getLogger(__name__).warning(
            "a module named 'model' (%s) was imported before blendvision; blendvision binds "
            "'model' to its own model package (%s)", getattr(current, "__file__", current), ours)
        for name in [n for n in sys.modules if n == "model" or n.startswith("model.")]:
            del sys.modules[name]
    spec = importlib.util.spec_from_file_location("model", init, submodule_search_locations=[str(ours)])
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["model"] = module
    spec.loader.exec_module(module)


_bind_model_package()

#: Public name -> module that defines it (imported on first use: PEP 562).
_LAZY = {
    "analyze_video": "blendvision.pipelines.analyze",
    "AnalyzeOptions": "blendvision.pipelines.analyze",
    "Analysis": "blendvision.pipelines.analyze",
    "measure_flow": "blendvision.pipelines.flow",
    "FlowOptions": "blendvision.pipelines.flow",
    "FlowMeasurement": "blendvision.pipelines.flow",
    "seed_from_video": "blendvision.pipelines.seed",
    "SeedOptions": "blendvision.pipelines.seed",
    "calibrate_frame": "blendvision.pipelines.calibrate",
    "CalibrateOptions": "blendvision.pipelines.calibrate",
    "compare_runs": "blendvision.pipelines.compare",
    "CompareRunsOptions": "blendvision.pipelines.compare",
    "Comparison": "blendvision.pipelines.compare",
    "load_run": "blendvision.pipelines.compare",
    "simulate": "model.simulation",
    "simulate_preset": "model.simulation",
    "SimulateOptions": "model.simulation",
    "Simulation": "model.simulation",
    "RunningWindow": "blendvision.metrics",
    "MarkerOptions": "blendvision.markers",
    "PolygonWindow": "blendvision.pipelines.windows",
    "BandWindow": "blendvision.pipelines.windows",
    "AutoWindow": "blendvision.pipelines.windows",
    "show_window": "blendvision.pipelines.preview",
}
#: Pipelines whose own signature does not take ``progress=`` yet: the public name is the call
#: with the keyword added (:func:`blendvision.progress.accepting_progress`).
_ADD_PROGRESS = ("analyze_video", "measure_flow")

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'blendvision' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    if name in _ADD_PROGRESS:
        from blendvision.progress import accepting_progress

        value = accepting_progress(value)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
