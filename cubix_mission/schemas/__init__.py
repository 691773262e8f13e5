"""Topic definitions of the run log: topic name -> schema name and JSON schema (contract).

Two families (DESIGN section 6, ``docs/log-topics.md``):

- project topics (``/cubix/*``, ``/mission/*``, ``/drone/<name>/{state,command,tag}``,
  ``/sim/truth``) with the schemas of :mod:`cubix_mission.schemas.project`;
- visual topics with Foxglove's schema names and Foxglove's official JSON
  schemas, copied verbatim from the npm package ``@foxglove/schemas`` 2.1.0
  (MIT licence, export ``jsonschema``) into ``schemas/json/``: ``/scene`` and
  ``/scene/static`` (``foxglove.SceneUpdate``), ``/tf``
  (``foxglove.FrameTransforms``), ``/log`` (``foxglove.Log``) and
  ``/drone/<name>/image`` (``foxglove.CompressedImage``).

Drone topics are templated: every ``/drone/<name>/state`` shares one schema.
"""

from __future__ import annotations

import functools
import json
import re
from dataclasses import dataclass
from importlib import resources
from typing import Any

from cubix_mission.errors import LogError
from cubix_mission.schemas import topics
from cubix_mission.schemas.project import DRONE_SCHEMAS, PROJECT_SCHEMAS

__all__ = [
    "TopicDefinition",
    "topic_definition",
    "schema_problem",
    "foxglove_schema",
    "project_topics",
    "FOXGLOVE_TOPICS",
    "DRONE_TOPIC_PATTERN",
]

#: Fixed visual topics -> Foxglove schema name.
FOXGLOVE_TOPICS: dict[str, str] = {
    topics.SCENE: "foxglove.SceneUpdate",
    topics.SCENE_STATIC: "foxglove.SceneUpdate",
    topics.TF: "foxglove.FrameTransforms",
    topics.LOG: "foxglove.Log",
}

#: ``/drone/<name>/<leaf>``; a drone name is letters, digits, ``_`` and ``-``.
DRONE_TOPIC_PATTERN = re.compile(
    r"^/drone/([A-Za-z0-9_\-]+)/(" + "|".join(topics.DRONE_KINDS) + ")$"
)

_FLUSH_AT_ONCE = frozenset({topics.STEP, topics.FAULT, topics.COMMAND})


@dataclass(frozen=True)
class TopicDefinition:
    """How one topic is written.

    Attributes:
        topic: the concrete topic name.
        schema_name: MCAP schema name (``cubix_mission.CubixState``, ``foxglove.Log``).
        schema: the JSON schema (a dict, ``"type": "object"``).
        flush_at_once: rare and important topics (step events, faults) are
            flushed to the file as soon as they are written.
    """

    topic: str
    schema_name: str
    schema: dict[str, Any]
    flush_at_once: bool = False


@functools.cache
def foxglove_schema(name: str) -> dict[str, Any]:
    """The official Foxglove JSON schema ``name`` (e.g. ``"foxglove.SceneUpdate"``).

    Raises:
        KeyError: the schema is not shipped (choices: the values of :data:`FOXGLOVE_TOPICS`
            and ``foxglove.CompressedImage``).
    """
    ref = resources.files(__name__) / "json" / f"{name}.json"
    if not ref.is_file():
        raise KeyError(
            f"Foxglove schema {name!r} is not shipped (choices: foxglove.SceneUpdate, "
            "foxglove.FrameTransforms, foxglove.Log, foxglove.CompressedImage)"
        )
    return json.loads(ref.read_text(encoding="utf-8"))


def project_topics() -> list[str]:
    """All fixed topic names (drone topics are shown with ``<name>``)."""
    drone = [f"/drone/<name>/{leaf}" for leaf in (*DRONE_SCHEMAS, "image")]
    return [*PROJECT_SCHEMAS, *FOXGLOVE_TOPICS, *drone]


def topic_definition(topic: str) -> TopicDefinition | None:
    """The definition of a project or visual topic, or None if the name is not ours.

    Args:
        topic: concrete topic name, e.g. ``/cubix/state`` or ``/drone/d1/tag``.
    """
    if topic in PROJECT_SCHEMAS:
        name, schema = PROJECT_SCHEMAS[topic]
        return TopicDefinition(topic, name, schema, topic in _FLUSH_AT_ONCE)
    if topic in FOXGLOVE_TOPICS:
        name = FOXGLOVE_TOPICS[topic]
        return TopicDefinition(topic, name, foxglove_schema(name))
    match = DRONE_TOPIC_PATTERN.match(topic)
    if match is None:
        return None
    leaf = match.group(2)
    if leaf == "image":
        return TopicDefinition(
            topic, "foxglove.CompressedImage", foxglove_schema("foxglove.CompressedImage")
        )
    name, schema = DRONE_SCHEMAS[leaf]
    return TopicDefinition(topic, name, schema)


_VALIDATORS: dict[int, tuple[dict, Any]] = {}


def schema_problem(definition: TopicDefinition, message: Any) -> str | None:
    """The first way ``message`` (plain JSON data) breaks its topic's schema, or None.

    Uses the ``jsonschema`` package (validators are cached per schema).

    Raises:
        LogError: ``jsonschema`` is not installed.
    """
    entry = _VALIDATORS.get(id(definition.schema))
    if entry is None:
        try:
            import jsonschema
        except ImportError as e:  # pragma: no cover - depends on the environment
            raise LogError("schema validation needs the jsonschema package") from e
        cls = jsonschema.validators.validator_for(definition.schema)
        entry = _VALIDATORS[id(definition.schema)] = (definition.schema, cls(definition.schema))
    error = next(iter(entry[1].iter_errors(message)), None)
    if error is None:
        return None
    where = "/".join(str(p) for p in error.absolute_path) or "<root>"
    return f"field {where} breaks schema {definition.schema_name}: {error.message}"
