"""Synthetic Wahba problems (Peretroukhin et al., RSS 2020, section VI-A).

A sample is a rotation ``R`` and ``n`` correspondences ``v_i = R u_i + eps_i``, ``u_i`` unit vectors
(normalised Gaussians), ``eps_i ~ N(0, sigma^2 I)``; the input is the two clouds side by side,
``(n, 6) = [u_i, v_i]``. Rotations: axis uniform, angle ``U[0, phi_max)``.

Options and defaults: :class:`rotlearn.config_schema.SyntheticConfig`.
"""
from __future__ import annotations

import math
from typing import Any

import torch
from torch.utils.data import DataLoader

from rotlearn.artifacts import digest
from rotlearn.config_schema import SyntheticConfig, take_options
from rotlearn.data.base import (
    DATAMODULES,
    EpochStream,
    RotationDataModule,
    TensorDictDataset,
    check_positive_int,
    check_range,
    first_epoch,
    stream_generator,
    takes_options,
)
from rotlearn.data.corruptions import (
    POINT_CORRUPTIONS,
    check_severity,
    corrupt_points,
    cycled_kinds,
    sample_rng,
)
from rotlearn.so3 import normalize, random_rotmat_bounded

TRAIN_STREAM, VAL_STREAM, TEST_STREAM, CORRUPT_STREAM = 0, 1, 2, 3


def make_wahba_problems(n_rotations: int, n_matches: int, phi_max_deg: float, sigma: float | tuple[float, float],
                        generator: torch.Generator, dtype: torch.dtype = torch.float32) -> dict[str, torch.Tensor]:
    """Draw ``n_rotations`` Wahba problems at once.

    ``sigma`` is a noise level or a range ``(lo, hi)`` from which each problem draws its own level
    log-uniformly (0 in a range is not allowed).
    Returns: ``{"input": (n_rotations, n_matches, 6), "target": (n_rotations, 3, 3), "sigma": (n_rotations,)}``.
    """
    R = random_rotmat_bounded(n_rotations, phi_max_deg, generator=generator, dtype=dtype)
    u = normalize(torch.randn(n_rotations, n_matches, 3, generator=generator, dtype=dtype))
    if isinstance(sigma, (tuple, list)):
        lo, hi = math.log(sigma[0]), math.log(sigma[1])
        sig = torch.exp(lo + (hi - lo) * torch.rand(n_rotations, generator=generator, dtype=dtype))
    else:
        sig = torch.full((n_rotations,), float(sigma), dtype=dtype)
    v = u @ R.mT + sig[:, None, None] * torch.randn(n_rotations, n_matches, 3, generator=generator, dtype=dtype)
    return {"input": torch.cat([u, v], -1), "target": R, "sigma": sig}


class _EpochStream(EpochStream):
    """Yields the pre-batched training problems of one epoch, drawn afresh for every epoch.

    The draw depends only on (seed, epoch, rank), so a resumed or repeated run sees the same data.
    """

    def batches(self, g: torch.Generator):
        m = self.module
        n = m.rotations_per_batch
        data = make_wahba_problems(n * m.batches_per_epoch, m.matches_per_rotation, m.phi_max, m.sigma, g)
        for b in range(m.batches_per_epoch):
            yield {k: v[b * n:(b + 1) * n] for k, v in data.items()}


