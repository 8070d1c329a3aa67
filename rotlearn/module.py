"""The LightningModule where a representation, a network and a loss meet."""
from __future__ import annotations

from typing import Any

import lightning as L
import torch

from rotlearn.losses import build_loss
from rotlearn.models import build_model
from rotlearn.predictions import RotationPrediction
from rotlearn.representations import build_representation
from rotlearn.so3 import angular_distance_deg

OPTIMIZERS = {"adam": torch.optim.Adam, "adamw": torch.optim.AdamW, "sgd": torch.optim.SGD}


def error_summary(err_deg: torch.Tensor, prefix: str) -> dict[str, float]:
    """(N,) per-sample errors in degrees -> mean, median, 10th and 90th percentiles under ``prefix``."""
    e = err_deg.double()
    q = torch.quantile(e, torch.tensor([0.1, 0.5, 0.9], dtype=e.dtype))
    return {f"{prefix}/err_mean_deg": e.mean().item(), f"{prefix}/err_median_deg": q[1].item(),
            f"{prefix}/err_p10_deg": q[0].item(), f"{prefix}/err_p90_deg": q[2].item()}


def dedupe_by_index(outputs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Per-sample outputs gathered from all ranks -> each dataset sample once, in dataset order.

    ``outputs["index"]`` (N,) is the dataset index of each row (``TensorDictDataset`` items carry it);
    rows with a repeated index (the padding of ``DistributedSampler``) are dropped.
    """
    index = outputs["index"].long()
    order = torch.argsort(index, stable=True)
    keep = torch.ones_like(order, dtype=torch.bool)
    keep[1:] = index[order][1:] != index[order][:-1]
    rows = order[keep]
    return {k: v[rows] for k, v in outputs.items()}


class RotationModule(L.LightningModule):
    """Trains network ``model`` to output representation ``rep`` of the target rotation under ``loss``.

    All constructor arguments are plain values (names and keyword dicts), saved as hyperparameters,
    so ``RotationModule.load_from_checkpoint(path)`` rebuilds the model without Hydra.

    Args:
        rep, rep_kwargs: a ``rep`` option (quat, 6D, A, svd9, rotvec, euler) and its options.
        model, model_kwargs: a ``model`` option (pointnet, cnn) and its options.
        input_shape: the shape of one input sample (from the data module).
        loss, loss_kwargs: a ``loss`` option (chordal, quat, angular).
        optimizer, lr, weight_decay: the optimiser (adam, adamw, sgd).
    """

    def __init__(self, rep: str = "A", rep_kwargs: dict | None = None, model: str = "pointnet",
                 model_kwargs: dict | None = None, input_shape: tuple[int, ...] = (100, 6), loss: str = "chordal",
                 loss_kwargs: dict | None = None, optimizer: str = "adam", lr: float = 5e-4, weight_decay: float = 0.0):
        super().__init__()
        if optimizer not in OPTIMIZERS:
            raise ValueError(f"optim.name={optimizer!r} is not valid; allowed: {', '.join(OPTIMIZERS)}")
        if not lr > 0:
            raise ValueError(f"optim.lr must be > 0, got {lr}")
        self.save_hyperparameters()
        self.rep = build_representation(rep, **(rep_kwargs or {}))
        self.loss_fn = build_loss(loss, **(loss_kwargs or {}))
        if self.loss_fn.needs_belief and not self.rep.has_belief:
            raise ValueError(f"loss {loss!r} needs a representation with a belief (rep=A), got rep={rep!r}")
        self.net = build_model(model, out_dim=self.rep.n_params, input_shape=tuple(input_shape), **(model_kwargs or {}))
        self._eval_outputs: dict[str, list[dict[str, torch.Tensor]]] = {}
        #: Per-sample outputs of the last test epoch: ``err_deg`` (N,), ``params`` (N, n_params), ...
        self.test_outputs: dict[str, torch.Tensor] = {}

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, *input_shape) -> (B, n_params) representation parameters."""
        return self.net(x)

    def predict_rotation(self, x: torch.Tensor) -> RotationPrediction:
        """(B, *input_shape) -> the prediction (``.rotmat``, ``.unitquat``, ``.params``)."""
        return RotationPrediction(self.rep, self(x))

    def _step(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, RotationPrediction]:
        pred = self.predict_rotation(batch["input"])
        loss = self.loss_fn(pred, batch["target"])
        err = angular_distance_deg(pred.rotmat.detach(), batch["target"])
        return loss, err, pred

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        guard = getattr(self, "nonfinite_guard", None)  # rotlearn.guard.NonFiniteGuard: raises or skips
        if guard is not None and guard.check_batch(self, batch, batch_idx):
            return guard.skipped_loss(self)
        try:
            loss, err, _ = self._step(batch)
        except ValueError as error:
            if guard is None or not guard.check_error(self, error, batch_idx):
                raise
            return guard.skipped_loss(self)
        loss = loss.mean()
        if guard is not None and guard.check_loss(self, loss, batch_idx):
            return guard.skipped_loss(self)
        self._log_train(loss, err.mean(), len(err))
        return loss

    def _log_train(self, loss: torch.Tensor, err_mean: torch.Tensor, n: int) -> None:
        sync = self.trainer.world_size > 1  # epoch averages over all ranks' batches
        self.log("train/loss", loss, on_step=True, on_epoch=True, prog_bar=True, batch_size=n, sync_dist=sync)
        self.log("train/err_mean_deg", err_mean, on_step=False, on_epoch=True, prog_bar=True, batch_size=n,
                 sync_dist=sync)

    def log_skipped(self) -> None:
        """A batch skipped by the non-finite guard under DDP: the same logging calls, weight 0."""
        zero = torch.zeros((), device=self.device)
        self._log_train(zero, zero, 0)

    def _eval_step(self, stage: str, batch: dict[str, torch.Tensor]) -> None:
        loss, err, pred = self._step(batch)
        out = {"loss": loss.detach(), "err_deg": err, "params": pred.params.detach()}
        for key in ("corrupted", "sigma", "index"):
            if key in batch:
                out[key] = batch[key]
        self._eval_outputs.setdefault(stage, []).append(out)

    def _eval_epoch_end(self, stage: str) -> dict[str, torch.Tensor]:
        outs = self._eval_outputs.pop(stage, [])
        if not outs:
            return {}
        merged = {k: torch.cat([o[k] for o in outs]) for k in outs[0]}
        if self.trainer.world_size > 1:
            merged = {k: self.all_gather(v).flatten(0, 1) for k, v in merged.items()}
            if "index" in merged:  # DistributedSampler pads shards with repeated samples: keep each once
                merged = dedupe_by_index(merged)
        metrics = {f"{stage}/loss": merged["loss"].double().mean().item(), **error_summary(merged["err_deg"], stage)}
        for name, value in metrics.items():
            self.log(name, value, prog_bar=name.endswith("err_mean_deg"), rank_zero_only=True)
        return merged

    def validation_step(self, batch, batch_idx):
        self._eval_step("val", batch)

    def on_validation_epoch_end(self):
        self._eval_epoch_end("val")

    def test_step(self, batch, batch_idx):
        self._eval_step("test", batch)

    def on_test_epoch_end(self):
        self.test_outputs = {k: v.cpu() for k, v in self._eval_epoch_end("test").items()}

    def configure_optimizers(self) -> torch.optim.Optimizer:
        hp = self.hparams
        kwargs = {"lr": hp.lr, "weight_decay": hp.weight_decay}
        if hp.optimizer in ("adam", "adamw"):
            kwargs["fused"] = True  # one fused kernel for all parameters (CPU and CUDA); same update as the loop
        return OPTIMIZERS[hp.optimizer](self.parameters(), **kwargs)

