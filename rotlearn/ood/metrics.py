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


def _tie_group_means(sorted_keys: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """``values`` (N,) with each run of equal ``sorted_keys`` (N,, ascending) replaced by the run's mean."""
    _, inverse, counts = torch.unique_consecutive(sorted_keys, return_inverse=True, return_counts=True)
    sums = torch.zeros(len(counts), dtype=values.dtype).index_add_(0, inverse, values)
    return (sums / counts.to(values.dtype))[inverse]


def risk_coverage(scores: torch.Tensor, err_deg: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean error of the kept samples against the kept fraction, keeping the lowest scores first.

    Returns ``(coverage, mean_err)``, each (N,): coverage ``k / N`` and the mean error of the ``k``
    most trusted samples, ``k = 1..N``. Samples with tied scores cannot be told apart: within a tie
    the curve is its expectation over the orders of the tied samples (their errors replaced by their
    mean), so a constant score gives the flat curve of a random order.
    """
    sorted_scores, order = torch.sort(scores.double(), stable=True)
    e = _tie_group_means(sorted_scores, err_deg[order].double())
    k = torch.arange(1, len(e) + 1, dtype=torch.float64)
    return k / len(e), torch.cumsum(e, 0) / k


def oracle_risk_coverage(err_deg: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The risk-coverage curve of the oracle, which keeps the smallest errors first (the lowest curve)."""
    return risk_coverage(err_deg, err_deg)


def aurc(scores: torch.Tensor, err_deg: torch.Tensor) -> float:
    """Area under the risk-coverage curve (degrees): the mean, over coverages ``k / N``, of the mean error
    of the ``k`` most trusted samples. Lower is better; ordering by the error itself gives the minimum,
    a random (or constant) score the mean error."""
    if len(scores) == 0:
        return float("nan")
    return float(risk_coverage(scores, err_deg)[1].mean())


def eaurc(scores: torch.Tensor, err_deg: torch.Tensor) -> float:
    """Excess AURC (degrees): :func:`aurc` minus the oracle's. 0 for a score that ranks the errors
    perfectly; the largest for one that ranks them in reverse; a random score's is the mean error
    minus the oracle's AURC."""
    if len(scores) == 0:
        return float("nan")
    return aurc(scores, err_deg) - aurc(err_deg, err_deg)


def average_ranks(x: torch.Tensor) -> torch.Tensor:
    """(N,) ranks 1..N of ``x`` (float64), tied values sharing their mean rank."""
    sorted_x, order = torch.sort(x.double(), stable=True)
    ranks = torch.empty(len(x), dtype=torch.float64)
    ranks[order] = _tie_group_means(sorted_x, torch.arange(1, len(x) + 1, dtype=torch.float64))
    return ranks


def spearman(scores: torch.Tensor, err_deg: torch.Tensor) -> float:
    """Spearman's rank correlation of ``scores`` and errors (ties at their mean rank), in [-1, 1]: 1 when
    the score orders the samples as their errors do. 0 when either is constant (no ranking at all);
    NaN for fewer than two samples."""
    if len(scores) < 2:
        return float("nan")
    a, b = average_ranks(scores), average_ranks(err_deg)
    a, b = a - a.mean(), b - b.mean()
    denom = float(torch.sqrt((a * a).sum() * (b * b).sum()))
    return float((a * b).sum()) / denom if denom > 0 else 0.0


def selective_metrics(scores: torch.Tensor, err_deg: torch.Tensor, oracle_aurc: float | None = None,
                      curve: torch.Tensor | None = None) -> dict[str, float]:
    """How well ``scores`` (higher = less trusted) rank the errors: ``aurc``, ``eaurc`` (degrees) and
    ``spearman`` (:func:`aurc`, :func:`eaurc`, :func:`spearman`). ``oracle_aurc`` (the split's oracle AURC)
    and ``curve`` (the scores' mean errors of :func:`risk_coverage`), where the caller has them already,
    are used instead of being computed again."""
    if len(scores) == 0:
        return {"aurc": float("nan"), "eaurc": float("nan"), "spearman": float("nan")}
    area = float((risk_coverage(scores, err_deg)[1] if curve is None else curve).mean())
    oracle = aurc(err_deg, err_deg) if oracle_aurc is None else oracle_aurc
    return {"aurc": area, "eaurc": area - oracle, "spearman": spearman(scores, err_deg)}


def reference_selective_metrics(err_deg: torch.Tensor, oracle_aurc: float | None = None) -> dict[str, dict[str, float]]:
    """The selective metrics of the two references of a split: ``oracle`` (the error itself: E-AURC 0,
    Spearman 1) and ``random`` (a score independent of the error: AURC the mean error, Spearman 0);
    ``oracle_aurc`` as in :func:`selective_metrics`."""
    oracle = aurc(err_deg, err_deg) if oracle_aurc is None else oracle_aurc
    random_aurc = float(err_deg.double().mean()) if len(err_deg) else float("nan")
    return {"oracle": {"aurc": oracle, "eaurc": 0.0 if len(err_deg) else float("nan"), "spearman": spearman(err_deg, err_deg)},
            "random": {"aurc": random_aurc, "eaurc": random_aurc - oracle, "spearman": 0.0}}
