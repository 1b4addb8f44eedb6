"""Retrieval of image correspondences and seeds (docs/design.md, "Retrieval"), hash path against the oracle."""

from __future__ import annotations

import numpy as np
import pytest

from deformap.config import Config
from deformap.errors import InputError, RetrievalError
from deformap.retrieval import (
    RetrievalResult,
    build_index,
    ground_truth_precision,
    retrieve,
    retrieve_descriptors,
)
from deformap.retrieval.codes import hamming
from deformap.testing.retrieval_data import planted_maps, random_descriptors


@pytest.fixture(scope="module")
def planted() -> tuple:
    return planted_maps(n_query=200, n_reference=600, dim=192, noise=0.03, seed=1)


def test_planted_duplicate_found_iff_within_radius(planted: tuple) -> None:
    query, reference, truth = planted
    config = Config()
    index = build_index(reference.descriptors, config)
    distance = hamming(index.projection.encode(query.descriptors), index.codes[truth])
    near, far = distance <= config.retrieval.hamming_radius, distance > config.retrieval.hamming_radius
    assert near.sum() > 50 and far.sum() > 20  # both cases are exercised
    assert index.table.sizes.max() <= config.retrieval.bucket_cap  # no planted item is lost to the cap
    result = retrieve(query, reference, config)
    found = {tuple(p) for p in result.pairs.tolist()}
    for i in range(len(query)):
        assert ((i, int(truth[i])) in found) == bool(near[i])


def test_probing_visits_21_buckets_per_query(planted: tuple) -> None:
    query, reference, _ = planted
    result = retrieve(query, reference, Config())
    assert result.buckets_probed == 21 * len(query)
    result = retrieve(query, reference, Config().replace(hamming_radius=2))
    assert result.buckets_probed == (1 + 20 + 190) * len(query)


def test_cap_drops_a_bucket_of_near_identical_images() -> None:
    rng = np.random.default_rng(4)
    reference = random_descriptors(400, 160, rng)
    # 150 copies of one image: one code, one bucket of at least 150 items; the query is one more.
    reference[:150] = reference[0]
    query = reference[:1].copy()
    capped = retrieve_descriptors(query, reference, Config())
    assert capped.buckets_dropped == 1
    assert not np.isin(capped.pairs[:, 1], np.arange(150)).any()
    uncapped = retrieve_descriptors(query, reference, Config().replace(bucket_cap=1000))
    assert uncapped.buckets_dropped == 0
    assert np.isin(uncapped.pairs[:, 1], np.arange(150)).all() and uncapped.pairs.shape[0] == 10
    assert uncapped.candidates_compared >= 150


def test_seeds_are_the_global_best_pairs_of_c(planted: tuple) -> None:
    query, reference, _ = planted
    result = retrieve(query, reference, Config().replace(hamming_radius=2, seeds=7))
    assert result.pairs.shape[0] > 7
    np.testing.assert_array_equal(result.seeds, result.pairs[:7])
    np.testing.assert_array_equal(result.seed_distances, result.distances[:7])
    assert np.all(np.diff(result.distances) >= 0)
    assert result.seed_distances.max() <= result.distances[7:].min()
    # Each query keeps at most per_query pairs, and its kept pairs are its nearest candidates.
    assert np.bincount(result.pairs[:, 0]).max() <= 10


def test_exhaustive_probing_equals_brute_force() -> None:
    query, reference, _ = planted_maps(n_query=60, n_reference=250, dim=96, noise=0.3, seed=2)
    # 6-bit codes probed at radius 6 reach every bucket; a cap of R drops none: all are candidates.
    config = Config().replace(pca_dim=16, code_bits=6, hamming_radius=6, bucket_cap=250, per_query=5, seeds=12)
    hashed = retrieve(query, reference, config)
    exact = retrieve(query, reference, config, brute_force=True)
    assert hashed.candidates_compared == exact.candidates_compared == 60 * 250
    np.testing.assert_array_equal(hashed.pairs, exact.pairs)
    np.testing.assert_array_equal(hashed.distances, exact.distances)
    np.testing.assert_array_equal(hashed.seeds, exact.seeds)


