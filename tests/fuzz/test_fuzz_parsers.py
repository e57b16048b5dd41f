"""Every parser of outside input against mutated and random input (hypothesis).

A parser may raise only its documented error (``MissionError``, ``SettingsError``);
the MAVLink decode path nothing at all. The targets and the mutations are in
``_targets.py``; ``bench/fuzz.py --cases N`` runs the same targets longer and
counts. In CI each test runs the ``ci`` profile's examples (about 60);
``HYPOTHESIS_PROFILE=long`` runs 5000 per test.
"""

from __future__ import annotations

import json
import random
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

sys.path.insert(0, str(Path(__file__).parent))
import contextlib

import _targets as T  # noqa: E402

from companion.link.codec import Codec  # noqa: E402
from companion.mission.files import parse_mission  # noqa: E402
from companion.mission.items import MissionError  # noqa: E402
from companion.settings import SettingsError, load_toml  # noqa: E402


def _assert_ok(target: str, data: bytes) -> None:
    exc = T.run_case(target, data)
    if exc is not None:
        raise AssertionError(
            f"{target}: {type(exc).__name__}: {exc}\ninput: {data[:400]!r}"
        ) from exc


@pytest.mark.parametrize("target", list(T.TARGETS))
@given(data=st.data())
def test_mutated_seeds_raise_only_the_documented_error(target, data):
    seeds = T.seeds_for(target)
    seed = data.draw(st.sampled_from(seeds), label="seed")
    rnd = data.draw(st.randoms(use_true_random=False), label="mutations")
    _assert_ok(target, T.mutate(seed, rnd))


@pytest.mark.parametrize("target", ["codec", "link"])
@given(rnd=st.randoms(use_true_random=False), n=st.integers(1, 4), cut=st.booleans())
def test_random_messages_of_every_type_never_raise(target, rnd, n, cut):
    """Well-formed frames of random types with random field values (NaN, extremes ...)."""
    data = b"".join(T.random_message(rnd) for _ in range(n))
    if cut and data:
        data = data[: rnd.randrange(len(data))]
    _assert_ok(target, data)


@given(st.binary(max_size=600))
def test_random_bytes_never_raise_in_the_codec(data):
    _assert_ok("codec", data)
    _assert_ok("link", data)


def _json_containers(inner):
    return st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner))


_JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    _json_containers,
    max_leaves=12,
)


def _paths(obj, path=()):
    yield path
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, (*path, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, (*path, i))


@given(data=st.data())
def test_a_plan_with_any_value_replaced_raises_only_mission_error(data):
    """Structured: one value anywhere in a valid .plan replaced by arbitrary JSON."""
    plan = json.loads(T.seeds("plan")[0])
    paths = [p for p in _paths(plan) if p]
    where = data.draw(st.sampled_from(paths), label="path")
    value = data.draw(_JSON, label="value")
    node = plan
    for k in where[:-1]:
        node = node[k]
    node[where[-1]] = value
    with contextlib.suppress(MissionError):
        parse_mission(json.dumps(plan), default_width_m=5.0, format="plan")


_TOML_VALUE = st.one_of(
    st.integers(-(2**63), 2**63 - 1),
    st.floats(),
    st.booleans(),
    st.text(max_size=6),
    st.lists(st.floats(), max_size=3),
    st.lists(st.lists(st.integers(-5, 5), max_size=3), max_size=3),
)


def _toml_literal(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return (
            "nan"
            if v != v
            else ("inf" if v == float("inf") else "-inf" if v == -float("inf") else repr(v))
        )
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_literal(x) for x in v) + "]"
    return str(v)


@pytest.mark.parametrize("target", ["scenario", "config"])
@given(data=st.data())
def test_a_toml_file_with_a_field_set_to_anything_raises_only_settings_error(
    target, data, tmp_path_factory
):
    """Structured: one key of a valid file (or an unknown one) given any TOML value."""
    seed = data.draw(st.sampled_from(T.seeds_for(target)), label="seed")
    lines = seed.decode().splitlines()
    keyed = [i for i, ln in enumerate(lines) if "=" in ln and not ln.lstrip().startswith("#")]
    value = _toml_literal(data.draw(_TOML_VALUE, label="value"))
    if keyed and data.draw(st.booleans(), label="existing key"):
        i = data.draw(st.sampled_from(keyed), label="line")
        key = lines[i].split("=", 1)[0]
        lines[i] = f"{key}= {value}"
    else:
        lines.append(f"fuzz_key = {value}")
    _assert_ok(target, "\n".join(lines).encode())


# ---------------------------------------------------------------- regressions


def test_regression_non_utf8_toml_is_a_settings_error(tmp_path):
    """Found by the fuzzer: tomllib let UnicodeDecodeError through load_toml."""
    p = tmp_path / "bad.toml"
    p.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(SettingsError, match="not UTF-8"):
        load_toml(p)


def test_regression_a_directory_is_a_settings_error(tmp_path):
    with pytest.raises(SettingsError, match="cannot read"):
        load_toml(tmp_path)


@settings(max_examples=20)
@given(st.integers(0, 2**32 - 1))
def test_the_codec_survives_a_long_stream_of_junk_between_frames(seed):
    rnd = random.Random(seed)
    frames = T.valid_frames()
    c = Codec(1, 191)
    got = 0
    for _ in range(20):
        c.decode(bytes(rnd.randrange(256) for _ in range(rnd.randrange(50))))
        got += len(c.decode(rnd.choice(frames)))
    assert got >= 1  # junk never swallows every good frame behind it


def test_regression_a_script_item_with_a_nan_param1_is_no_corridor_item():
    """Found by the fuzzer: route_from_items did int(round(NaN)) on a DO_SEND_SCRIPT_MESSAGE
    item (a .plan's ``null`` param, or such an item downloaded from an autopilot): a
    ValueError instead of a route (and in the companion a mission load that failed on
    every step)."""
    from companion.mission.items import MissionItem, route_from_items

    home = MissionItem(seq=0, command=16, frame=0, x_lat_deg=37.0, y_lon_deg=-122.0)
    script = MissionItem(seq=1, command=217, frame=2, param1=float("nan"), param2=9.0)
    wp = MissionItem(seq=2, command=16, frame=3, x_lat_deg=37.001, y_lon_deg=-122.0)
    route = route_from_items([home, script, wp], default_width_m=5.0)
    assert route.widths_m == (5.0,)  # not a width item: the default applies
