"""``JsonTemplate``: a message filled into a template has the bytes of its encoding."""

from __future__ import annotations

import math

import pytest

from cubix_mission.errors import LogError
from cubix_mission.schemas.encoding import JsonTemplate, encode_message, encoded_floats


def _message(name, x, y, label, n):
    return {"id": name, "p": {"x": x, "y": [y, 2.5]}, "label": label, "n": n, "k": [{}, []]}


def test_a_filled_template_is_the_encoded_message():
    template = JsonTemplate(lambda x, y, label, n: _message('a "b"', x, y, label, n), 4)
    for x, y, label, n in [
        (0.1, -0.0, "w1 12 N", 3),
        (1e-5, 1e16, 'quote " and \\ é', -7),
        (math.nan, math.inf, "", 0),
        (5e-324, -1e300, "\x01", 2**40),
    ]:
        floats = encoded_floats([x, y])
        values = [*floats, encode_message(label), encode_message(n)]
        assert template.fill(values) == encode_message(_message('a "b"', x, y, label, n))
    assert encoded_floats([]) == []


def test_a_slot_must_be_a_whole_value():
    with pytest.raises(LogError, match="whole JSON value"):
        JsonTemplate(lambda x: {"text": f"at {x} m"}, 1)
    with pytest.raises(LogError, match="whole JSON value"):
        JsonTemplate(lambda x, y: {"x": x}, 2)  # y is not in the message


def test_one_slot_and_percent_signs_in_the_constant_text():
    template = JsonTemplate(lambda x: {"unit": "%s %d %%", "x": x}, 1)
    assert template.fill([b"1.5"]) == encode_message({"unit": "%s %d %%", "x": 1.5})
