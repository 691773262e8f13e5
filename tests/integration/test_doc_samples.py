"""The sample outputs committed in README.md and docs/*.md are what the code prints
(``python -m tests.doc_samples`` writes them; it masks what varies between runs).

Checked cheaply: ``check`` and other quick commands run again here, in this process;
a ``run`` of a shipped mission is rebuilt from the ``run --json`` events of this
session's run of it (tests/integration/conftest.py) through the code that prints
it; a ``review`` of such a run reviews this session's log of it.
"""

from __future__ import annotations

import json
import shlex

import pytest

from tests.doc_samples import differences, find_samples, generate, replay_run
from tests.integration.conftest import MISSIONS, ROOT

SAMPLES = find_samples()


def shipped_run(line: str) -> tuple[str, str | None, str | None] | None:
    """``(mission, --log or None, --reality or None)`` of ``cubix-mission run
    missions/NAME.yaml [--log L] [--quiet] [--reality R]``, else None."""
    words = shlex.split(line)
    if words[:2] != ["cubix-mission", "run"] or not words[2].startswith("missions/"):
        return None
    rest = words[3:]
    log = rest[rest.index("--log") + 1] if "--log" in rest else None
    reality = rest[rest.index("--reality") + 1] if "--reality" in rest else None
    if [w for w in rest if w not in ("--log", log, "--quiet", "--reality", reality)]:
        return None
    return words[2].removeprefix("missions/").removesuffix(".yaml"), log, reality


def kind(sample) -> str:
    """How the test checks ``sample``: ``run`` (replayed from this session's run of a
    shipped mission: those run on the ideal plant, tests/integration/conftest.py),
    ``real`` (a shipped run on another plant, the default: run again), ``review`` (of a
    shipped run), ``quick``."""
    runs = [line for line in sample.setup if line.startswith("cubix-mission")]
    shown = shlex.split(sample.command)[:2]
    if not runs and shown != ["cubix-mission", "run"]:
        return "quick"
    shipped = shipped_run(sample.command)
    if not runs and shipped:
        return "run" if shipped[2] == "ideal" else "real"
    if shown == ["cubix-mission", "review"] and len(runs) == 1:
        setup = shipped_run(runs[0])
        if setup and setup[2] == "ideal":
            return "review"
    return "unknown"


def of_kind(name: str) -> list:
    return [s for s in SAMPLES if kind(s) == name]


def test_the_docs_samples_are_found_and_each_can_be_checked():
    found = {(s.file, s.command) for s in SAMPLES}
    assert {
        ("README.md", "cubix-mission run missions/outdoor_trees.yaml"),
        ("docs/cli.md", "cubix-mission check missions/outdoor_trees.yaml"),
        ("docs/reviewing-runs.md", "cubix-mission review runs/f.mcap"),
        ("docs/missions.md", "cubix-mission check bad.yaml"),
    } <= found
    assert [s.where for s in SAMPLES if kind(s) == "unknown"] == []


@pytest.mark.parametrize("sample", of_kind("quick"), ids=lambda s: s.where)
def test_quick_sample_is_what_the_command_prints(sample):
    assert not differences(sample, generate(sample)), "python -m tests.doc_samples"


@pytest.mark.slow
@pytest.mark.parametrize("sample", of_kind("run"), ids=lambda s: s.where)
def test_run_sample_is_what_the_run_printed(sample, mission_log, shared_dir):
    name = shipped_run(sample.command)[0]
    mission_log(name)
    events = [json.loads(line) for line in (shared_dir / f"{name}.ndjson").read_text().splitlines()]
    printed = replay_run(events, MISSIONS / f"{name}.yaml", f"runs/{name}-20260101T000000Z.mcap")
    text = f"$ {sample.command}\n{printed}"
    assert not differences(sample, text), "python -m tests.doc_samples"


@pytest.mark.slow
@pytest.mark.parametrize("sample", of_kind("real"), ids=lambda s: s.where)
def test_real_run_sample_is_what_the_run_prints(sample):
    """The README's run (the default plant, which the session's shared runs do not use):
    run again (outdoor_trees: about 3 CPU-s)."""
    assert not differences(sample, generate(sample)), "python -m tests.doc_samples"


def review_run(sample) -> tuple[str, str | None, str | None]:
    """``(mission, --log)`` of the shipped run a review sample sets up."""
    return shipped_run(next(line for line in sample.setup if line.startswith("cubix-mission")))


def review_samples(mission: str) -> list:
    """The samples that show ``review`` of a run of the shipped ``mission``."""
    return [s for s in of_kind("review") if review_run(s)[0] == mission]


def review_sample_differences(sample, printed: str, log: str) -> str:
    """How ``printed``, ``review LOG`` of this session's run (``log``: its path) of the
    sample's mission, differs from the sample. Checked where the review already runs,
    test_review_logs.py's figure test (a review of frame_8wire costs 1.5 CPU-s)."""
    shown_log = review_run(sample)[1]
    printed = printed.replace(log, shown_log).replace(f"{ROOT}/", "")  # the session's paths
    printed = "\n".join(line for line in printed.splitlines() if not line.startswith("figures: "))
    return differences(sample, f"$ {sample.command}\n{printed}")


def test_every_review_sample_is_checked():
    from tests.integration.test_review_logs import FIGURE_CASES

    reviewed = {name for name, _ in FIGURE_CASES}
    assert of_kind("review"), "docs/reviewing-runs.md shows a review"
    assert {review_run(s)[0] for s in of_kind("review")} <= reviewed
    for sample in of_kind("review"):
        assert shlex.split(sample.command)[2:] == [review_run(sample)[1]]
