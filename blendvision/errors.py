"""The library's own exception for an analysis that valid input cannot give (exit code 1).

A leaf: the pipelines, the model's simulation and the command line all raise or catch it, and
it imports nothing of the project.
"""

from __future__ import annotations


class AnalysisError(RuntimeError):
    """The input was valid but the analysis could not produce a result (exit code 1)."""