@DATAMODULES.register("synthetic")
@takes_options(SyntheticConfig)
class WahbaDataModule(RotationDataModule):
    """Dynamic synthetic Wahba data: fresh training problems every epoch, fixed val and test sets.

    Options (keywords; those not given take their defaults): :class:`rotlearn.config_schema.SyntheticConfig`.
    ``sigma``: a noise std (>= 0), or a range ``[lo, hi]`` (0 < lo <= hi) drawn per problem
    log-uniformly, so that uncertainty varies across samples. ``corrupt_fraction``: for the OOD study,
    the fraction of test problems (the last ones) that the ``test_corrupted`` split corrupts with
    ``corruption`` (a list cycles its types over them, :func:`~rotlearn.data.corruptions.cycled_kinds`):
    ``sigma`` (default) redraws the ``v_i`` with noise ``corrupt_sigma`` (same rotations and ``u_i``);
    a point corruption (:mod:`rotlearn.data.corruptions`, at ``severity``) corrupts the ``v_i`` (the
    rotated cloud; dropout and partial remove whole rows).
    """

    corruption_registry = POINT_CORRUPTIONS
    corruption_extra = ("sigma",)  # the test problems redrawn with noise data.corrupt_sigma

    def __init__(self, **options: Any):
        o = take_options(SyntheticConfig, options, "data module 'synthetic'")
        super().__init__()
        self.phi_max = check_range("data.phi_max", o.phi_max, 0.0, 180.0, low_open=True)
        sigma = o.sigma
        if isinstance(sigma, (list, tuple)) or hasattr(sigma, "__len__"):
            sigma = list(sigma)
            if len(sigma) != 2:
                raise ValueError(f"data.sigma as a range must be [lo, hi], got {sigma!r}")
            lo = check_range("data.sigma[0]", sigma[0], 0.0, float("inf"), low_open=True)
            hi = check_range("data.sigma[1]", sigma[1], lo, float("inf"))
            self.sigma: float | tuple[float, float] = (lo, hi)
        else:
            self.sigma = check_range("data.sigma", sigma, 0.0, float("inf"))
        self.rotations_per_batch = check_positive_int("data.rotations_per_batch", o.rotations_per_batch)
        self.matches_per_rotation = check_positive_int("data.matches_per_rotation", o.matches_per_rotation)
        self.batches_per_epoch = check_positive_int("data.batches_per_epoch", o.batches_per_epoch)
        self.n_val = check_positive_int("data.n_val", o.n_val)
        self.n_test = check_positive_int("data.n_test", o.n_test)
        self.eval_batch_size = check_positive_int("data.eval_batch_size", o.eval_batch_size)
        self.corrupt_fraction = check_range("data.corrupt_fraction", o.corrupt_fraction, 0.0, 1.0)
        self.corrupt_sigma = check_range("data.corrupt_sigma", o.corrupt_sigma, 0.0, float("inf"), low_open=True)
        self.corruption = self.check_corruption(o.corruption)
        self.severity = check_severity(o.severity)
        self.seed = int(o.seed)
        self.input_shape = (self.matches_per_rotation, 6)
        self._val: TensorDictDataset | None = None
        self._test: TensorDictDataset | None = None

    def _fixed_set(self, stream: int, n: int) -> TensorDictDataset:
        g = stream_generator(self.seed, stream)
        return TensorDictDataset(**make_wahba_problems(n, self.matches_per_rotation, self.phi_max, self.sigma, g))

    def setup(self, stage: str | None = None) -> None:
        if self._val is None:
            self._val = self._fixed_set(VAL_STREAM, self.n_val)
            self._test = self._fixed_set(TEST_STREAM, self.n_test)

    def _corrupted_test_set(self) -> TensorDictDataset:
        """The test problems, the last ``corrupt_fraction`` corrupted; ``sigma``: ``corrupt_sigma`` where
        the ``sigma`` type redrew the noise, the problem's own elsewhere."""
        t = self._test.tensors
        n = len(self._test)
        corrupted = torch.arange(n) >= n - round(self.corrupt_fraction * n)
        kinds = cycled_kinds(corrupted, len(self.corruption))
        redrawn = corrupted & torch.tensor([c == "sigma" for c in self.corruption])[kinds.clamp(min=0)]
        g = stream_generator(self.seed, CORRUPT_STREAM)
        u = t["input"][..., :3]
        noisy = u @ t["target"].mT + self.corrupt_sigma * torch.randn(u.shape, generator=g, dtype=u.dtype)
        x = torch.cat([u, torch.where(redrawn[:, None, None], noisy, t["input"][..., 3:])], -1)
        for k in torch.nonzero(corrupted & ~redrawn).flatten().tolist():
            name = self.corruption[int(kinds[k])]
            rng = sample_rng((self.seed, CORRUPT_STREAM), k)
            x[k] = torch.from_numpy(corrupt_points(x[k].numpy(), name, self.severity, rng))
        sigma = torch.where(redrawn, torch.full_like(t["sigma"], self.corrupt_sigma), t["sigma"])
        return TensorDictDataset(input=x, target=t["target"], sigma=sigma, corrupted=corrupted, corruption=kinds)

    def corruption_kinds(self) -> list[tuple[str, int]]:
        """``(name, severity)`` of each ``corruption`` type; ``sigma`` has no severity (its strength is
        ``corrupt_sigma``): 0."""
        return [(name, 0 if name == "sigma" else self.severity) for name in self.corruption]

    def test_dataloaders(self) -> dict[str, DataLoader]:
        """``{"test": ...}``, plus ``"test_corrupted"`` (flags in ``"corrupted"``, types in ``"corruption"``)
        when ``corrupt_fraction > 0``."""
        self.setup()
        loaders = {"test": self.test_dataloader()}
        if self.corrupt_fraction > 0:
            loaders["test_corrupted"] = DataLoader(self._corrupted_test_set(), batch_size=self.eval_batch_size)
        return loaders

    def ood_fit_dataloader(self) -> DataLoader:
        """The first epoch's training problems (epoch 0, rank 0: the training distribution), whatever the
        trainer's state."""
        return DataLoader(first_epoch(_EpochStream(self, TRAIN_STREAM)), batch_size=self.rotations_per_batch)

    def train_fingerprint(self) -> str:
        """Identifies the training stream: every option that shapes it and the seed."""
        return digest("synthetic", str(self.phi_max), str(self.sigma), str(self.rotations_per_batch),
                      str(self.matches_per_rotation), str(self.batches_per_epoch), str(self.seed))

    def train_dataloader(self) -> DataLoader:
        return DataLoader(_EpochStream(self, TRAIN_STREAM), batch_size=None)

    def val_dataloader(self) -> DataLoader:
        return DataLoader(self._val, batch_size=self.eval_batch_size, shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return DataLoader(self._test, batch_size=self.eval_batch_size, shuffle=False)
