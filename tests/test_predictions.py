"""docs/model-transport.md's table of predictions is the output of tools/predictions.py (slow)."""

from __future__ import annotations

from pathlib import Path

import pytest
from _tools import load_tool

ROOT = Path(__file__).resolve().parents[1]


def _tool():
    return load_tool("predictions")


def _key(line: str) -> tuple[str, str, str]:
    cells = [c.strip() for c in line.split("|")]
    return cells[1], cells[2], cells[3]


def _doc_rows() -> dict[tuple[str, str, str], str]:
    text = (ROOT / "docs" / "model-transport.md").read_text()
    block = text.split("<!-- predictions:begin -->")[1].split("<!-- predictions:end -->")[0]
    return {_key(line): line.strip() for line in block.splitlines()
            if line.startswith("| parabolic") or line.startswith("| characteristics")}


@pytest.mark.slow
def test_the_doc_table_row_of_the_other_drum_is_what_the_tool_prints():
    tool = _tool()
    printed = tool.table_rows([tool.OTHER_DRUM], model="parabolic", placement="strip")[0].strip()
    assert printed == _doc_rows()[("parabolic", "strip", tool.OTHER_DRUM)]


@pytest.mark.slow
@pytest.mark.parametrize("model", ["parabolic", "characteristics"])
def test_the_doc_table_row_for_oil_0_15_is_what_the_tool_prints(model):
    tool = _tool()
    rows = _doc_rows()
    # 4 presets x 2 placements (parabolic) + 3 x 2 (characteristics: c > 0) + 2 without the slough + 1 other drum
    assert len(rows) == 17
    printed = {_key(line): line.strip() for line in tool.table_rows(["oil-0.15"], model=model)}
    assert printed[(model, "corner", "oil-0.15")] == rows[(model, "corner", "oil-0.15")]
