"""Property tests of the four readers (map, match, descriptors, config) on corrupted bytes and
random field values: each returns its value or raises bad input (InputError, exit 2), nothing
else. Bounded example counts keep this in ``make test``; ``benchmarks/fuzz.py`` runs the long
version (100,000 inputs)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from deformap.config import Config
from deformap.errors import ConfigError
from deformap.testing.fuzzing import KINDS, judge, mutate, random_fields, valid_examples

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


class _Examples(tuple):
    def __repr__(self) -> str:  # hypothesis prints the arguments of a failing case: keep it short
        return "<valid example files>"


@pytest.fixture(scope="module")
def examples(tmp_path_factory) -> tuple[Path, dict[str, bytes]]:
    folder = tmp_path_factory.mktemp("fuzz")
    return _Examples((folder, valid_examples(folder / "valid")))


def _suffix(kind: str) -> str:
    return ".json" if kind in ("match", "config") else ".npz"


def test_the_valid_examples_read(examples) -> None:
    folder, valid = examples
    for kind in KINDS:
        path = folder / f"ok_{kind}{_suffix(kind)}"
        path.write_bytes(valid[kind])
        assert judge(kind, path) is None


@pytest.mark.parametrize("kind", KINDS)
@SETTINGS
@given(seed=st.integers(0, 2**32 - 1))
def test_corrupted_bytes_are_bad_input_or_read(examples, kind, seed) -> None:
    folder, valid = examples
    path = folder / f"bytes_{kind}{_suffix(kind)}"
    path.write_bytes(mutate(valid[kind], np.random.default_rng(seed)))
    assert judge(kind, path) is None


@pytest.mark.parametrize("kind", KINDS)
@SETTINGS
@given(seed=st.integers(0, 2**32 - 1))
def test_random_field_values_are_bad_input_or_read(examples, kind, seed) -> None:
    folder, valid = examples
    path = folder / f"fields_{kind}{_suffix(kind)}"
    path.write_bytes(random_fields(kind, valid[kind], np.random.default_rng(seed)))
    assert judge(kind, path) is None


@pytest.mark.parametrize("kind", KINDS)
@SETTINGS
@given(cut=st.integers(0, 10**6), junk=st.binary(max_size=48))
def test_cut_and_spliced_files(examples, kind, cut, junk) -> None:
    folder, valid = examples
    data = valid[kind]
    at = cut % (len(data) + 1)
    path = folder / f"splice_{kind}{_suffix(kind)}"
    path.write_bytes(data[:at] + junk + data[at + len(junk):])
    assert judge(kind, path) is None


_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=12)


@settings(max_examples=150, deadline=None)
@given(values=st.dictionaries(st.sampled_from([f.name for f in dataclasses.fields(Config)]), _json, max_size=4))
def test_config_from_random_json_is_valid_or_a_config_error(values) -> None:
    try:
        config = Config.from_dict(values)
    except ConfigError:
        return
    json.dumps(config.to_dict(), allow_nan=False)  # whatever is accepted can be recorded in an output


@pytest.mark.parametrize("value", ["paper", [1, 2], 5, ["ab"]])
def test_a_match_files_config_that_is_not_an_object_is_a_config_error(value) -> None:
    """Found by benchmarks/fuzz.py (seed 28001): ``evaluate`` read a match file whose 'config' was a
    string and exited 1 with a ValueError from dict()."""
    with pytest.raises(ConfigError, match="expected an object"):
        Config.from_dict(value)
