"""JSON schema of the decoded run metadata (``docs/log-topics.md``, "Metadata record").

The metadata record is not a channel, so the log carries no schema for it; the
review checks it against :data:`METADATA_SCHEMA`. Keys beyond the documented
ones are allowed (callers may add their own); the review reads
``environment.pillars``, so their shape is checked too.
"""

from __future__ import annotations

from typing import Any

from cubix_mission.schemas.encoding import REQUIRED_METADATA

__all__ = ["METADATA_SCHEMA"]


def _vec(size: int) -> dict[str, Any]:
    return {"type": "array", "items": {"type": "number"}, "minItems": size, "maxItems": size}


_PILLAR = {
    "type": "object",
    "properties": {
        "name": {"type": "string"},
        "position": _vec(2),
        "size": _vec(2),
        "z_bottom": {"type": "number"},
        "z_top": {"type": "number"},
    },
    "required": ["name", "position", "size", "z_bottom", "z_top"],
}

METADATA_SCHEMA: dict[str, Any] = {
    "title": "cubix_mission run metadata",
    "type": "object",
    "properties": {
        "mission_file": {"type": "string"},
        "mission_text": {"type": "string"},
        "robot": {"type": "object"},
        "environment": {
            "type": "object",
            "properties": {"pillars": {"type": "array", "items": _PILLAR}},
        },
        "seed": {"type": ["integer", "null"]},
        "software_version": {"type": "string"},
        "start_wall_time": {"type": "string"},
        "command_line": {"type": "array", "items": {"type": "string"}},
        "log_format_version": {"type": "integer", "minimum": 1},
        "mission_name": {"type": "string"},
        "backend": {"type": "string"},
    },
    "required": [*REQUIRED_METADATA, "log_format_version"],
}
