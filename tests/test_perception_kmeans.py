"""perception/kmeans.py against scikit-learn's KMeans, which it computes without the overhead."""

import numpy as np
import pytest
from sklearn.cluster import KMeans

from ram_drake.perception.kmeans import _lloyd, kmeans


def normals_of_faces(rng, count: int) -> np.ndarray:
    """Unit normals of a few faces of a box, with noise (what a lift clusters)."""
    faces = np.eye(3)[rng.integers(0, 3, count)] * rng.choice([-1.0, 1.0], count)[:, None]
    noisy = faces + rng.normal(scale=0.08, size=(count, 3))
    return noisy / np.linalg.norm(noisy, axis=1, keepdims=True)


@pytest.mark.parametrize("trial", range(40))
def test_the_clustering_and_its_predictions_are_scikit_learns(trial):
    rng = np.random.default_rng(trial)
    count, clusters = int(rng.integers(8, 500)), int(rng.integers(1, 6))
    if trial % 2:
        points = normals_of_faces(rng, count)
    else:  # no clusters to find: many iterations, restarts that disagree
        points = rng.normal(size=(count, 3))
    seed = int(rng.integers(0, 2**31))
    reference = KMeans(clusters, n_init=10, random_state=seed).fit(points)
    ours = kmeans(points, clusters, 10, seed)
    np.testing.assert_array_equal(ours.labels, reference.labels_)
    np.testing.assert_allclose(ours.centers, reference.cluster_centers_, atol=1e-9)
    assert ours.inertia == pytest.approx(reference.inertia_, rel=1e-9)
    others = rng.normal(size=(50, 3))
    np.testing.assert_array_equal(ours.predict(others), reference.predict(others))


def test_an_empty_cluster_takes_the_farthest_point_as_scikit_learn_does():
    # Seeds far from every point leave their clusters empty after the first assignment.
    rng = np.random.default_rng(0)
    points = normals_of_faces(rng, 200)
    seeds = np.vstack([points[:2], [[5.0, 5.0, 5.0], [-5.0, 5.0, 0.0]]])
    reference = KMeans(4, init=seeds, n_init=1).fit(points)
    mean = points.mean(axis=0)
    tolerance = np.mean(np.var(points, axis=0)) * 1e-4
    centers, labels, _ = _lloyd(points - mean, (seeds - mean)[None], 300, tolerance)
    np.testing.assert_array_equal(labels[0], reference.labels_)
    np.testing.assert_allclose(centers[0] + mean, reference.cluster_centers_, atol=1e-9)
    assert len(np.unique(labels[0])) == 4  # both empty clusters took points


def test_too_few_points_is_a_clear_error():
    with pytest.raises(ValueError, match="needs at least that many points"):
        kmeans(np.zeros((2, 3)), 3)
