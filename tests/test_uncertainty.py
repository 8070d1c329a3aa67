"""Uncertainty evaluation of the Bingham belief of A: calibration, NLL, entropy OOD score, eval.py keys."""
import json
import subprocess
import sys

import pytest
import torch

from conftest import REPO, compose_config, shrink
from rotlearn.evaluate import calibration_curve
from rotlearn.so3 import bingham_hdr_mass, bingham_sample
from rotlearn.train import train


def test_calibration_curve_on_constructed_masses():
    levels, fractions = calibration_curve(torch.linspace(0.0, 1.0, 10001))
    assert torch.allclose(fractions, levels, atol=1e-3)  # uniform masses: calibrated
    _, over = calibration_curve(torch.zeros(50))  # every target at the mode: over-dispersed belief
    assert torch.all(over == 1.0)
    _, under = calibration_curve(torch.ones(50))  # every target in the tail: over-confident belief
    assert torch.all(under == 0.0)


def test_targets_drawn_from_the_belief_are_calibrated_and_others_are_not():
    """HDR masses of samples of the belief itself are uniform; targets far off the mode are not."""
    gen = torch.Generator().manual_seed(0)
    n = 400
    V = torch.linalg.qr(torch.randn(n, 4, 4, generator=gen, dtype=torch.float64)).Q  # random eigenbases
    gaps = torch.tensor([0.0, 5.0, 60.0, 200.0], dtype=torch.float64)  # density exp(-x^T A x), mode V[:, 0]
    A = V @ torch.diag(gaps) @ V.mT
    targets = bingham_sample(A, 1, generator=gen)[:, 0]
    levels, fractions = calibration_curve(bingham_hdr_mass(A, targets, n_samples=2048, generator=gen))
    assert (fractions - levels).abs().max() < 0.08  # 400 targets: binomial sd <= 0.025
    far = bingham_sample(A * 0.05, 1, generator=gen)[:, 0]  # a 20x broader distribution
    _, frac_far = calibration_curve(bingham_hdr_mass(A, far, n_samples=2048, generator=gen))
    assert (frac_far - levels).mean() < -0.2  # the belief is over-confident for them


@pytest.fixture(scope="module")
def belief_run(tmp_path_factory):
    """A tiny A model trained with the Bingham loss on per-problem noise levels, with every OOD method."""
    out = tmp_path_factory.mktemp("belief") / "train"
    cfg = shrink(compose_config(["loss=bingham", "data.sigma=[0.005,0.1]", "data.rotations_per_batch=32",
                                 "data.matches_per_rotation=32", "data.n_val=32", "data.n_test=64", "optim.lr=1e-3",
                                 "data.corrupt_fraction=0.5", "data.corrupt_sigma=0.5",
                                 "model.point_channels=[32,64,128]", "model.head_channels=[64,32]"]),
                 out, epochs=40, batches=5)
    metrics, _ = train(cfg)
    return out, metrics


def test_eval_reports_belief_metrics_and_entropy_ood(belief_run, tmp_path):
    run_dir, _ = belief_run
    out = tmp_path / "eval"
    proc = subprocess.run([sys.executable, "eval.py", f"ckpt_path={run_dir}/checkpoints/last.ckpt", "ood=all",
                           "data.corrupt_fraction=0.5", f"hydra.run.dir={out}"],
                          cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    m = json.loads((out / "metrics.json").read_text())
    for split in ("test", "test_corrupted"):
        assert m[f"{split}/nll"] == pytest.approx(m[f"{split}/nll"])  # a number, not NaN
        assert 0.0 <= m[f"{split}/calibration_error"] <= 1.0
    for method in ("dt", "entropy"):  # AUROC needs both clean and corrupted samples
        assert m[f"test/{method}/auroc"] is None
        assert 0.5 < m[f"test_corrupted/{method}/auroc"] <= 1.0
    # Corrupted problems are far noisier: the belief is broader there and the targets less likely.
    assert m["test_corrupted/entropy_mean"] > m["test/entropy_mean"]
    assert m["test_corrupted/nll"] > m["test/nll"]
    assert (out / "reliability.png").stat().st_size > 0
    methods = {line.split(",")[0] for line in (out / "risk_coverage.csv").read_text().splitlines()[1:]}
    assert {"dt", "entropy"} <= methods
