"""k-means as scikit-learn's KMeans(n_clusters, n_init=n_init, random_state=seed) computes it on a
small dense data set: the same k-means++ seeds drawn from the same random stream, Lloyd's iterations
with the same stopping rules, and the run of lowest inertia.

A lift clusters a few hundred surface normals; there KMeans's per-call validation and per-run set-up
took 15-20 ms of a 25 ms lift (10 runs of ~3 ms, each mostly overhead). Here the n_init runs' Lloyd
iterations are one array computation. The labels are scikit-learn's up to float rounding (the sums
are taken in another order; tests/test_perception_kmeans.py compares the two).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class KMeansResult:
    centers: np.ndarray  # (k, d)
    labels: np.ndarray  # (n,) of the fitted points
    inertia: float  # sum of squared distances of the fitted points to their centres

    def predict(self, points: np.ndarray) -> np.ndarray:
        """Nearest centre of each point (m, d), as KMeans.predict."""
        return _nearest(np.asarray(points, dtype=np.float64), self.centers[None])[0]


def kmeans(
    points: np.ndarray, clusters: int, n_init: int = 10, seed: int = 0, max_iter: int = 300, tol: float = 1e-4
) -> KMeansResult:
    """The best of n_init k-means runs on points (n, d) from k-means++ seeds (KMeans's defaults)."""
    X = np.array(points, dtype=np.float64)
    if X.ndim != 2 or len(X) < clusters or clusters < 1:
        raise ValueError(
            f"k-means of {clusters} clusters needs at least that many points (n, d), got {X.shape}"
        )
    mean = X.mean(axis=0)
    X -= mean  # as KMeans does, for more accurate distances
    squared_norms = np.einsum("ij,ij->i", X, X)
    tolerance = float(np.mean(np.var(X, axis=0)) * tol)
    random_state = np.random.RandomState(seed)
    seeds = np.stack([_kmeans_plusplus(X, clusters, squared_norms, random_state) for _ in range(n_init)])
    centers, labels, inertias = _lloyd(X, seeds, max_iter, tolerance)
    best = 0
    for run in range(1, n_init):
        if inertias[run] < inertias[best] and not _same_clustering(labels[run], labels[best], clusters):
            best = run
    return KMeansResult(centers[best] + mean, labels[best], float(inertias[best]))


def _kmeans_plusplus(
    X: np.ndarray, clusters: int, squared_norms: np.ndarray, random_state: np.random.RandomState
) -> np.ndarray:
    """Greedy k-means++ seeds (2 + ln k trials per centre), consuming random_state as scikit-learn's
    _kmeans_plusplus does."""
    n = len(X)
    weights = np.ones(n)
    trials = 2 + int(np.log(clusters))
    centers = np.empty((clusters, X.shape[1]))
    centers[0] = X[random_state.choice(n, p=weights / weights.sum())]
    closest = _squared_distances(centers[:1], X, squared_norms)[0]
    potential = closest @ weights
    for c in range(1, clusters):
        draws = random_state.uniform(size=trials) * potential
        candidates = np.searchsorted(np.cumsum(weights * closest), draws)
        np.clip(candidates, None, n - 1, out=candidates)
        distances = np.minimum(closest, _squared_distances(X[candidates], X, squared_norms))
        potentials = distances @ weights
        best = int(np.argmin(potentials))
        potential, closest = potentials[best], distances[best]
        centers[c] = X[candidates[best]]
    return centers


def _squared_distances(A: np.ndarray, X: np.ndarray, X_squared_norms: np.ndarray) -> np.ndarray:
    """|a - x|^2 (len(A), len(X)) by scikit-learn's expansion, clipped at 0."""
    distances = -2 * (A @ X.T)
    distances += np.einsum("ij,ij->i", A, A)[:, None]
    distances += X_squared_norms[None, :]
    return np.maximum(distances, 0, out=distances)


def _nearest(X: np.ndarray, centers: np.ndarray) -> np.ndarray:
    """Label (runs, n) of each point's nearest centre for each run's centres (runs, k, d): the first
    of equals, by |c|^2 - 2 x.c as scikit-learn's Lloyd step."""
    scores = (centers * centers).sum(axis=2)[:, None, :] - 2 * (X @ centers.transpose(0, 2, 1))
    return np.argmin(scores, axis=2)


def _lloyd(
    X: np.ndarray, seeds: np.ndarray, max_iter: int, tolerance: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lloyd's iterations of every run at once (seeds: (runs, k, d)), each stopped as scikit-learn's
    _kmeans_single_lloyd stops it: labels unchanged, or the centres' squared shift within tolerance
    (then the labels are computed once more for the final centres). (centres, labels, inertias)."""
    runs, clusters, _ = seeds.shape
    centers = seeds.copy()
    labels = np.full((runs, len(X)), -1)
    running = np.ones(runs, dtype=bool)
    for _ in range(max_iter):
        active = np.flatnonzero(running)
        if not len(active):
            break
        new_labels = _nearest(X, centers[active])
        new_centers = _updated_centers(X, centers[active], new_labels)
        shift = ((new_centers - centers[active]) ** 2).sum(axis=(1, 2))
        unchanged = np.all(new_labels == labels[active], axis=1)
        labels[active], centers[active] = new_labels, new_centers
        converged = unchanged | (shift <= tolerance)
        settled = active[converged & ~unchanged]  # stopped by the shift: relabel for the final centres
        if len(settled):
            labels[settled] = _nearest(X, centers[settled])
        running[active[converged]] = False
    if running.any():  # max_iter reached: the labels of the final centres
        labels[running] = _nearest(X, centers[running])
    distances = X[None] - np.take_along_axis(centers, labels[:, :, None], axis=1)
    return centers, labels, np.einsum("rnd,rnd->r", distances, distances)


def _updated_centers(X: np.ndarray, centers: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Each run's cluster means (centres (runs, k, d), labels (runs, n)); an empty cluster takes the
    point farthest from its centre (the farthest first), as scikit-learn's
    _relocate_empty_clusters_dense."""
    members = (labels[:, :, None] == np.arange(centers.shape[1])).astype(np.float64)  # (runs, n, k)
    sums = members.transpose(0, 2, 1) @ X
    counts = members.sum(axis=1)
    for run in np.flatnonzero((counts == 0).any(axis=1)):
        empty = np.flatnonzero(counts[run] == 0)
        distances = ((X - centers[run][labels[run]]) ** 2).sum(axis=1)
        far = np.argpartition(distances, -len(empty))[: -len(empty) - 1 : -1]
        for cluster, point in zip(empty, far, strict=True):
            sums[run, labels[run, point]] -= X[point]
            sums[run, cluster] = X[point]
            counts[run, cluster] = 1.0
            counts[run, labels[run, point]] -= 1.0
    return sums / counts[:, :, None]


def _same_clustering(a: np.ndarray, b: np.ndarray, clusters: int) -> bool:
    """Whether every label of a maps to one label of b (scikit-learn's _is_same_clustering)."""
    mapping = np.full(clusters, -1)
    first = np.unique(a, return_index=True)
    mapping[first[0]] = b[first[1]]
    return bool(np.all(mapping[a] == b))
