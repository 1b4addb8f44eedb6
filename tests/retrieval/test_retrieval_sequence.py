"""The sequence-aware front-end: window scores along both diagonals, contrast normalisation,
blocks equal to the whole matrix."""

from __future__ import annotations

import numpy as np
import pytest

from deformap.config import Config
from deformap.retrieval import build_index
from deformap.retrieval import sequence as sequence_module
from deformap.retrieval.common import assemble
from deformap.retrieval.sequence import rank_matrix, sequence_scores
from deformap.testing.retrieval_data import planted_maps


def _hand_made(seed: int = 4) -> tuple[np.ndarray, dict[int, int], list[tuple[int, int]]]:
    """80 x 80 distances around 1.0; a forward run of true pairs (q, q + 3) for q in 5..35 and a
    backward one (q, 120 - q) for q in 45..75, at 0.5; 15 isolated aliases at 0.2 (closer than any
    true pair) on query images of both runs and elsewhere."""
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.9, 1.1, size=(80, 80))
    truth = {q: q + 3 for q in range(5, 36)} | {q: 120 - q for q in range(45, 76)}
    for q, r in truth.items():
        d[q, r] = 0.5 + 0.02 * rng.standard_normal()
    aliases = []
    for q in rng.choice(80, size=15, replace=False):
        r = int(rng.integers(0, 80))
        while abs(r - truth.get(int(q), -100)) < 3:
            r = int(rng.integers(0, 80))
        d[q, r] = 0.2
        aliases.append((int(q), r))
    return d, truth, aliases


@pytest.mark.parametrize("normalise", [True, False])
@pytest.mark.parametrize("window", [3, 5, 20])
def test_the_diagonal_of_true_pairs_ranks_before_the_aliases(normalise: bool, window: int) -> None:
    d, truth, aliases = _hand_made()
    config = Config().replace(retrieval="sequence", sequence_window=window, sequence_normalise=normalise, per_query=3)
    qi, ri, score = rank_matrix(d, config)
    result = assemble(qi, ri, score, 80, config)
    # Exact L2 would rank every alias first (0.2 < 0.5); the window ranks the true runs first.
    assert [(int(q), int(r)) for q, r in result.seeds] and all(truth.get(int(q)) == int(r) for q, r in result.seeds)
    best = {}
    for q, r in result.pairs.tolist():  # C is sorted by score: a query's first pair is its best
        best.setdefault(q, r)
    assert all(best[q] == r for q, r in truth.items())
    first_alias = min(np.flatnonzero([(q, r) in set(aliases) for q, r in result.pairs.tolist()]), default=len(result.pairs))
    assert first_alias >= len(truth)  # every true pair comes before the first alias


def test_window_means_by_hand() -> None:
    values = np.arange(12, dtype=np.float32).reshape(3, 4)  # values[q, r] = 4 q + r
    scores = sequence_scores(values, 0, 3, 1, neutral=-3.0)  # window 1: three offsets, -3 outside
    # (1, 1): forward (0,0), (1,1), (2,2) = (0 + 5 + 10) / 3 = 5; backward (0,2), (1,1), (2,0) = 5.
    assert scores[1, 1] == pytest.approx(5.0)
    # (0, 3): forward (-1,2) out, (0,3) = 3, (1,4) out: (-3 + 3 - 3) / 3 = -1; backward (-1,4) out,
    # (0,3) = 3, (1,2) = 6: (-3 + 3 + 6) / 3 = 2 -> the better (lower) is -1.
    assert scores[0, 3] == pytest.approx(-1.0)
    # (2, 0): forward (1,-1) out, (2,0) = 8, (3,1) out: 2/3; backward (1,1) = 5, (2,0) = 8, (3,-1) out:
    # 10/3 -> 2/3.
    assert scores[2, 0] == pytest.approx(2.0 / 3.0)
    # A block of rows with its context rows above and below gives the same scores.
    np.testing.assert_allclose(sequence_scores(values, 1, 1, 1, neutral=-3.0)[0], scores[1])
    np.testing.assert_allclose(sequence_scores(values[1:], 2, 1, 1, neutral=-3.0)[0], scores[2])