def test_brute_force_is_the_exact_k_nearest_by_hand() -> None:
    rng = np.random.default_rng(9)
    ref = rng.standard_normal((40, 12)).astype(np.float32)
    qry = rng.standard_normal((7, 12)).astype(np.float32)
    result = retrieve_descriptors(qry, ref, Config().replace(per_query=3, seeds=4), brute_force=True)
    full = np.sqrt(((qry[:, None, :].astype(np.float64) - ref[None, :, :]) ** 2).sum(axis=2))
    expected = [(q, int(r)) for q in range(7) for r in np.argsort(full[q])[:3]]
    assert sorted(map(tuple, result.pairs.tolist())) == sorted(expected)
    np.testing.assert_allclose(result.distances, full[result.pairs[:, 0], result.pairs[:, 1]], rtol=1e-6)
    best4 = np.sort([full[q, r] for q, r in expected])[:4]
    np.testing.assert_allclose(result.seed_distances, best4, rtol=1e-6)
    assert result.buckets_probed == 0 and result.candidates_compared == 7 * 40
    assert result.queries == result.queries_with_candidates == 7


def test_empty_correspondences_are_well_formed(planted: tuple) -> None:
    query, reference, _ = planted
    result = retrieve(query, reference, Config().replace(bucket_cap=0))  # every non-empty bucket is over the cap
    assert result.pairs.shape == (0, 2) and result.pairs.dtype == np.int64
    assert result.distances.shape == (0,) and result.seeds.shape == (0, 2) and result.seed_distances.shape == (0,)
    assert result.queries == 200 and result.queries_with_candidates == 0 and result.candidates_compared == 0
    assert result.buckets_dropped > 0
    payload = result.to_dict()
    assert payload["seeds"] == [] and payload["correspondences"] == 0


def test_result_is_deterministic_read_only_and_serialisable(planted: tuple) -> None:
    query, reference, _ = planted
    a = retrieve(query, reference, Config())
    b = retrieve(query, reference, Config())
    np.testing.assert_array_equal(a.pairs, b.pairs)
    np.testing.assert_array_equal(a.distances, b.distances)
    assert isinstance(a, RetrievalResult) and not a.pairs.flags.writeable
    payload = a.to_dict()
    assert set(payload) == {"queries", "queries_with_candidates", "correspondences", "seeds", "buckets_probed",
                            "candidates_compared", "buckets_dropped", "front_end"}
    full = a.to_dict(include_pairs=True, include_timing=True)
    assert set(full) - set(payload) == {"pairs", "distances", "seconds_fit", "seconds_search"}
    assert full["pairs"] == a.pairs.tolist() and full["distances"] == a.distances.tolist()
    assert payload["seeds"][0] == [int(a.seeds[0, 0]), int(a.seeds[0, 1]), float(a.seed_distances[0])]
    assert payload["correspondences"] == a.pairs.shape[0] == a.correspondences


def test_mismatched_descriptor_dimensions_name_the_maps(planted: tuple) -> None:
    query, reference, _ = planted
    other = query.replace(name="winter", descriptors=query.descriptors[:, :100])
    with pytest.raises(RetrievalError, match=r"'winter' has 100-d.*'reference' has 192-d"):
        retrieve(other, reference, Config())
    with pytest.raises(RetrievalError, match="100-d"):
        retrieve(other, reference, Config(), brute_force=True)


def test_empty_map_is_an_error() -> None:
    ref = np.zeros((200, 150), dtype=np.float32)
    with pytest.raises(RetrievalError, match="query map 'q' is empty"):
        retrieve_descriptors(np.zeros((0, 150)), ref, Config(), query_name="q")
    with pytest.raises(RetrievalError, match="reference map 'r' is empty"):
        retrieve_descriptors(ref, np.zeros((0, 150)), Config(), reference_name="r", brute_force=True)


def test_too_few_reference_images_or_dimensions_for_the_pca(planted: tuple) -> None:
    query, reference, _ = planted
    small = reference.slice(0, 100, name="short")
    with pytest.raises(RetrievalError, match=r"'short' has 100 images, fewer than pca_dim=128"):
        retrieve(query, small, Config())
    assert retrieve(query, small, Config(), brute_force=True).pairs.shape == (2000, 2)  # no PCA needed
    with pytest.raises(RetrievalError, match=r"192-d descriptors, fewer than pca_dim=256"):
        retrieve(query, reference, Config().replace(pca_dim=256))
    with pytest.raises(RetrievalError, match=r"code_bits=40 exceeds pca_dim=32"):
        retrieve(query, reference, Config().replace(pca_dim=32, code_bits=40))
    assert issubclass(RetrievalError, InputError)  # the CLI exits 2


