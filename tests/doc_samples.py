"""The sample outputs in README.md and docs/*.md, printed by the code, not typed.

A sample is a fenced block after a marker naming the command that prints it::

    <!-- output: cubix-mission check missions/outdoor_trees.yaml -->

or, with commands that set it up first (their output is not shown; a
``cubix-mission`` line runs the CLI, any other line runs in ``bash``)::

    <!-- output
    cubix-mission run missions/frame_8wire.yaml --log runs/f.mcap --quiet
    $ cubix-mission review runs/f.mcap
    -->

``python -m tests.doc_samples`` runs every such command in a scratch directory
holding a copy of ``missions/`` and writes ``$ COMMAND`` and what it printed
(standard output and error) into the block; ``--check`` writes nothing and says
which blocks no longer match. Samples are compared through :func:`mask`, which
hides only what varies from run to run: wall time and what follows from it
(real-time factors, the ``eta`` in wall seconds, microsecond timings), the wall
clock (log names, start times) and the scratch directory's path.
``tests/integration/test_doc_samples.py`` checks the committed samples.
"""

from __future__ import annotations

import contextlib
import difflib
import io
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROMPT = "$ "

#: what differs between two runs of the same command: (pattern, replacement)
MASKS = [
    (re.compile(r"\d{8}T\d{6}Z"), "<stamp>"),
    (re.compile(r"started \d{4}-\d\d-\d\dT\S+"), "started <wall clock>"),
    (re.compile(r"rtf +\d+\.\dx"), "rtf <x>"),
    (re.compile(r"\(~\d+\.\d s wall\)"), "(~<s> wall)"),
    (re.compile(r"in \d+\.\d s wall \(\d+\.\dx real time\)"), "in <s> wall (<x> real time)"),
    (re.compile(r"real-time factor ~\d+\.\d+ \(wall \d+\.\d s"), "real-time factor ~<x> (wall <s>"),
    (re.compile(r"median \d+ us, p99 \d+ us"), "median <us>, p99 <us>"),
]


def mask(text: str) -> str:
    """``text`` with what legitimately varies between runs replaced by placeholders."""
    for pattern, replacement in MASKS:
        text = pattern.sub(replacement, text)
    return text


@dataclass
class Sample:
    """One marked block: ``file`` relative to the checkout, the block's lines
    ``[start, end)`` (between the fences), the setup commands and the shown one."""

    file: str
    start: int
    end: int
    setup: list[str]
    command: str
    text: str

    @property
    def where(self) -> str:
        return f"{self.file}:{self.start}"


def _marker(lines: list[str], i: int) -> tuple[list[str], int] | None:
    """``(commands, index of the line after the marker)`` of a marker at line ``i``."""
    line = lines[i]
    if line.startswith("<!-- output:") and line.rstrip().endswith("-->"):
        return [PROMPT + line[len("<!-- output:") :].rstrip()[:-3].strip()], i + 1
    if line.rstrip() != "<!-- output":
        return None
    end = next(j for j in range(i + 1, len(lines)) if lines[j].strip() == "-->")
    return [c.strip() for c in lines[i + 1 : end] if c.strip()], end + 1


def find_samples(root: Path = ROOT) -> list[Sample]:
    """Every marked sample of README.md and docs/*.md, in file order."""
    out = []
    for path in [root / "README.md", *sorted((root / "docs").glob("*.md"))]:
        lines = path.read_text().splitlines()
        for i in range(len(lines)):
            found = _marker(lines, i)
            if found is None:
                continue
            commands, fence = found
            shown = [c for c in commands if c.startswith(PROMPT)]
            where = f"{path.relative_to(root).as_posix()}:{i + 1}"
            if len(shown) != 1 or commands[-1] != shown[0]:
                raise ValueError(f"{where}: a sample shows one command, its last ('$ ...')")
            if not lines[fence].startswith("```"):
                raise ValueError(f"{where}: no fenced block after the marker")
            end = next(j for j in range(fence + 1, len(lines)) if lines[j].startswith("```"))
            out.append(
                Sample(
                    file=path.relative_to(root).as_posix(),
                    start=fence + 1,
                    end=end,
                    setup=commands[:-1],
                    command=shown[0][len(PROMPT) :],
                    text="\n".join(lines[fence + 1 : end]),
                )
            )
    return out


def run_cli(argv: list[str], cwd: Path) -> str:
    """What ``cubix-mission ARGV`` prints (standard output and error, in order) in ``cwd``,
    run in this process; the once-per-install compile notice left out."""
    from cubix_mission.cli import main

    out = io.StringIO()
    here = Path.cwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            main(argv)
    finally:
        os.chdir(here)
    lines = [line for line in out.getvalue().splitlines() if not line.startswith("compiled core:")]
    return "\n".join(lines)