@pytest.mark.parametrize("band_bytes", [1, 8 * 37 * 5, 1 << 30])  # one row, 5 rows, all rows per band
def test_bands_of_rows_give_the_same_scores_bit_for_bit(band_bytes: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """The window sums are formed band by band (for the cache); every element gets the same float32
    additions in the same order, so the scores equal the one-band result exactly."""
    values = np.random.default_rng(5).standard_normal((23, 37)).astype(np.float32)
    monkeypatch.setattr(sequence_module, "_SCORE_BAND_BYTES", 1 << 30)
    whole = sequence_scores(values[:22], 2, 17, 3, neutral=0.25)
    monkeypatch.setattr(sequence_module, "_SCORE_BAND_BYTES", band_bytes)
    banded = sequence_scores(values[:22], 2, 17, 3, neutral=0.25)
    assert banded.dtype == np.float32 and banded.shape == (17, 37)
    assert np.array_equal(banded, whole)


@pytest.mark.parametrize("normalise", [True, False])
def test_blocks_of_query_rows_give_the_whole_matrix_result(normalise: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    query, reference, _ = planted_maps(n_query=90, n_reference=200, dim=64, noise=0.3, seed=2)
    config = Config().replace(retrieval="sequence", sequence_window=4, sequence_normalise=normalise)
    whole = build_index(reference.descriptors, config).search(query.descriptors)
    monkeypatch.setattr(sequence_module, "_BLOCK_VALUES", 200 * 20)  # 12 rows per block, 8 blocks
    blocked = build_index(reference.descriptors, config).search(query.descriptors)
    np.testing.assert_allclose(blocked.distances, whole.distances, rtol=1e-5, atol=1e-5)
    assert {tuple(p) for p in blocked.pairs.tolist()} == {tuple(p) for p in whole.pairs.tolist()}


def _planted_search():
    """50 query and 120 reference images (48-d, planted matches), the ``sequence`` search of one
    against the other (window 3) and their exact float64 L2 matrix."""
    query, reference, _ = planted_maps(n_query=50, n_reference=120, dim=48, noise=0.2, seed=8)
    config = Config().replace(retrieval="sequence", sequence_window=3)
    result = build_index(reference.descriptors, config).search(query.descriptors)
    q = query.descriptors.astype(np.float64)
    r = reference.descriptors.astype(np.float64)
    return query, reference, config, result, np.sqrt(((q[:, None, :] - r[None, :, :]) ** 2).sum(axis=2))


def test_search_scores_the_descriptor_distance_matrix() -> None:
    query, reference, config, result, matrix = _planted_search()
    expected = assemble(*rank_matrix(matrix, config), 50, config)
    np.testing.assert_allclose(result.distances, expected.distances, rtol=1e-4, atol=1e-4)
    assert result.candidates_compared == 50 * 120 and result.front_end == "sequence"
    # l2_distances: each pair's plain descriptor L2, while distances are the window scores
    np.testing.assert_allclose(result.l2_distances, matrix[result.pairs[:, 0], result.pairs[:, 1]], rtol=1e-6)
    assert not np.allclose(result.l2_distances, result.distances)


def test_the_whole_l2_grid_rides_with_the_result_but_not_in_a_pickle(monkeypatch: pytest.MonkeyPatch) -> None:
    # One block of query rows: the result carries every pair's plain L2 (what robust's guided
    # augmentation reads instead of computing it again); blocks of rows keep no grid; a pickled
    # result (sent to another process) arrives without its megabytes.
    import pickle

    query, reference, config, result, matrix = _planted_search()
    assert result.l2_grid is not None and result.l2_grid.dtype == np.float32
    np.testing.assert_allclose(result.l2_grid, matrix, rtol=1e-5, atol=1e-5)
    again = pickle.loads(pickle.dumps(result))
    assert again.l2_grid is None and np.array_equal(again.pairs, result.pairs)
    monkeypatch.setattr(sequence_module, "_BLOCK_VALUES", 120 * 20)
    assert build_index(reference.descriptors, config).search(query.descriptors).l2_grid is None
