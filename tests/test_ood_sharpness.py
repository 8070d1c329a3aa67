"""ood=sharpness (the frames' log variance of the Laplacian, a two-sided band) against OpenCV, its
behaviour under blur and noise, and data.ood_fit_pairs (the OOD fitting set's evenly spread subset)."""
from __future__ import annotations

import math
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
import torch

from rotlearn.data.corruptions import PairContext, corrupt_pair
from rotlearn.ood import quantile_threshold
from rotlearn.ood.methods import SharpnessBand, log_laplacian_variance
from test_data_kitti import dm, write_kitti


def textured_pairs(n: int, seed: int = 0, size: int = 24) -> torch.Tensor:
    """(n, 6, size, size) colour pairs of smoothed random texture, per-pair contrast varied."""
    g = torch.Generator().manual_seed(seed)
    x = torch.nn.functional.avg_pool2d(torch.randn(n, 6, size + 2, size + 2, generator=g), 3, stride=1)
    return x * (0.5 + torch.rand(n, 1, 1, 1, generator=g))


def test_log_laplacian_variance_matches_opencv():
    pairs = textured_pairs(5, size=20).double()
    expected = []
    for pair in pairs.numpy():
        per_frame = []
        for frame in (pair[:3], pair[3:]):
            lap = cv2.Laplacian(frame.mean(0), cv2.CV_64F, ksize=1)[1:-1, 1:-1]  # the interior, as rotlearn's
            per_frame.append(math.log(lap.var(ddof=1)))
        expected.append(np.mean(per_frame))
    torch.testing.assert_close(log_laplacian_variance(pairs), torch.tensor(expected, dtype=torch.float64))
    grey = log_laplacian_variance(pairs[:, [0, 3]])  # one channel per frame
    assert grey.shape == (5,) and torch.isfinite(grey).all()


def test_log_laplacian_variance_falls_with_blur_rises_with_noise_and_is_finite_on_flat_frames():
    pairs = textured_pairs(8)
    base = log_laplacian_variance(pairs)
    blurred = log_laplacian_variance(torch.nn.functional.avg_pool2d(pairs, 3, stride=1, padding=1))
    noisy = log_laplacian_variance(pairs + 0.5 * torch.randn(pairs.shape, generator=torch.Generator().manual_seed(1)))
    assert (blurred < base).all() and (noisy > base).all()
    flat = log_laplacian_variance(torch.zeros(2, 6, 8, 8))
    assert torch.isfinite(flat).all() and (flat < base.min()).all()
    with pytest.raises(ValueError, match="image pairs"):
        log_laplacian_variance(torch.zeros(2, 3, 8, 8))


class NoForward(torch.nn.Module):
    """A rotation model that must not run: ood=sharpness reads the frames only."""

    device = torch.device("cpu")

    def forward(self, x):
        raise AssertionError("ood=sharpness ran the rotation model")


def test_sharpness_band_keeps_the_central_fraction_and_rejects_blurred_and_noisy_pairs(tmp_path):
    fit = textured_pairs(400, seed=2)
    loader = [{"input": chunk} for chunk in fit.split(64)]
    method = SharpnessBand()
    method.check_compatible(None, SimpleNamespace(input_shape=(6, 24, 24), name="kitti"))
    method.prepare(NoForward(), SimpleNamespace(ood_fit_dataloader=lambda: loader), tmp_path)
    params = torch.zeros(len(fit), 10)
    scores = method.score(None, {"input": fit}, params)
    threshold = quantile_threshold(scores, 0.75)
    assert (scores <= threshold).float().mean().item() == pytest.approx(0.75, abs=0.01)
    test = textured_pairs(50, seed=3)
    clean = method.score(None, {"input": test}, params[:50])
    blurred = method.score(None, {"input": torch.nn.functional.avg_pool2d(test, 5, stride=1, padding=2)}, params[:50])
    noisy = method.score(None, {"input": test + torch.randn(test.shape, generator=torch.Generator().manual_seed(4))},
                         params[:50])
    assert (blurred > threshold).all() and (noisy > threshold).all()
    assert (clean <= threshold).float().mean().item() > 0.5


def test_sharpness_needs_image_pairs():
    with pytest.raises(ValueError, match="ood=sharpness needs image pairs .* data='synthetic' gives input_shape \\(100, 6\\)"):
        SharpnessBand().check_compatible(None, SimpleNamespace(input_shape=(100, 6), name="synthetic"))


def test_sharpness_flags_the_image_corruptions_that_remove_texture():
    """On real corruption code (rotlearn.data.corruptions): blur at severity 3 lowers, noise raises the statistic."""
    pairs = textured_pairs(6, seed=5, size=32)
    pairs = (pairs - pairs.amin()) / (pairs.amax() - pairs.amin())  # in [0, 1], as stored frames
    base = log_laplacian_variance(pairs)
    for name, sign in (("blur", -1), ("noise", 1)):
        out = []
        for i, p in enumerate(pairs):
            ctx = PairContext((0, i), np.zeros((2, 4), dtype=int), 0.0, lambda u: None)
            out.append(torch.from_numpy(corrupt_pair(p.view(2, 3, 32, 32).numpy().copy(), name, 3, ctx)).view(6, 32, 32))
        assert (sign * (log_laplacian_variance(torch.stack(out)) - base) > 0).all(), name


def test_ood_fit_pairs_takes_an_evenly_spread_subset(tmp_path):
    write_kitti(tmp_path / "k", seqs=("00", "02", "05"), n_frames=7)
    every = dm(tmp_path / "k", tmp_path, train_seqs=["02", "05"], image_size=8)
    all_index = torch.cat([b["index"] for b in every.ood_fit_dataloader()])
    n = len(all_index)
    subset = dm(tmp_path / "k", tmp_path, train_seqs=["02", "05"], image_size=8, ood_fit_pairs=5, eval_batch_size=2)
    index = torch.cat([b["index"] for b in subset.ood_fit_dataloader()])
    assert index.tolist() == torch.linspace(0, n - 1, 5).round().long().tolist()
    larger = dm(tmp_path / "k", tmp_path, train_seqs=["02", "05"], image_size=8, ood_fit_pairs=n + 10)
    assert torch.cat([b["index"] for b in larger.ood_fit_dataloader()]).tolist() == all_index.tolist()
    with pytest.raises(ValueError, match="data.ood_fit_pairs"):
        dm(tmp_path / "k", tmp_path, image_size=8, ood_fit_pairs=0)