def run_line(line: str, cwd: Path) -> str:
    """Run one command of a sample in ``cwd``: the CLI in this process, else ``bash``."""
    words = shlex.split(line)
    if words and words[0] == "cubix-mission":
        return run_cli(words[1:], cwd)
    done = subprocess.run(["bash", "-ec", line], cwd=cwd, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{line!r} failed: {done.stderr}")
    return (done.stdout + done.stderr).rstrip("\n")


def scratch() -> tempfile.TemporaryDirectory:
    """A scratch directory holding a copy of the checkout's ``missions/``."""
    tmp = tempfile.TemporaryDirectory(prefix="doc-samples-")
    shutil.copytree(ROOT / "missions", Path(tmp.name) / "missions")
    return tmp


def generate(sample: Sample) -> str:
    """The block text of ``sample``: ``$ COMMAND`` and what it prints now."""
    with scratch() as tmp:
        for line in sample.setup:
            run_line(line, Path(tmp))
        printed = run_line(sample.command, Path(tmp)).replace(tmp, "<scratch>")
    return f"{PROMPT}{sample.command}\n{printed}"


def differences(sample: Sample, text: str) -> str:
    """A diff of the committed block against ``text`` after :func:`mask`; empty if equal."""
    old, new = mask(sample.text).splitlines(), mask(text).splitlines()
    return "\n".join(difflib.unified_diff(old, new, sample.where, "now", lineterm=""))


def write(samples: list[Sample], texts: list[str]) -> None:
    """Put ``texts`` into the samples' blocks (bottom-up, so the line numbers hold)."""
    by_file: dict[str, list[tuple[Sample, str]]] = {}
    for sample, text in zip(samples, texts, strict=True):
        by_file.setdefault(sample.file, []).append((sample, text))
    for name, items in by_file.items():
        path = ROOT / name
        lines = path.read_text().splitlines()
        for sample, text in sorted(items, key=lambda item: -item[0].start):
            lines[sample.start : sample.end] = text.splitlines()
        path.write_text("\n".join(lines) + "\n")


def replay_run(events: list[dict], mission_file: Path, log: str) -> str:
    """What ``cubix-mission run`` printed, rebuilt from the ``run --json`` events of the
    same run (``tests/integration/conftest.py`` runs each shipped mission once with
    ``--json``) through the code that prints it: the start line, the step and fault
    lines (:class:`~cubix_mission.progress.TerminalProgress`) and the summary. The
    wall-time figures are this replay's, which :func:`mask` hides."""
    from types import SimpleNamespace

    from cubix_mission.mission.schema import load_mission
    from cubix_mission.progress import StepEvent, TerminalProgress
    from cubix_mission.run_summary import print_summary, started_line

    out = io.StringIO()
    progress = TerminalProgress(load_mission(mission_file), out, bar=False)
    for e in events:
        fields = {k: v for k, v in e.items() if k != "event"}
        if e["event"] == "run_started":
            print(started_line(e["mission"], e["steps"], e["backend"], e["seed"], log), file=out)
        elif e["event"] == "step":
            progress.on_step(StepEvent(**fields, depth=0 if e.get("parent") is None else 1))
        elif e["event"] == "fault":
            progress.on_fault(SimpleNamespace(**fields))
        elif e["event"] == "run_finished":
            timing = e["control_step_us"]
            result = SimpleNamespace(
                outcome=SimpleNamespace(value=e["outcome"]),
                **{k: e[k] for k in ("message", "duration", "wall_time", "drones")},
                control_step_us=[timing["median"], timing["p99"]] if timing else [],
            )
            print_summary(result, Path(log), out)
    return out.getvalue().rstrip("\n")


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    check = "--check" in args
    only = [a for a in args if a != "--check"]
    samples = [s for s in find_samples() if not only or any(s.file.endswith(o) for o in only)]
    changed: list[tuple[Sample, str]] = []
    for sample in samples:
        print(f"{sample.where}: {sample.command}", file=sys.stderr, flush=True)
        text = generate(sample)
        diff = differences(sample, text)
        if diff:
            changed.append((sample, text))
            print(diff, file=sys.stderr)
    if check:
        return 1 if changed else 0
    # only the samples whose unmasked text changed: the others keep their wall times
    write([s for s, _ in changed], [t for _, t in changed])
    print(f"{len(samples)} samples checked, {len(changed)} changed and rewritten", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
