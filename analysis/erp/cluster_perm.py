"""The permutation distribution of the independent-samples cluster test, many permutations at once.

:func:`mne.stats.permutation_cluster_test` and :func:`mne.stats.spatio_temporal_cluster_test`
handle one permutation at a time: a copy of the relabelled epochs, the statistic, then a sparse
graph of the supra-threshold samples and its connected components (:mod:`scipy.sparse.csgraph`).
For the spatio-temporal test of one study (64 channels x 250 samples, 120 epochs) that is
3-5 ms per permutation, most of it the copy and the per-call set-up of the sparse graph.
:func:`permutation_max_sums` computes the same maxima for a block of permutations together:

* the first group's sums for every permutation of the block in one matrix product (the
  epochs' totals and sums of squares do not change under relabelling, so the pooled-variance
  t of each permutation follows from the first group's sum alone);
* one graph for the whole block (the supra-threshold samples of every permutation, linked where
  two neighbours in time or in channel adjacency exceed the threshold with the same sign) and
  one call of :func:`scipy.sparse.csgraph.connected_components`;
* the cluster sums with :func:`numpy.bincount` and each permutation's largest with
  :func:`numpy.maximum.at`.

The permutations are MNE's own (``rng.permutation`` of all epochs, ``n_permutations - 1`` of
them, from the same generator), the maximum is MNE's (the largest signed cluster sum of a
permutation, 0 without clusters) and the p-values are MNE's (``_pval_from_histogram``: the
observed maximum counted as the first element of H0), so :func:`analysis.erp.clusters.
cluster_test` gives MNE's p-values; ``tests/test_erp_stats.py`` and ``bench/bench_cluster.py``
compare them with MNE's routine run on the same data.
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse
from scipy.sparse.csgraph import connected_components

#: Samples (permutations x features) handled in one block: a few MB per array.
BLOCK_ELEMENTS = 1_000_000


#: Chunks of permutations per parallel job (the progress bar's steps).
PROGRESS_CHUNKS = 8


def ttest_ind_pooled(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Independent-samples t (pooled variance) along the first axis, for the permutation loop.

    The same statistic as ``mne.stats.ttest_ind_no_p(a, b, equal_var=True, sigma=0)``
    (to rounding), computed from sums and one pass of squares (:func:`numpy.einsum`)
    instead of :func:`numpy.var`. Data should be centred per feature (shift invariance of
    t; :func:`cluster_test` does it) so that the sums lose no precision.
    """
    n1, n2 = a.shape[0], b.shape[0]
    s1 = a.sum(axis=0)
    s2 = b.sum(axis=0)
    ss = np.einsum("i...,i...->...", a, a) + np.einsum("i...,i...->...", b, b)
    within = np.maximum(ss - s1 * s1 / n1 - s2 * s2 / n2, 0.0)
    var = within / (n1 + n2 - 2.0) * (1.0 / n1 + 1.0 / n2)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.divide(s1 / n1 - s2 / n2, np.sqrt(var))


def permutation_orders(rng, n_epochs: int, n_permutations: int) -> np.ndarray:
    """MNE's relabellings: ``n_permutations - 1`` orders of all epochs, shape (n - 1, n_epochs).

    ``rng`` is what MNE receives as ``rng`` (an int, None, a Generator or a RandomState);
    it is turned into a generator as MNE does (``numpy.random.default_rng`` unless it is a
    RandomState) and used in the same order, so the orders are MNE's.
    """
    if not isinstance(rng, np.random.RandomState):
        rng = np.random.default_rng(rng)
    orders = np.empty((max(int(n_permutations) - 1, 0), n_epochs), dtype=np.intp)
    for row in orders:  # as many ints as MNE's list of orders holds, and no second copy
        row[:] = rng.permutation(n_epochs)
    return orders


