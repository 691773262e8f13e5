"""Topic names: one definition, the one the schemas and the docs use."""

from __future__ import annotations

from pathlib import Path

import pytest

from cubix_mission.schemas import DRONE_TOPIC_PATTERN, topic_definition, topics

DOCS = Path(__file__).resolve().parents[2] / "docs" / "log-topics.md"


def test_every_topic_constant_has_a_schema_and_is_documented():
    text = DOCS.read_text()
    names = [getattr(topics, n) for n in topics.__all__ if n.isupper() and n != "DRONE_KINDS"]
    assert len(names) == 15
    for name in names:
        assert topic_definition(name) is not None, name
        assert f"`{name}`" in text, name


def test_drone_topics():
    assert topics.drone_topic("d_a", "tag") == "/drone/d_a/tag"
    for kind in topics.DRONE_KINDS:
        assert DRONE_TOPIC_PATTERN.match(topics.drone_topic("d1", kind))
    with pytest.raises(ValueError, match="unknown drone topic kind 'pose'"):
        topics.drone_topic("d1", "pose")
