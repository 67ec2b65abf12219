"""ExactIndex (float16 scan + exact re-rank) answers what an exhaustive exact search answers."""

from __future__ import annotations

import faiss
import numpy as np
import pytest

from skylane.memory_store import exact
from skylane.memory_store.exact import ExactIndex, distances


def brute(x: np.ndarray, q: np.ndarray, k: int) -> list[int]:
    """Every record's distance, nearest first, ties by insertion order: the definition of the answer."""
    d = distances(x, q)
    return np.lexsort((np.arange(len(x)), d))[:k].tolist()


def flat(x: np.ndarray, q: np.ndarray, k: int) -> list[int]:
    """FAISS IndexFlatL2's top-k, in the store's order (distance, then insertion)."""
    idx = faiss.IndexFlatL2(x.shape[1])
    idx.add(x)
    dist, ids = idx.search(q, k)
    return [int(i) for _, i in sorted(zip(dist[0].tolist(), ids[0].tolist(), strict=True))]


def index_of(x: np.ndarray, chunk: int = 5000) -> ExactIndex:
    idx = ExactIndex(x.shape[1])
    for i in range(0, len(x), chunk):  # grown insert by insert, as a pool is
        idx.add(x[i : i + chunk])
    return idx


@pytest.mark.parametrize("k", [1, 5, 20])
def test_random_pool_matches_flat_l2_and_brute_force(k: int) -> None:
    rng = np.random.default_rng(1)
    x = rng.uniform(-1, 1, size=(20_000, 22)).astype(np.float32)
    idx = index_of(x)
    for q in rng.uniform(-1, 1, size=(200, 1, 22)).astype(np.float32):
        seqs, dist = idx.search(q, k)
        assert seqs.tolist() == brute(x, q, k) == flat(x, q, k)
        np.testing.assert_array_equal(dist, distances(x[seqs], q))


def test_duplicates_and_ties_go_by_insertion_order_like_flat_l2() -> None:
    rng = np.random.default_rng(2)
    base = rng.uniform(-1, 1, size=(40, 22)).astype(np.float32)
    noise = rng.uniform(-1, 1, size=(3000, 22)).astype(np.float32)
    x = np.concatenate([noise[:1500], np.repeat(base, 30, axis=0), noise[1500:]])[rng.permutation(4200)]
    idx = index_of(x, chunk=700)
    # queries exactly on duplicated records (30 tie at distance 0, k cuts through them), and near them
    queries = np.concatenate([base, base + rng.normal(0, 1e-3, size=base.shape).astype(np.float32)])
    for q in queries[:, None, :]:
        for k in (5, 30, 45):
            seqs, _ = idx.search(q, k)
            assert seqs.tolist() == brute(x, q, k) == flat(x, q, k)


def test_many_records_inside_the_error_band_widen_the_scan() -> None:
    """500 records at one distance from the query: the first scan (k + 16 candidates) cannot cover the
    bound, so it widens until it does; the answer is the five oldest of them."""
    rng = np.random.default_rng(3)
    far = rng.uniform(5, 6, size=(5000, 8)).astype(np.float32)
    ring = np.zeros((500, 8), dtype=np.float32)
    ring[:, 0] = 1.0
    x = np.concatenate([far[:2000], ring, far[2000:]])
    q = np.zeros((1, 8), dtype=np.float32)
    seqs, dist = index_of(x, chunk=999).search(q, 5)
    assert seqs.tolist() == list(range(2000, 2005)) == brute(x, q, 5)
    assert dist.tolist() == [1.0] * 5


def test_values_beyond_float16_still_answered_exactly() -> None:
    rng = np.random.default_rng(4)
    x = rng.uniform(-1, 1, size=(3000, 6)).astype(np.float32)
    x[17] = 1e6  # its float16 code is inf: no error bound, so every record is re-ranked
    idx = index_of(x)
    assert idx.err == np.inf
    for q in rng.uniform(-1, 1, size=(20, 1, 6)).astype(np.float32):
        assert idx.search(q, 5)[0].tolist() == brute(x, q, 5)
    assert idx.search(np.full((1, 6), 1e6, dtype=np.float32), 1)[0].tolist() == [17]


def test_small_pools_and_k_beyond_the_pool() -> None:
    rng = np.random.default_rng(5)
    for n in (1, 7, exact.SMALL_POOL, exact.SMALL_POOL + 1, 150):
        x = rng.integers(-2, 3, size=(n, 4)).astype(np.float32)  # few distinct values: many ties
        idx = index_of(x, chunk=13)
        for q in rng.integers(-2, 3, size=(30, 1, 4)).astype(np.float32):
            for k in (1, 5, 100):
                seqs, _ = idx.search(q, k)
                assert seqs.tolist() == brute(x, q, k) == flat(x, q, min(k, n))


def test_scan_distances_are_the_decoded_codes_distances() -> None:
    """The bound assumes FAISS's float16 scan measures q against the decoded code in float32 (the query
    itself not quantized): its distances must agree with that to far better than the bound's slack."""
    rng = np.random.default_rng(6)
    x = rng.uniform(-1, 1, size=(2000, 22)).astype(np.float32)
    idx = index_of(x)
    q = rng.uniform(-1, 1, size=(1, 22)).astype(np.float32)
    d2, ids = idx._sq.search(idx._padded(q), 50)
    decoded = idx._sq.sa_decode(idx._sq.sa_encode(idx._padded(x[ids[0]])))[:, :22]
    np.testing.assert_allclose(np.sqrt(d2[0]), distances(decoded, q), rtol=1e-5)
    assert 0 < idx.err <= np.sqrt(22) * 2**-11  # float16 rounding of values in [-1, 1]


def test_distance_of_a_row_does_not_depend_on_the_other_rows() -> None:
    rng = np.random.default_rng(7)
    x = rng.uniform(-1, 1, size=(1000, 22)).astype(np.float32)
    q = rng.uniform(-1, 1, size=(1, 22)).astype(np.float32)
    full = distances(x, q)
    for sub in (np.arange(1), np.arange(5), rng.choice(1000, 37, replace=False), rng.choice(1000, 300)):
        np.testing.assert_array_equal(distances(x[sub], q), full[sub])
