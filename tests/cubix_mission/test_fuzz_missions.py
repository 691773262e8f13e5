"""Fuzzing the YAML loader and the mission schema: only ever a clean error, bounded."""

import signal
from contextlib import contextmanager
from pathlib import Path

import yaml
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from cubix_mission.errors import MissionError
from cubix_mission.mission.schema import parse_mission
from cubix_mission.yamlio import MAX_FILE_BYTES, load_yaml

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
GOOD = yaml.safe_load((MISSIONS / "frame_8wire.yaml").read_text())
SETTINGS = settings(
    max_examples=60,  # the 510 seeded hostile files of test_fuzz_hostile_missions add to these
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@contextmanager
def time_limit(seconds: float):
    def boom(*_):
        raise TimeoutError(f"took longer than {seconds} s")

    old = signal.signal(signal.SIGALRM, boom)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def load_text(text: str):
    """The CLI path: text -> document -> mission; only MissionError may escape."""
    with time_limit(5.0):
        try:
            doc = load_yaml("fuzz.yaml", text=text)
            return parse_mission(doc, text)
        except MissionError as e:
            assert "fuzz.yaml" in str(e)
            return None


scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**30), 10**30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20),
)
values = st.recursive(
    scalars,
    lambda kids: st.one_of(
        st.lists(kids, max_size=5), st.dictionaries(st.text(max_size=10), kids, max_size=5)
    ),
    max_leaves=30,
)


@seed(20261213)
@SETTINGS
@given(st.text(max_size=400))
def test_random_text(text):
    load_text(text)


@seed(20261213)
@SETTINGS
@given(values)
def test_random_structures(data):
    load_text(yaml.safe_dump(data, allow_unicode=True))


def paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from paths(v, (*prefix, i))


ALL_PATHS = [p for p in paths(GOOD) if p]


def mutated(path, value):
    import copy

    data = copy.deepcopy(GOOD)
    node = data
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return data


@seed(20261213)
@SETTINGS
@given(st.sampled_from(ALL_PATHS), values)
def test_mutated_shipped_mission(path, value):
    load_text(yaml.safe_dump(mutated(path, value), allow_unicode=True))


def test_hostile_inputs_are_refused_quickly():
    bomb = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{chr(98 + i)}: &{chr(98 + i)} [*{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}]\n"
        for i in range(8)
    )
    for text, message in [
        (bomb, "aliases"),
        ("x: " + "[" * 200 + "]" * 200, "nesting"),
        ("seed: 1e999\nname: n\nwires: []\nsteps: []\n", "seed"),
        ("name: n\nmax_duration: .nan\n", "finite"),
        ("name: n\nseed: 99999999999999999999999999999999\n", "seed"),
        ("a: 1\n" * 10, "duplicate key"),
        ("name: !!python/object:os.system x\n", "YAML error"),
    ]:
        with time_limit(5.0):
            try:
                parse_mission(load_yaml("h.yaml", text=text), text)
                raise AssertionError(f"accepted: {text[:40]!r}")
            except MissionError as e:
                assert message in str(e), (message, str(e)[:300])
    huge = "# " + "x" * MAX_FILE_BYTES
    try:
        load_yaml("big.yaml", text=huge)
        raise AssertionError("accepted a huge file")
    except MissionError as e:
        assert "larger than" in str(e)
