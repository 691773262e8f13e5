"""Benchmark figures in the docs, written from ``python -m benchmarks --json`` results.

A figure the benchmarks measure is marked where the docs give it::

    controller step for 8 wires <!-- bench controller_step_m8 median_us -->6.7<!-- /bench --> us

(the benchmark row's ``name`` and the field: ``median_us``, ``p99_us``, ``value``,
or ``without_log`` of the mission rows). ``python -m benchmarks.render_docs RESULTS.json``
writes each marked figure of README.md and docs/*.md from that file, with as many
decimals as the figure had; ``--check`` writes nothing and lists the figures that
differ. A benchmark run on a loaded machine gives other figures: render from a run
you would quote (docs/performance.md says how they were taken).
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIELDS = ("median_us", "p99_us", "value", "without_log")
MARK = re.compile(
    r"<!-- bench (?P<name>[a-z0-9_]+) (?P<field>[a-z0-9_]+) -->(?P<figure>[^<]*)<!-- /bench -->"
)


def doc_files(root: Path = ROOT) -> list[Path]:
    return [root / "README.md", *sorted((root / "docs").glob("*.md"))]


def marks(text: str) -> list[re.Match]:
    """The marked figures of a page."""
    return list(MARK.finditer(text))


def _formatted(value: float, like: str) -> str:
    decimals = len(like.split(".")[1]) if "." in like else 0
    return f"{value:.{decimals}f}"


def render(text: str, results: list[dict]) -> str:
    """``text`` with each marked figure set from ``results`` (the ``results`` list of
    ``python -m benchmarks --json``). Raises KeyError for a row or field not in it."""
    rows = {r["name"]: r for r in results}

    def figure(m: re.Match) -> str:
        value = rows[m["name"]][m["field"]]
        return m[0].replace(f"-->{m['figure']}<!--", f"-->{_formatted(value, m['figure'])}<!--")

    return MARK.sub(figure, text)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    check = "--check" in args
    files = [a for a in args if a != "--check"]
    if len(files) != 1:
        print("usage: python -m benchmarks.render_docs RESULTS.json [--check]", file=sys.stderr)
        return 2
    results = json.loads(Path(files[0]).read_text())["results"]
    changed = 0
    for path in doc_files():
        text = path.read_text()
        new = render(text, results)
        for old, now in zip(marks(text), marks(new), strict=True):
            if old["figure"] != now["figure"]:
                changed += 1
                where = f"{path.relative_to(ROOT)}:{text[: old.start()].count(chr(10)) + 1}"
                print(f"{where}: {old['name']} {old['field']} {old['figure']} -> {now['figure']}")
        if new != text and not check:
            path.write_text(new)
    return 1 if check and changed else 0


if __name__ == "__main__":
    sys.exit(main())
