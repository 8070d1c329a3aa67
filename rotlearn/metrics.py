"""Metrics of per-sample outputs: error statistics and the calibration of a belief.

Pure functions of tensors; the metric names follow :mod:`rotlearn.artifacts`.
"""
from __future__ import annotations

import torch

from rotlearn.artifacts import error_key

#: The levels of the highest-density regions at which calibration is measured.
CALIBRATION_LEVELS = torch.linspace(0.05, 0.95, 19, dtype=torch.float64)


#: Accuracy thresholds (degrees): ``acc<t>_pct`` is the % of samples with an error below ``t``
#: (15 and 30: the ModelNet10-SO(3) / Pascal3D+ convention; 5 for fine-grained data).
ACCURACY_THRESHOLDS_DEG = (5, 15, 30)


def error_summary(err_deg: torch.Tensor, split: str) -> dict[str, float]:
    """(N,) per-sample errors in degrees -> mean, median, 10th and 90th percentiles (``<split>/err_*_deg``)
    and the accuracies ``<split>/acc<t>_pct`` (% of errors ``< t`` degrees)."""
    e = err_deg.double()
    q = torch.quantile(e, torch.tensor([0.1, 0.5, 0.9], dtype=e.dtype))
    out = {error_key(split, "err_mean_deg"): e.mean().item(), error_key(split, "err_median_deg"): q[1].item(),
           error_key(split, "err_p10_deg"): q[0].item(), error_key(split, "err_p90_deg"): q[2].item()}
    for t in ACCURACY_THRESHOLDS_DEG:
        out[error_key(split, f"acc{t}_pct")] = 100.0 * (e < t).double().mean().item()
    return out


def calibration_curve(hdr_mass: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Reliability: for each level x, the fraction of targets inside the belief's x-HDR.

    ``hdr_mass`` (N,): for each target, the belief's mass of the region denser than the target. A
    target is inside the x-HDR when that mass is <= x. Returns ``(levels, fractions)``, each (19,);
    a calibrated belief has ``fractions == levels``.
    """
    levels = CALIBRATION_LEVELS
    return levels, (hdr_mass.double()[None, :] <= levels[:, None]).double().mean(1)


def calibration_error(hdr_mass: torch.Tensor) -> float:
    """Mean absolute gap between the calibration curve and the diagonal (0: calibrated, at most ~0.5)."""
    levels, fractions = calibration_curve(hdr_mass)
    return float((fractions - levels).abs().mean())
