"""The front-end registry: every configured name has a module, indexes are fitted once per
reference map, and every front-end is deterministic."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from deformap.config import RETRIEVAL_FRONT_ENDS, Config
from deformap.errors import ConfigError
from deformap.retrieval import build_index, front_end_names, get_front_end, retrieve
from deformap.retrieval import registry as registry_module
from deformap.testing.retrieval_data import planted_maps

HAVE_FAISS = importlib.util.find_spec("faiss") is not None
# The 'ann' front-end needs faiss (the 'ann' extra); without it its tests skip, the rest still run.
FRONT_ENDS = [pytest.param(n, marks=pytest.mark.skipif(n == "ann" and not HAVE_FAISS, reason="faiss not installed"))
              for n in RETRIEVAL_FRONT_ENDS]


@pytest.fixture(scope="module")
def planted() -> tuple:
    return planted_maps(n_query=60, n_reference=400, dim=192, noise=0.02, seed=11)


def test_registry_and_config_list_the_same_front_ends() -> None:
    assert sorted(front_end_names()) == sorted(RETRIEVAL_FRONT_ENDS)
    for name in RETRIEVAL_FRONT_ENDS:
        spec = get_front_end(name)
        assert spec.name == name and spec.description
    with pytest.raises(ConfigError, match="unknown front-end 'nope'.*paper"):
        get_front_end("nope")


@pytest.mark.parametrize("name", FRONT_ENDS)
def test_every_front_end_returns_the_same_pairs_on_identical_inputs(name: str, planted: tuple) -> None:
    query, reference, _ = planted
    config = Config().replace(retrieval=name)
    first = retrieve(query, reference, config)
    second = retrieve(query.replace(), reference.replace(), config)  # fresh objects, same values
    index = build_index(reference.descriptors.copy(), config, reference.name)
    third = index.search(query.descriptors.copy(), query.name)
    fourth = index.search(query.descriptors.copy(), query.name)
    for other in (second, third, fourth):
        np.testing.assert_array_equal(first.pairs, other.pairs)
        np.testing.assert_array_equal(first.distances, other.distances)
        np.testing.assert_array_equal(first.seeds, other.seeds)
    assert first.front_end == name and first.seconds_search >= 0.0 and first.seconds_fit >= 0.0
    # l2_distances are the pairs' descriptor L2 for every front-end
    q, r = query.descriptors[first.pairs[:, 0]].astype(np.float64), reference.descriptors[first.pairs[:, 1]]
    np.testing.assert_allclose(first.l2_distances, np.linalg.norm(q - r, axis=1), rtol=1e-5)
    assert index.front_end == name and index.size == len(reference)


@pytest.mark.parametrize("name", FRONT_ENDS)
def test_the_index_is_built_once_per_reference_map(name: str, planted: tuple,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    query, reference, _ = planted
    spec = get_front_end(name)
    builds: list[int] = []

    def counting(descriptors, config, ref_name):  # type: ignore[no-untyped-def]
        builds.append(1)
        return spec.build(descriptors, config, ref_name)

    monkeypatch.setitem(registry_module._REGISTRY, name, spec.__class__(spec.name, spec.description, counting))
    config = Config().replace(retrieval=name)
    index = build_index(reference.descriptors, config, reference.name)
    fit_seconds = index.seconds_fit
    results = [index.search(query.descriptors[part], query.name) for part in (slice(0, 30), slice(30, 60))]
    assert len(builds) == 1
    assert all(r.seconds_fit == fit_seconds for r in results)  # every result reports the one build


def test_ann_without_faiss_names_the_extra(planted: tuple, monkeypatch: pytest.MonkeyPatch) -> None:
    import builtins

    from deformap.errors import InputError

    real_import = builtins.__import__

    def no_faiss(name, *args, **kwargs):  # type: ignore[no-untyped-def]
        if name == "faiss" or name.startswith("faiss."):
            raise ImportError("No module named 'faiss'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_faiss)
    _, reference, _ = planted
    with pytest.raises(InputError, match=r"front-end 'ann' needs faiss.*'ann' extra"):
        build_index(reference.descriptors, Config().replace(retrieval="ann"), reference.name)


@pytest.mark.parametrize("name", FRONT_ENDS)
def test_the_index_cache_builds_once_per_reference_descriptors_and_config(name: str, planted: tuple) -> None:
    from deformap.retrieval.cache import IndexCache, descriptor_digest

    query, reference, _ = planted
    cache = IndexCache(capacity=2)
    config = Config().replace(retrieval=name)
    first = cache.index(reference.descriptors, config, "a")
    again = cache.index(reference.descriptors.copy(), config, "b")  # equal values, another map's name
    assert (cache.builds, cache.hits) == (1, 1) and again.name == "b" and first.name == "a"
    np.testing.assert_array_equal(first.search(query.descriptors).pairs, again.search(query.descriptors).pairs)
    cache.index(reference.descriptors, config.replace(per_query=3), "a")  # another config: another build
    changed = reference.descriptors.copy()
    changed[0, 0] += 1.0
    assert descriptor_digest(changed) != descriptor_digest(reference.descriptors)
    cache.index(changed, config, "a")  # other descriptors: another build; capacity 2 evicts the first
    assert cache.builds == 3 and len(cache) == 2
    cache.index(reference.descriptors, config, "a")
    assert cache.builds == 4


@pytest.mark.skipif(not HAVE_FAISS, reason="faiss not installed")
def test_ann_keeps_the_exact_top_lists_on_a_generated_case() -> None:
    from deformap.testing.retrieval_data import random_descriptors

    rng = np.random.default_rng(5)
    reference = random_descriptors(1_500, 256, rng)
    query = reference[rng.permutation(1_500)[:300]] + 0.05 * rng.standard_normal((300, 256)).astype(np.float32)
    exact = build_index(reference, Config().replace(retrieval="exact")).search(query)
    ann = build_index(reference, Config().replace(retrieval="ann")).search(query)

    def keys(pairs: np.ndarray) -> set[tuple[int, int]]:
        return set(map(tuple, pairs.tolist()))

    assert len(keys(ann.pairs) & keys(exact.pairs)) / len(keys(exact.pairs)) >= 0.95
    assert ann.candidates_compared == 300 * Config().retrieval.ann.candidates
    # a pair both found has the same distance up to float32 accumulation
    common = {p: d for p, d in zip(map(tuple, exact.pairs.tolist()), exact.distances)}
    for p, d in zip(map(tuple, ann.pairs.tolist()), ann.distances):
        if p in common:
            assert d == pytest.approx(common[p], rel=1e-5)