def feature_edges(
    n_times: int, adjacency: scipy.sparse.spmatrix | None, n_space: int
) -> tuple[np.ndarray, np.ndarray]:
    """Edges ``(u, v)``, ``u < v``, between features ``time * n_space + space`` (MNE's order).

    Neighbours are the same channel at the next sample (MNE's ``max_step=1``) and, at the same
    sample, the channel pairs of ``adjacency`` (symmetrised, diagonal dropped, as MNE does);
    ``adjacency=None`` with ``n_space=1`` is a time series (MNE's lattice in one dimension).
    """
    us, vs = [], []
    base = np.arange(n_times, dtype=np.intp)[:, None] * n_space
    if adjacency is not None:
        sym = scipy.sparse.coo_array(adjacency + adjacency.T)
        keep = sym.row < sym.col
        ci = np.asarray(sym.row[keep], dtype=np.intp)
        cj = np.asarray(sym.col[keep], dtype=np.intp)
        us.append((base + ci[None, :]).ravel())
        vs.append((base + cj[None, :]).ravel())
    space = np.arange(n_space, dtype=np.intp)[None, :]
    us.append((base[:-1] + space).ravel())
    vs.append((base[1:] + space).ravel())
    return np.concatenate(us), np.concatenate(vs)


def forward_neighbours(
    edges: tuple[np.ndarray, np.ndarray], n_features: int
) -> tuple[np.ndarray, np.ndarray]:
    """``(indptr, indices)``: for each feature ``u``, its neighbours ``v > u`` (CSR arrays)."""
    u, v = edges
    graph = scipy.sparse.csr_array(
        (np.ones(u.size, dtype=np.int8), (u, v)), shape=(n_features, n_features)
    )
    graph.sort_indices()
    return graph.indptr.astype(np.intp), graph.indices.astype(np.intp)


def block_max_sums(
    code: np.ndarray, active: np.ndarray, values: np.ndarray, neighbours: tuple[np.ndarray, ...]
) -> np.ndarray:
    """Per row of ``code`` (permutations x features), MNE's maximum cluster sum.

    ``code`` is +1 / -1 where a feature is above / below the threshold (0 elsewhere),
    ``active`` is ``numpy.flatnonzero(code)`` and ``values`` the statistic there. A cluster is
    a set of linked features of one sign (``neighbours``: :func:`forward_neighbours`); the
    result is the largest signed cluster sum of each row, 0 where a row has no cluster (as
    MNE's ``_do_permutations``).
    """
    n_rows, n_feat = code.shape
    flat = code.ravel()
    out = np.zeros(n_rows)
    if active.size == 0:
        return out
    indptr, indices = neighbours
    feature = active % n_feat
    count = indptr[feature + 1] - indptr[feature]
    first = np.cumsum(count) - count
    source = np.repeat(np.arange(active.size), count)
    slot = np.repeat(indptr[feature] - first, count) + np.arange(int(count.sum()))
    target = indices[slot] + np.repeat(active - feature, count)
    same = flat[target] == flat[active[source]]
    compact = np.empty(flat.size, dtype=np.intp)  # only its active entries are read
    compact[active] = np.arange(active.size)
    graph = scipy.sparse.coo_array(
        (np.ones(int(same.sum()), dtype=np.int8), (source[same], compact[target[same]])),
        shape=(active.size, active.size),
    )
    n_labels, labels = connected_components(graph, directed=False)
    sums = np.bincount(labels, weights=values, minlength=n_labels)
    label_row = np.empty(n_labels, dtype=np.intp)
    label_row[labels] = active // n_feat
    best = np.full(n_rows, -np.inf)
    np.maximum.at(best, label_row, sums)
    has = np.isfinite(best)
    out[has] = best[has]
    return out


