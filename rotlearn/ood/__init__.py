"""OOD rejection: dispersion thresholding (DT, two-sided DT), the belief's entropy, the autoencoder
baseline (AE), the epistemic baselines (deep ensemble, MC dropout), test-time augmentation (frame swap),
the combination rule (``any``: reject when any member rejects), and their metrics."""
from rotlearn.ood.methods import OOD_METHODS, OODMethod, build_ood_method  # isort: skip (registry first)
from rotlearn.ood import augmentation  # noqa: F401  (registers ood=swap)
from rotlearn.ood.metrics import (
    aurc,
    auroc,
    eaurc,
    oracle_risk_coverage,
    quantile_threshold,
    reference_selective_metrics,
    rejection_metrics,
    risk_coverage,
    selective_metrics,
    spearman,
)

__all__ = ["OOD_METHODS", "OODMethod", "build_ood_method", "aurc", "auroc", "eaurc", "oracle_risk_coverage",
           "quantile_threshold", "reference_selective_metrics", "rejection_metrics", "risk_coverage",
           "selective_metrics", "spearman"]
