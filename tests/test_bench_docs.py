"""The benchmark figures marked in the docs name rows that ``python -m benchmarks``
writes, and ``python -m benchmarks.render_docs`` rewrites exactly those figures."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from benchmarks.render_docs import FIELDS, doc_files, marks, render

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results.json"


def marked() -> list[tuple[str, re.Match]]:
    return [(p.name, m) for p in doc_files() for m in marks(p.read_text())]


def row_names() -> list[re.Pattern]:
    """The row names the benchmark modules write, as patterns (``{m}`` matches anything)."""
    out = []
    for path in (ROOT / "benchmarks").glob("bench_*.py"):
        for literal in re.findall(r'f?"((?:[a-z0-9_]|\{[^}"]*\})+)"', path.read_text()):
            if len(re.sub(r"\{[^}]*\}", "", literal)) >= 6:  # a name, not "{w}x{h}"
                out.append(re.compile(re.sub(r"\{[^}]*\}", "[a-z0-9_]*", literal)))
    return out


def test_every_marked_figure_names_a_benchmark_row_and_field():
    figures = marked()
    assert sum(page == "README.md" for page, _ in figures) >= 10
    names = row_names()
    for page, m in figures:
        assert m["field"] in FIELDS, (page, m[0])
        assert any(p.fullmatch(m["name"]) for p in names), (page, m["name"])
        assert re.fullmatch(r"\d+(\.\d+)?", m["figure"]), (page, m[0])


def test_render_writes_each_marked_figure_with_its_decimals():
    text = (ROOT / "README.md").read_text()
    rows: dict[str, dict] = {}
    for m in marks(text):
        rows.setdefault(m["name"], {"name": m["name"]})[m["field"]] = float(m["figure"])
    results = list(rows.values())
    assert render(text, results) == text  # the figures as they are: nothing changes
    for r in results:
        for field in FIELDS:
            if field in r:
                r[field] += 1.26
    new = render(text, results)
    for old, now in zip(marks(text), marks(new), strict=True):
        decimals = len(old["figure"].partition(".")[2])
        assert now["figure"] == f"{float(old['figure']) + 1.26:.{decimals}f}"
    assert without_figures(new) == without_figures(text)  # nothing else moved


def without_figures(text: str) -> str:
    return re.sub(r"-->[^<]*<!-- /bench", "--><!-- /bench", text)


@pytest.mark.skipif(not RESULTS.exists(), reason="no committed benchmarks/results.json")
def test_the_docs_give_the_committed_results():
    results = json.loads(RESULTS.read_text())["results"]
    for path in doc_files():
        text = path.read_text()
        assert render(text, results) == text, f"python -m benchmarks.render_docs {RESULTS.name}"
