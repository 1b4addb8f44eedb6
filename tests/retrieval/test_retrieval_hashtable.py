"""The multi-probe hash table with a bucket cap."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from deformap.retrieval.codes import popcount
from deformap.retrieval.hashtable import HashTable, probe_count, probe_masks


def test_twenty_bits_radius_one_probes_21_buckets() -> None:
    masks = probe_masks(20, 1)
    assert masks.size == 21 == probe_count(20, 1)
    assert np.unique(masks).size == 21
    assert masks[0] == 0 and set(popcount(masks[1:]).tolist()) == {1}
    assert probe_masks(20, 2).size == probe_count(20, 2) == 1 + 20 + 190
    assert probe_count(3, 5) == 8 and probe_masks(3, 5).size == 8


def test_probe_by_hand() -> None:
    # 3-bit codes: bucket 3 holds refs 0, 1, 4; bucket 5 holds ref 2; bucket 7 holds ref 3.
    table = HashTable.build([3, 3, 5, 7, 3], bits=3)
    np.testing.assert_array_equal(table.keys, [3, 5, 7])
    np.testing.assert_array_equal(table.sizes, [3, 1, 1])
    # Query 3 at radius 1 probes 3, 2, 1, 7: finds buckets 3 and 7.
    c = table.probe([3], radius=1, cap=100)
    assert c.buckets_probed == 4 and c.buckets_dropped == 0
    assert sorted(c.reference.tolist()) == [0, 1, 3, 4]
    assert set(c.query.tolist()) == {0}
    # Query 4 (0b100) probes 4, 5, 6, 0: finds bucket 5 only.
    c = table.probe([4], radius=1, cap=100)
    assert c.reference.tolist() == [2]


def test_cap_drops_oversized_buckets() -> None:
    table = HashTable.build([3, 3, 5, 7, 3], bits=3)
    c = table.probe([3, 3], radius=1, cap=2)  # bucket 3 (3 images) is over the cap
    assert c.buckets_dropped == 2  # counted per lookup: two queries hit it
    assert c.reference.tolist() == [3, 3] and c.query.tolist() == [0, 1]
    assert table.oversized(2) == 1 and table.oversized(3) == 0
    c = table.probe([3], radius=1, cap=3)  # a bucket of exactly cap items is kept
    assert c.buckets_dropped == 0 and c.reference.size == 4


@settings(max_examples=60, deadline=None)
@given(
    bits=st.integers(1, 10),
    radius=st.integers(0, 3),
    cap=st.integers(0, 6),
    ref_seed=st.integers(0, 2**31 - 1),
    n_ref=st.integers(0, 40),
    n_query=st.integers(0, 8),
)
def test_probe_equals_exhaustive_hamming_search(bits: int, radius: int, cap: int, ref_seed: int, n_ref: int,
                                                n_query: int) -> None:
    rng = np.random.default_rng(ref_seed)
    ref = rng.integers(0, 2**bits, n_ref)
    qry = rng.integers(0, 2**bits, n_query)
    table = HashTable.build(ref, bits)
    c = table.probe(qry, radius, cap)
    counts = {int(k): int(v) for k, v in zip(*np.unique(ref, return_counts=True))}
    expected = {(i, j) for i in range(n_query) for j in range(n_ref)
                if popcount(qry[i] ^ ref[j]) <= radius and counts[int(ref[j])] <= cap}
    got = list(zip(c.query.tolist(), c.reference.tolist()))
    assert len(got) == len(set(got))
    assert set(got) == expected
    assert c.buckets_probed == n_query * probe_count(bits, radius)
    assert np.all(np.diff(c.query) >= 0)  # grouped by query
