"""How well an embedding groups images by a label: k-NN accuracy, silhouette score, 2-D t-SNE.

scikit-learn stays behind this module.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray


def _unit(x: NDArray[np.floating[Any]]) -> NDArray[np.float64]:
    x = np.asarray(x, dtype=np.float64)
    return x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-12)


def knn_predict(
    ref: NDArray[np.floating[Any]], ref_labels: NDArray[np.int64], query: NDArray[np.floating[Any]], k: int = 5
) -> NDArray[np.int64]:
    """Majority label of the ``k`` nearest reference embeddings by cosine similarity (ties: the
    label of the nearest among the tied). ref (M, D), query (Q, D) -> (Q,)."""
    if ref.shape[0] == 0:
        raise ValueError("k-NN needs at least one reference embedding")
    k = min(k, ref.shape[0])
    sim = _unit(query) @ _unit(ref).T
    nn_idx = np.argsort(-sim, axis=1, kind="stable")[:, :k]
    out = np.empty(query.shape[0], dtype=np.int64)
    for i, row in enumerate(nn_idx):
        labels = ref_labels[row]
        values, counts = np.unique(labels, return_counts=True)
        best = values[counts == counts.max()]
        out[i] = next(int(lab) for lab in labels if lab in best)
    return out


def knn_accuracy(
    ref: NDArray[np.floating[Any]],
    ref_labels: NDArray[np.int64],
    query: NDArray[np.floating[Any]],
    query_labels: NDArray[np.int64],
    k: int = 5,
) -> float:
    """Fraction of query embeddings whose k-NN label (among ``ref``) is their own label."""
    return float(np.mean(knn_predict(ref, ref_labels, query, k) == query_labels))


def silhouette(emb: NDArray[np.floating[Any]], labels: NDArray[np.int64]) -> float:
    """Mean silhouette coefficient with the cosine distance, in [-1, 1] (NaN with < 2 labels)."""
    from sklearn.metrics import silhouette_score

    if np.unique(labels).size < 2 or emb.shape[0] <= np.unique(labels).size:
        return float("nan")
    return float(silhouette_score(_unit(emb), labels, metric="cosine"))


def tsne_2d(emb: NDArray[np.floating[Any]], seed: int = 0, perplexity: float = 30.0) -> NDArray[np.float64]:
    """2-D t-SNE of (N, D) embeddings (cosine metric, PCA init, seeded) -> (N, 2)."""
    from sklearn.manifold import TSNE

    n = emb.shape[0]
    if n < 5:
        raise ValueError(f"t-SNE needs at least 5 embeddings, got {n}")
    p = min(perplexity, max(2.0, (n - 1) / 3.0))
    tsne = TSNE(n_components=2, perplexity=p, init="pca", metric="cosine", random_state=seed)
    return np.asarray(tsne.fit_transform(_unit(emb)), dtype=np.float64)
