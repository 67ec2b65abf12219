"""ExactIndex (8-bit integer scan + exact re-rank) answers what an exhaustive exact search answers."""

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


def test_an_extreme_record_in_the_grid_still_answered_exactly() -> None:
    rng = np.random.default_rng(4)
    x = rng.uniform(-1, 1, size=(3000, 6)).astype(np.float32)
    x[17] = 1e6  # in the pool when the grid is built: the grid spans it, so its step is coarse
    idx = index_of(x)
    assert idx.err > 1e3 and idx.outliers == 0
    for q in rng.uniform(-1, 1, size=(20, 1, 6)).astype(np.float32):
        assert idx.search(q, 5)[0].tolist() == brute(x, q, 5)
    assert idx.search(np.full((1, 6), 1e6, dtype=np.float32), 1)[0].tolist() == [17]


def test_a_later_record_beyond_the_grid_is_an_outlier_reranked_every_time() -> None:
    rng = np.random.default_rng(8)
    x = rng.uniform(-1, 1, size=(6000, 22)).astype(np.float32)
    x[4000] = 50.0
    x[4500, 3] = -1e5
    idx = index_of(x, chunk=1000)
    assert idx.outliers == 2 and idx.err <= np.sqrt(22) * idx._s / 2
    for q in rng.uniform(-1, 1, size=(30, 1, 22)).astype(np.float32):
        seqs, dist = idx.search(q, 5)
        assert seqs.tolist() == brute(x, q, 5) == flat(x, q, 5)
        np.testing.assert_array_equal(dist, distances(x[seqs], q))
        assert idx.last_candidates < 100  # the outliers did not coarsen the grid for everyone else
    for q in x[[4000, 4500]][:, None, :]:  # (IndexFlatL2's float32 sums cannot rank distances of ~1e5 apart)
        assert idx.search(q, 5)[0].tolist() == brute(x, q, 5)
    assert idx.search(x[4500][None], 1)[0].tolist() == [4500]


def test_drifting_records_rebuild_the_grid() -> None:
    """Records beyond the grid pile up as outliers until the grid is rebuilt over the whole pool."""
    rng = np.random.default_rng(9)
    parts = [rng.uniform(-1, 1, size=(2000, 10)), rng.uniform(3, 6, size=(exact.MAX_OUTLIERS + 50, 10))]
    x = np.concatenate(parts).astype(np.float32)
    idx = ExactIndex(10)
    idx.add(x[:2000])
    idx.add(x[2000:2100])
    assert idx.outliers == 100
    for q in rng.uniform(-1, 6, size=(20, 1, 10)).astype(np.float32):
        assert idx.search(q, 7)[0].tolist() == brute(x[:2100], q, 7)
    idx.add(x[2100:])
    assert idx.outliers == 0 and idx._lo.min() < -1 and idx._lo.min() + 255 * idx._s > 6
    for q in rng.uniform(-1, 6, size=(20, 1, 10)).astype(np.float32):
        assert idx.search(q, 7)[0].tolist() == brute(x, q, 7) == flat(x, q, 7)


def test_queries_far_outside_the_grid() -> None:
    """A query's codes are clipped (int32 sums cannot overflow); its larger error widens the candidates."""
    rng = np.random.default_rng(10)
    x = rng.uniform(-1, 1, size=(5000, 22)).astype(np.float32)
    idx = index_of(x)
    for scale in (3.0, 1e3, 1e7, 3e38):
        for q in (scale * rng.uniform(-1, 1, size=(5, 1, 22))).astype(np.float32):
            assert idx.search(q, 5)[0].tolist() == brute(x, q, 5)


def test_a_dimension_beyond_int32_sums_is_reranked_whole() -> None:
    rng = np.random.default_rng(11)
    x = rng.uniform(-1, 1, size=(100, 33_100)).astype(np.float32)
    idx = index_of(x)
    assert not idx._grid_ok
    for q in rng.uniform(-1, 1, size=(3, 1, 33_100)).astype(np.float32):
        assert idx.search(q, 5)[0].tolist() == brute(x, q, 5)


def test_small_pools_and_k_beyond_the_pool() -> None:
    rng = np.random.default_rng(5)
    for n in (1, 7, exact.SMALL_POOL, exact.SMALL_POOL + 1, 150):
        x = rng.integers(-2, 3, size=(n, 4)).astype(np.float32)  # few distinct values: many ties
        idx = index_of(x, chunk=13)
        for q in rng.integers(-2, 3, size=(30, 1, 4)).astype(np.float32):
            for k in (1, 5, 100):
                seqs, _ = idx.search(q, k)
                assert seqs.tolist() == brute(x, q, k) == flat(x, q, min(k, n))


def test_codes_decode_within_the_measured_error_and_sums_are_exact() -> None:
    """The bound's two premises: every in-grid record decodes within ``err`` of its vector, and the scan's
    integer sums are exactly the squared distance between the decoded query and record over s²."""
    rng = np.random.default_rng(6)
    x = rng.uniform(-1, 1, size=(2000, 22)).astype(np.float32)
    idx = index_of(x)
    codes = idx._codes.transpose(0, 2, 1).reshape(-1, 22)[:2000].astype(np.int64)  # back to one row per record
    decoded = idx._lo + idx._s * codes
    np.testing.assert_array_less(np.linalg.norm(decoded - x, axis=1), idx.err)
    assert 0 < idx.err <= np.sqrt(22) * idx._s / 2 * (1 + 1e-6)
    q = rng.uniform(-1, 1, size=22).astype(np.float32)
    qc = np.empty(22, dtype=np.int32)
    exact._query_codes(q, idx._lo, idx._s, idx._clip, qc)
    ids, sums, best = np.empty(2000, np.int64), np.empty(2000, np.int32), np.empty(2000, np.int32)
    m = exact._scan(idx._codes, idx._inside, 2000, qc, 2000, 0.0, ids, sums, best)  # k = n: every record is kept
    assert m == 2000 and ids[:m].tolist() == list(range(2000))
    assert sums[:m].tolist() == ((codes - qc.astype(np.int64)) ** 2).sum(axis=1).tolist()


def test_distance_of_a_row_does_not_depend_on_the_other_rows() -> None:
    rng = np.random.default_rng(7)
    x = rng.uniform(-1, 1, size=(1000, 22)).astype(np.float32)
    q = rng.uniform(-1, 1, size=(1, 22)).astype(np.float32)
    full = distances(x, q)
    for sub in (np.arange(1), np.arange(5), rng.choice(1000, 37, replace=False), rng.choice(1000, 300)):
        np.testing.assert_array_equal(distances(x[sub], q), full[sub])