def threshold_bounds(
    total: np.ndarray, squares: np.ndarray, n1: int, n2: int, threshold: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per feature, the first group's sums ``(low, high)`` between which ``|t| <= threshold``.

    With ``s1`` the first group's sum, ``T`` and ``Q`` the sum and the sum of squares over all
    epochs (fixed under relabelling), the mean difference is ``d = a s1 - T / n2`` (``a = 1/n1
    + 1/n2``) and the within-group sum of squares ``W = Q - s1^2 / n1 - (T - s1)^2 / n2``, so
    ``t = d / sqrt(W c)`` with ``c = a / (n1 + n2 - 2)`` (:func:`ttest_ind_pooled`).
    ``t^2 > threshold^2`` is ``d^2 - threshold^2 c W > 0``, a quadratic in ``s1`` with a
    positive leading coefficient: it holds outside its two roots, above the upper one with
    ``t > 0`` and below the lower one with ``t < 0``. A permutation then needs two
    comparisons per feature; t itself is only computed where it is beyond the threshold.
    """
    a = 1.0 / n1 + 1.0 / n2
    c = a / (n1 + n2 - 2.0)
    k = threshold * threshold * c
    b = total / n2
    alpha = a * a + k * a  # (a s1 - b)^2 - k (Q - T^2/n2 + 2 T s1 / n2 - a s1^2)
    beta = -2.0 * a * b - k * 2.0 * total / n2
    gamma = b * b - k * (squares - total * total / n2)
    root = np.sqrt(np.maximum(beta * beta - 4.0 * alpha * gamma, 0.0))
    # the numerically stable pair of roots
    q = -0.5 * (beta + np.where(beta >= 0, root, -root))
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = q / alpha
        r2 = np.where(q != 0, gamma / q, r1)
    return np.minimum(r1, r2), np.maximum(r1, r2)


def permutation_max_sums(
    X_full: np.ndarray,
    n_first: int,
    orders: np.ndarray,
    threshold: float,
    tail: int,
    edges: tuple[np.ndarray, np.ndarray],
) -> np.ndarray:
    """MNE's maximum cluster sum of the pooled-variance t for each relabelling in ``orders``.

    The first group's sums of a block of relabellings come from one matrix product, the
    features beyond the threshold from :func:`threshold_bounds`, the clusters from
    :func:`block_max_sums`.

    Parameters
    ----------
    X_full : ndarray, shape (n_epochs, n_features)
        Both groups' epochs, the first group's ``n_first`` first (centred per feature:
        t is shift-invariant and the sums lose no precision).
    n_first : int
        Epochs of the first group; under a relabelling the first ``n_first`` of an order.
    orders : ndarray of int, shape (n_orders, n_epochs)
        Relabellings (:func:`permutation_orders`).
    threshold : float
        Cluster-forming t (negative for ``tail=-1``).
    tail : {0, 1, -1}
        Two-sided, upper or lower tail (as MNE).
    edges : (ndarray, ndarray)
        :func:`feature_edges`.

    Returns
    -------
    ndarray, shape (n_orders,)
    """
    n_epochs, n_feat = X_full.shape
    n1, n2 = n_first, n_epochs - n_first
    total = X_full.sum(axis=0)
    squares = np.einsum("ij,ij->j", X_full, X_full)
    low, high = threshold_bounds(total, squares, n1, n2, threshold)
    a, c = 1.0 / n1 + 1.0 / n2, (1.0 / n1 + 1.0 / n2) / (n1 + n2 - 2.0)
    neighbours = forward_neighbours(edges, n_feat)
    block = max(1, BLOCK_ELEMENTS // max(n_feat, 1))
    out = np.empty(len(orders))
    for start in range(0, len(orders), block):
        chunk = orders[start : start + block]
        pick = np.zeros((len(chunk), n_epochs))
        pick[np.arange(len(chunk))[:, None], chunk[:, :n1]] = 1.0
        s1 = pick @ X_full
        code = np.zeros(s1.shape, dtype=np.int8)
        if tail >= 0:
            code += s1 > high
        if tail <= 0:
            code -= s1 < low
        active = np.flatnonzero(code)
        s1_active = s1.ravel()[active]
        feature = active % n_feat
        s2 = total[feature] - s1_active
        within = squares[feature] - s1_active * s1_active / n1 - s2 * s2 / n2
        with np.errstate(divide="ignore", invalid="ignore"):
            values = (a * s1_active - total[feature] / n2) / np.sqrt(np.maximum(within, 0) * c)
        out[start : start + len(chunk)] = block_max_sums(code, active, values, neighbours)
    return out


def pvalues_from_h0(cluster_stats: np.ndarray, h0: np.ndarray, tail: int) -> np.ndarray:
    """MNE's cluster p-values: the share of ``h0`` (observed maximum first) as extreme."""
    if tail == -1:
        return np.array([np.mean(h0 <= s) for s in cluster_stats])
    if tail == 1:
        return np.array([np.mean(h0 >= s) for s in cluster_stats])
    return np.array([np.mean(np.abs(h0) >= abs(s)) for s in cluster_stats])


def independent_cluster_test(
    test,
    X: list[np.ndarray],
    *,
    adjacency,
    threshold: float,
    n_permutations: int,
    tail: int,
    n_jobs: int | None,
    rng,
    verbose=None,
):
    """MNE's ``(t_obs, clusters, p_values, H0)`` of ``test`` with the pooled-variance t.

    ``test`` (:func:`mne.stats.permutation_cluster_test` or
    :func:`mne.stats.spatio_temporal_cluster_test`) finds the observed clusters (it is called
    without permutations, so the clusters and their format are MNE's); the permutations run
    here in blocks (:func:`permutation_max_sums`), split over ``n_jobs`` jobs
    (:func:`mne.parallel.parallel_func`). ``X`` is the two groups' epochs, (n, n_times) or
    (n, n_times, n_channels), centred per feature.
    """
    from joblib import Parallel, delayed
    from mne.parallel import parallel_func
    from mne.utils import ProgressBar

    with warnings.catch_warnings():  # no cluster is a result, not a warning
        warnings.filterwarnings("ignore", message="No clusters found", category=RuntimeWarning)
        t_obs, clusters, _, _ = test(
            X, threshold=threshold, n_permutations=1, tail=tail, adjacency=adjacency,
            stat_fun=ttest_ind_pooled, out_type="indices", rng=0, n_jobs=1,
            buffer_size=None, verbose=verbose,
        )  # fmt: skip
    orders = permutation_orders(rng, sum(len(x) for x in X), n_permutations)
    if len(clusters) == 0:
        return t_obs, clusters, np.array([]), np.array([])
    stats = np.array([float(np.sum(t_obs[c])) for c in clusters])
    orig = stats.min() if tail == -1 else stats.max() if tail == 1 else np.abs(stats).max()
    X_full = np.concatenate([x.reshape(len(x), -1) for x in X])
    n_times = X[0].shape[1]
    n_space = X_full.shape[1] // n_times
    edges = feature_edges(n_times, adjacency, n_space)
    _, _, n_jobs = parallel_func(permutation_max_sums, n_jobs, verbose=False)
    # PROGRESS_CHUNKS chunks per job, so that the progress bar moves; each permutation's
    # maximum is independent of the others, so the split changes no result
    chunks = [c for c in np.array_split(orders, max(1, n_jobs) * PROGRESS_CHUNKS) if len(c)]
    results = Parallel(n_jobs=n_jobs, return_as="generator")(
        delayed(permutation_max_sums)(X_full, len(X[0]), chunk, threshold, tail, edges)
        for chunk in chunks
    )
    # MNE's own bar: shown at MNE's INFO level like its tests' bars, silent under -q
    bar = ProgressBar(results, max_value=len(chunks), mesg="cluster permutations")
    parts = list(bar)
    h0 = np.concatenate([[orig], *parts])
    return t_obs, clusters, pvalues_from_h0(stats, h0, tail), h0
