"""The weighted logistic reward, the Figure-13 ROC and steps-to-threshold, as plain functions."""

from __future__ import annotations

import numpy as np


def class_weights(gt: np.ndarray) -> np.ndarray:
    """0.5/N_occ on occupied voxels, 0.5/N_free on free ones, 0 on unknown (lidar-gym)."""
    occ, free = gt > 0, gt < 0
    w = np.zeros(gt.shape, dtype=np.float64)
    n_occ, n_free = int(occ.sum()), int(free.sum())
    if n_occ:
        w[occ] = 0.5 / n_occ
    if n_free:
        w[free] = 0.5 / n_free
    return w


def weighted_logistic_reward(logits: np.ndarray, gt: np.ndarray) -> float:
    """-sum w * log(1 + exp(-a*y)) in the stable form b + log(e^-b + e^(z-b)), b = max(0, z), z = -a*y.

    An all-zero map scores -ln 2 whenever both classes are present; a perfect map tends to 0."""
    y = np.sign(gt).astype(np.float64)
    z = -np.asarray(logits, dtype=np.float64) * y
    b = np.maximum(0.0, z)
    loss = b + np.log(np.exp(-b) + np.exp(z - b))
    return -float((class_weights(gt) * loss).sum())


def roc_curve(
    recon: np.ndarray, hittable: np.ndarray, gt: np.ndarray, n_thresholds: int = 1000
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(fpr, tpr, thresholds) over the voxels of a reconstructed world map (thesis Fig. 13).

    ``recon`` holds summed logits of the touched voxels, ``hittable`` whether the all-rays helper
    hit that voxel (positives) and ``gt`` its GT label (GT < 0 are the negatives). Thresholds sweep
    [min, max] of ``recon`` in ``n_thresholds`` steps; a voxel is positive when recon > thr."""
    recon = np.asarray(recon, dtype=np.float64)
    thr = np.linspace(recon.min(), recon.max(), n_thresholds) if recon.size else np.zeros(1)
    pos = np.sort(recon[hittable])
    neg = np.sort(recon[gt < 0])
    tpr = 1.0 - np.searchsorted(pos, thr, side="right") / max(len(pos), 1)
    fpr = 1.0 - np.searchsorted(neg, thr, side="right") / max(len(neg), 1)
    return fpr, tpr, thr


def roc_summary(fpr: np.ndarray, tpr: np.ndarray) -> dict[str, float]:
    """AUC (trapezoid, linear FPR, closed at (0,0) and (1,1)) and the best TPR at FPR <= 0.01 / 0.1."""
    order = np.argsort(fpr, kind="stable")
    f = np.concatenate([[0.0], fpr[order], [1.0]])
    t = np.concatenate([[0.0], np.maximum.accumulate(tpr[order]), [1.0]])
    auc = float(np.sum((f[1:] - f[:-1]) * (t[1:] + t[:-1]) / 2))

    def at(limit: float) -> float:
        ok = fpr <= limit
        return float(tpr[ok].max()) if ok.any() else 0.0

    return {"auc": auc, "tpr_at_fpr_0.01": at(0.01), "tpr_at_fpr_0.1": at(0.1)}