def test_ground_truth_precision_by_hand() -> None:
    qgt = np.array([[0.0, 0.0, 0.0], [50.0, 0.0, 0.0]])
    rgt = np.array([[3.0, 4.0, 0.0], [20.0, 0.0, 0.0]])
    # distances: (0,0) 5 m, (0,1) 20 m, (1,1) 30 m -> one of three within 10 m
    assert ground_truth_precision(qgt, rgt, [[0, 0], [0, 1], [1, 1]], 10.0) == pytest.approx(1 / 3)
    assert ground_truth_precision(qgt, rgt, [[0, 0]], 4.0) == 0.0
    assert ground_truth_precision(qgt, rgt, np.zeros((0, 2)), 10.0) == 0.0
    assert ground_truth_precision(None, rgt, [[0, 0]], 10.0) is None


def test_public_names_are_stable() -> None:
    import dataclasses

    import deformap.retrieval as retrieval

    assert sorted(retrieval.__all__) == ["ReferenceIndex", "RetrievalResult", "brute_force_search", "build_index",
                                         "front_end_names", "get_front_end", "ground_truth_precision", "retrieve",
                                         "retrieve_descriptors"]
    assert [f.name for f in dataclasses.fields(RetrievalResult)] == [
        "pairs", "distances", "seeds", "seed_distances", "queries", "queries_with_candidates", "buckets_probed",
        "candidates_compared", "buckets_dropped", "front_end", "seconds_fit", "seconds_search", "l2_distances",
        "l2_grid"]


def test_brute_force_in_reference_blocks_equals_one_block(monkeypatch: pytest.MonkeyPatch) -> None:
    from deformap.retrieval import distances

    rng = np.random.default_rng(4)
    ref = rng.standard_normal((101, 24)).astype(np.float32)
    qry = rng.standard_normal((37, 24)).astype(np.float32)
    config = Config().replace(per_query=4, seeds=6)
    whole = retrieve_descriptors(qry, ref, config, brute_force=True)
    monkeypatch.setattr(distances, "_REFERENCE_BLOCK", 9)  # 12 blocks, the last of 2 columns
    monkeypatch.setattr(distances, "_CHUNK_BYTES", 4 * 9 * 5)  # 5 query rows per block
    blocked = retrieve_descriptors(qry, ref, config, brute_force=True)
    np.testing.assert_array_equal(whole.pairs, blocked.pairs)
    np.testing.assert_array_equal(whole.distances, blocked.distances)
    full = np.sqrt(((qry[:, None, :].astype(np.float64) - ref[None, :, :]) ** 2).sum(axis=2))
    expected = sorted((q, int(r)) for q in range(37) for r in np.argsort(full[q])[:4])
    assert sorted(map(tuple, blocked.pairs.tolist())) == expected


@pytest.mark.parametrize("k, per_query", [(20, 10), (7, 10), (1, 1), (5, 5)])
def test_selection_per_row_equals_the_general_selection(k: int, per_query: int) -> None:
    from deformap.retrieval.select import nearest_per_query, nearest_per_row

    rng = np.random.default_rng(k)
    reference = rng.integers(0, 50, (300, k)).astype(np.int64)
    distance = np.round(rng.random((300, k)) * 30) / 7  # coarse values: many ties across and within rows
    query = np.repeat(np.arange(300, dtype=np.int64), k)
    keep = nearest_per_query(query, reference.reshape(-1), distance.reshape(-1), per_query)
    q, r, d = nearest_per_row(reference, distance, per_query)
    np.testing.assert_array_equal(q, query[keep])
    np.testing.assert_array_equal(r, reference.reshape(-1)[keep])
    np.testing.assert_array_equal(d, distance.reshape(-1)[keep])


def test_a_non_finite_query_is_named_even_when_the_sum_overflows() -> None:
    from deformap.errors import RetrievalError
    from deformap.retrieval.common import as_descriptors

    big = np.full((4, 8), 3e38, dtype=np.float32)  # finite, but the float32 sum overflows
    np.testing.assert_array_equal(as_descriptors(big, "q", "query"), big)
    big[2, 5] = np.nan
    with pytest.raises(RetrievalError, match="non-finite descriptor at image 2"):
        as_descriptors(big, "q", "query")
