"""The step-kind registry (entry points, the package's own modules) and the step
events a run writes to its log (``/mission/step``, nested steps with their parent)."""

from __future__ import annotations

from importlib.metadata import entry_points

import pytest

from cubix_mission.errors import ConfigError, MissionError
from cubix_mission.log import RunLogger, run_metadata
from cubix_mission.log_reader import LogReader
from cubix_mission.mission import step_schema
from cubix_mission.mission.executor import Executor, RunOutcome
from cubix_mission.mission.mock_backend import MockBackend
from cubix_mission.mission.steps import Step, StepParams, StepStatus
from cubix_mission.mission.steps.hold import HoldStep
from cubix_mission.mission.steps.registry import (
    GROUP,
    StepRegistry,
    builtin_step_classes,
    default_registry,
)
from cubix_mission.mission.telemetry import Telemetry

from .helpers import mission


def test_every_kind_of_the_package_is_an_installed_entry_point():
    """A new ``steps/<kind>.py`` without its line in pyproject.toml fails here."""
    installed = {ep.name: ep.value for ep in entry_points(group=GROUP)}
    builtin = {c.kind: f"{c.__module__}:{c.__name__}" for c in builtin_step_classes()}
    assert installed == builtin
    assert set(default_registry().kinds()) == set(builtin)


def test_a_kind_file_without_its_entry_point_is_named_in_the_error(tmp_path, monkeypatch):
    # as if steps/hold.py were new and its entry-point line missing
    without_hold = StepRegistry(c for c in builtin_step_classes() if c.kind != "hold")
    monkeypatch.setattr(step_schema, "default_registry", lambda: without_hold)
    with pytest.raises(MissionError, match=r"kind 'hold'.*steps\.hold exists but is not regis"):
        mission(tmp_path, "  - hold: {duration: 1}\n")
    with pytest.raises(MissionError) as info:
        mission(tmp_path, "  - hover: {duration: 1}\n")
    assert "exists but" not in str(info.value)


def test_each_kind_class_is_complete():
    for kind in default_registry().kinds():
        cls = default_registry().get(kind)
        assert cls.kind == kind
        assert cls.__doc__ and issubclass(cls.Params, StepParams)
        assert cls.Params.__dataclass_params__.frozen
        assert cls.__module__.endswith(f".{kind}"), "one file per kind, named after it"
    assert default_registry().driving_kinds() == (
        "tension_up",
        "move",
        "tension",
        "hold",
        "calibrate_anchors",
        "identify_payload",
    )


def test_registration_refuses_a_wrong_name_twice_a_kind_and_a_non_step():
    class OtherHold(HoldStep):
        pass

    registry = StepRegistry([HoldStep])
    with pytest.raises(ConfigError, match="'pause' is registered with HoldStep, whose kind"):
        registry.register(HoldStep, "pause")
    with pytest.raises(ConfigError, match="step kind 'hold' is registered twice"):
        registry.register(OtherHold)
    with pytest.raises(ConfigError, match="is not a Step with a kind"):
        registry.register(dict)
    registry.register(HoldStep)  # the same class again is fine
    assert registry.kinds() == ("hold",)


def test_a_registry_builds_the_step_of_a_spec(tmp_path):
    (spec,) = mission(tmp_path, "  - hold: {duration: 0.1}\n").steps
    step = StepRegistry([HoldStep]).build(spec)
    assert isinstance(step, HoldStep) and isinstance(step, Step)
    assert step.params is spec.params and step.least_duration() == 0.1
    with pytest.raises(KeyError):
        StepRegistry().build(spec)


def test_step_events_go_to_the_log_with_the_parent_of_nested_steps(tmp_path):
    m = mission(
        tmp_path,
        """  - hold: {name: first, duration: 0.02}
  - parallel:
      name: group
      steps:
        - hold: {name: a, duration: 0.03}
        - hold: {name: b, duration: 0.5, timeout: 0.05, on_failure: continue}
""",
    )
    backend = MockBackend(m.robot, position=m.start.position)
    path = tmp_path / "run.mcap"
    meta = run_metadata(
        mission_file="unit.yaml",
        mission_text=m.text,
        robot=m.robot,
        environment=m.environment,
        seed=0,
        command_line=["test"],
    )
    with RunLogger(path, metadata=meta, validate=True) as logger:
        telemetry = Telemetry(logger, m)
        result = Executor(m, backend, backend, site=backend, telemetry=telemetry, drones={}).run()
    assert result.outcome is RunOutcome.SUCCEEDED
    events = [msg for _, msg in LogReader(path).read_topic("/mission/step")]
    seen = [(e["name"], e["status"], e.get("parent")) for e in events]
    assert seen == [
        ("first", "started", None),
        ("first", "succeeded", None),
        ("group", "started", None),
        ("a", "started", 1),
        ("b", "started", 1),
        ("a", "succeeded", 1),
        ("b", "failed", 1),
        ("group", "succeeded", None),
    ]
    assert all("parent" not in e for e in events if e["name"] in ("first", "group"))
    b_failed = next(e for e in events if e["name"] == "b" and e["status"] == "failed")
    assert b_failed["kind"] == "hold" and b_failed["index"] == 1 and b_failed["attempt"] == 1
    assert b_failed["message"].startswith("timed out after")
    faults = [msg for _, msg in LogReader(path).read_topic("/mission/fault")]
    assert [f["kind"] for f in faults] == ["step_timeout"]
    assert StepStatus.SUCCEEDED.value == "succeeded"
