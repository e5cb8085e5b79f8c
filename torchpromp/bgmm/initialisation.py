"""Initial responsibilities, drawn as scikit-learn's ``BaseMixture._initialize_parameters``."""

from __future__ import annotations

import numbers

import numpy as np

__all__ = ["INIT_PARAMS", "initial_resp", "random_states"]

INIT_PARAMS = ("kmeans", "k-means++", "random", "random_from_data")


def random_states(random_state, n: int) -> list[np.random.RandomState]:
    """One ``RandomState`` per data set of a batch of ``n``.

    With an int seed each data set gets its own ``RandomState(seed)``, so a batched fit equals
    fits one by one; a ``RandomState`` or ``None`` is shared (sklearn's ``check_random_state``).
    """
    if isinstance(random_state, numbers.Integral) and not isinstance(random_state, bool):
        return [np.random.RandomState(int(random_state)) for _ in range(n)]
    from sklearn.utils import check_random_state

    rng = check_random_state(random_state)
    return [rng] * n


def initial_resp(
    X: np.ndarray, n_components: int, init_params: str, rng: np.random.RandomState
) -> np.ndarray:
    """Initial responsibilities ``(N, K)`` of one data set ``X (N, d)``.

    ``"kmeans"``: one-hot labels of ``KMeans(n_clusters=K, n_init=1, random_state=rng)``;
    ``"k-means++"``: one-hot seeds of ``kmeans_plusplus``; ``"random"``: uniform draws normalised
    per row; ``"random_from_data"``: ``K`` distinct data points, one per component.
    """
    n, K = X.shape[0], n_components
    resp = np.zeros((n, K))
    if init_params == "kmeans":
        import sklearn
        from sklearn.cluster import KMeans
        from threadpoolctl import threadpool_limits

        if not np.isfinite(X).all():
            raise ValueError("X contains NaN or infinite values; all entries must be finite")
        # X is finite and the parameters are fixed: scikit-learn's own checks of both would only
        # repeat that (the labels are the same)
        # threads only contend on problems this small (10x slower on two busy cores)
        with (
            sklearn.config_context(assume_finite=True, skip_parameter_validation=True),
            threadpool_limits(1),
        ):
            labels = KMeans(n_clusters=K, n_init=1, random_state=rng).fit(X).labels_
        resp[np.arange(n), labels] = 1
    elif init_params == "random":
        resp = rng.uniform(size=(n, K))
        resp /= resp.sum(1)[:, None]
    elif init_params == "random_from_data":
        resp[rng.choice(n, size=K, replace=False), np.arange(K)] = 1
    elif init_params == "k-means++":
        from sklearn.cluster import kmeans_plusplus

        _, indices = kmeans_plusplus(X, K, random_state=rng)
        resp[indices, np.arange(K)] = 1
    else:
        raise ValueError(f"init_params must be one of {INIT_PARAMS}; got {init_params!r}")
    return resp
