"""Scores of OOD rejection, one value per sample until the end (the paper's Table I, section VI-C).

Convention: a higher score means less trust; a sample is kept when ``score <= threshold``.
"""
from __future__ import annotations

import torch


def quantile_threshold(fit_scores: torch.Tensor, q: float) -> float:
    """The ``q``-quantile of the scores of the fitting (training) set, ``q`` in (0, 1]."""
    if not 0 < q <= 1:
        raise ValueError(f"ood.q must be in (0, 1], got {q}")
    if fit_scores.numel() == 0:
        raise ValueError("no fitting scores: the OOD fitting set is empty")
    return float(torch.quantile(fit_scores.double(), q))


def rejection_metrics(scores: torch.Tensor, threshold: float, err_deg: torch.Tensor,
                      corrupted: torch.Tensor | None = None) -> dict[str, float]:
    """Kept %, mean error of kept samples and, with corruption flags, precision / recall / AUROC.

    Precision ``|kept & clean| / |kept|``, recall ``|kept & clean| / |clean|`` (the authors' code);
    AUROC of the score for telling corrupted (positive) from clean samples. Undefined values
    (nothing kept, a single class) are NaN.
    """
    kept = scores <= threshold
    n_kept = int(kept.sum())
    out = {
        "kept_pct": 100.0 * n_kept / max(len(scores), 1),
        "err_mean_kept_deg": float(err_deg[kept].double().mean()) if n_kept else float("nan"),
        "threshold": float(threshold),
    }
    if corrupted is not None:
        clean = ~corrupted.bool()
        out["precision_pct"] = 100.0 * int((kept & clean).sum()) / n_kept if n_kept else float("nan")
        out["recall_pct"] = 100.0 * int((kept & clean).sum()) / int(clean.sum()) if clean.any() else float("nan")
        out["auroc"] = auroc(scores, corrupted.bool())
    return out


def auroc(scores: torch.Tensor, positive: torch.Tensor) -> float:
    """Area under the ROC curve of ``scores`` for ``positive`` labels (ties count one half).

    The Mann-Whitney statistic: the probability that a random positive scores above a random negative.
    NaN when one class is empty.
    """
    pos, neg = scores[positive].double(), scores[~positive].double()
    if len(pos) == 0 or len(neg) == 0:
        return float("nan")
    all_scores = torch.cat([pos, neg])
    sorted_scores, order = torch.sort(all_scores)
    _, inverse, counts = torch.unique_consecutive(sorted_scores, return_inverse=True, return_counts=True)
    mean_rank = (torch.cumsum(counts, 0) - counts + 1) + (counts - 1) / 2.0  # tied samples share their mean rank
    ranks = torch.empty_like(all_scores)
    ranks[order] = mean_rank[inverse].to(all_scores.dtype)
    u = ranks[: len(pos)].sum() - len(pos) * (len(pos) + 1) / 2
    return float(u / (len(pos) * len(neg)))


def risk_coverage(scores: torch.Tensor, err_deg: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean error of the kept samples against the kept fraction, keeping the lowest scores first.

    Returns ``(coverage, mean_err)``, each (N,): coverage ``k / N`` and the mean error of the ``k``
    most trusted samples, ``k = 1..N``.
    """
    order = torch.argsort(scores, stable=True)
    e = err_deg[order].double()
    k = torch.arange(1, len(e) + 1, dtype=torch.float64)
    return k / len(e), torch.cumsum(e, 0) / k


def aurc(scores: torch.Tensor, err_deg: torch.Tensor) -> float:
    """Area under the risk-coverage curve (degrees): the mean, over coverages ``k / N``, of the mean error
    of the ``k`` most trusted samples. Lower is better; ordering by the error itself gives the minimum."""
    if len(scores) == 0:
        return float("nan")
    return float(risk_coverage(scores, err_deg)[1].mean())
