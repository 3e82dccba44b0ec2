"""How honest a classifier's probabilities are: the expected calibration error (Guo et al.
2017), used to choose a bundle's calibration and to report it."""

from __future__ import annotations

import numpy as np


def expected_calibration_error(
    probabilities: np.ndarray, truth_index: np.ndarray, n_bins: int = 10
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """ECE of the top-class probability over equal-width bins.

    Parameters
    ----------
    probabilities : (S, C) float, rows summing to 1.
    truth_index : (S,) int, the true class's column.

    Returns
    -------
    ece, bin_edges (B+1,), bin_confidence (B,), bin_accuracy (B,), bin_count (B,).
    """
    confidence = probabilities.max(1)
    correct = probabilities.argmax(1) == truth_index
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    which = np.clip(np.digitize(confidence, edges[1:-1], right=True), 0, n_bins - 1)
    count = np.bincount(which, minlength=n_bins)
    with np.errstate(invalid="ignore"):
        conf = np.bincount(which, weights=confidence, minlength=n_bins) / count
        acc = np.bincount(which, weights=correct, minlength=n_bins) / count
    filled = count > 0
    ece = float((count[filled] / count.sum() * np.abs(acc[filled] - conf[filled])).sum())
    return ece, edges, conf, acc, count


def ece_noise_floor(
    confidence: np.ndarray, n_bins: int = 10, draws: int = 2000, seed: int = 0
) -> tuple[float, float]:
    """The ECE that a perfectly calibrated classifier with these top probabilities would show on
    this many samples, from chance alone: (mean, 90th percentile) over `draws` simulated
    outcomes, each answer right with probability equal to its confidence. An ECE below the
    mean cannot be told from perfect calibration on so few samples."""
    confidence = np.asarray(confidence, dtype=np.float64)
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    which = np.clip(np.digitize(confidence, edges[1:-1], right=True), 0, n_bins - 1)
    onehot = np.eye(n_bins)[which]
    right = np.random.default_rng(seed).random((draws, len(confidence))) < confidence
    ece = np.abs((right - confidence) @ onehot).sum(axis=1) / len(confidence)
    return float(ece.mean()), float(np.quantile(ece, 0.9))


def softmax_nll(logits: np.ndarray, truth: np.ndarray, temperature: np.ndarray | float) -> float:
    """Mean negative log-likelihood of the true class under softmax(logits / temperature).

    logits : (n, k); truth : (n,) class indices; temperature : a scalar, or (n,) per row.
    """
    t = np.asarray(temperature, dtype=np.float64)
    z = logits / (t[:, None] if t.ndim else t)
    z = z - z.max(axis=1, keepdims=True)
    log_p = z - np.log(np.exp(z).sum(axis=1, keepdims=True))
    return float(-log_p[np.arange(len(truth)), truth].mean())
