"""The paper's numbers in ``real_mini.experiments.paper`` equal the tables of its LaTeX source."""

import re
from pathlib import Path

import pytest

from real_mini.experiments import paper

TEX = Path(__file__).resolve().parents[1].parent / "shared" / "paper"


def _table(tex: str, caption: str) -> str:
    """The LaTeX of the table whose caption contains ``caption``."""
    start = tex.index(caption)
    return tex[start: tex.index(r"\end{tabular}", start)]


def _row(table: str, method: str) -> list[float]:
    """The numbers of the row that starts with ``method`` (a row may span two lines)."""
    m = re.search(rf"^\s*{re.escape(method)}\s*&(.*?)\\\\", table, re.M | re.S)
    assert m, f"no row {method!r}"
    return [float(v) for v in re.findall(r"\d+(?:\.\d+)?", m.group(1))]


@pytest.fixture(scope="module")
def tex() -> str:
    files = sorted(TEX.glob("*.tex")) if TEX.is_dir() else []
    if not files:
        pytest.skip("the paper's LaTeX source (../shared/paper) is not present")
    return files[0].read_text()


def test_tab1_matches_the_paper(tex: str) -> None:
    table = _table(tex, "Benchmark of open-set semantic segmentation")
    keys = ("aupr", "auroc", "miou_old")
    for method in paper.TAB1["semantickitti"]:
        row = _row(table, method)
        ours = [paper.TAB1[d][method][k] for d in ("semantickitti", "nuscenes") for k in keys]
        assert row == ours, method


@pytest.mark.parametrize("tab, caption", [(paper.TAB3, "SemanticKITTI 18 + 1"),
                                          (paper.TAB4, "nuScenes for 12 + 4")])
def test_il_tables_match_the_paper(tex: str, tab: dict, caption: str) -> None:
    table = _table(tex, caption)
    keys = ("miou", "miou_novel", "miou_old")
    for method in tab["test"]:
        ours = [tab[s][method][k] for s in ("val", "test") for k in keys]
        assert _row(table, method) == ours, method
