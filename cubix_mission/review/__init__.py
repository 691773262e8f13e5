"""Log review: ``cubix-mission review RUN.mcap`` turns a run's MCAP log into a summary and figures.

- :func:`load_run` (:mod:`.data`): the topics as numpy arrays (also from a killed run's log);
- :func:`summarize` (:mod:`.summary`): the review document, a JSON-ready dict whose
  fields ``docs/reviewing-runs.md`` documents;
- :func:`write_figures` (:mod:`.figures`): the PNG figures;
- :func:`format_text`, :func:`add_review_parser`, :func:`run_review` (:mod:`.report`):
  the terminal report and the command line.

The names are imported lazily, so the CLI can register ``review`` without
loading matplotlib for every other command.

Example::

    from cubix_mission.review import load_run, summarize
    doc = summarize(load_run("runs/frame_8wire-20250304T050607Z.mcap"))
    print(doc["outcome"], doc["tracking"]["rms"]["z"])
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "AXES": "summary",
    "FIGURE_NAMES": "figures",
    "REVIEW_FORMAT_VERSION": "summary",
    "ReviewSettings": "summary",
    "RunData": "data",
    "add_review_parser": "report",
    "format_text": "report",
    "load_run": "data",
    "run_review": "report",
    "summarize": "summary",
    "to_json": "report",
    "write_figures": "figures",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
