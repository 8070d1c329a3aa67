"""Callbacks that tests pass on the command line (``+callbacks.x={_target_:probes.X,...}``, PYTHONPATH=tests)."""
from pathlib import Path

import lightning as L
import torch


class RecordTrainTargets(L.Callback):
    """Saves the target rotations of every training batch this rank saw to ``<prefix><rank>.pt``."""

    def __init__(self, prefix: str):
        self.prefix, self.seen = prefix, []

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        self.seen.append((trainer.current_epoch, batch["target"].detach().cpu().clone()))

    def on_train_end(self, trainer, pl_module):
        torch.save(self.seen, Path(f"{self.prefix}{trainer.global_rank}.pt"))


class Poison(L.Callback):
    """Makes chosen training batches non-finite: ``what`` is input, target (a NaN/Inf entry written
    into the batch), output (the network's), loss or grad (of the first parameter).

    ``at``: ``[[epoch, batch], ...]``; ``value``: ``nan`` or ``inf``; ``rank``: only on this rank (None: all).
    """

    def __init__(self, what: str, at: list, value: str = "nan", rank: int | None = None):
        self.what, self.at, self.value, self.rank = what, {tuple(a) for a in at}, float(value), rank
        self._handle = None

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        if (trainer.current_epoch, batch_idx) not in self.at or self.rank not in (None, trainer.global_rank):
            return
        bad = self.value
        if self.what in ("input", "target"):
            batch[self.what].view(-1)[0] = bad
        elif self.what == "output":
            self._handle = pl_module.net.register_forward_hook(lambda m, i, out: out * bad)
        elif self.what == "loss":
            original = pl_module.loss_fn
            pl_module.loss_fn = lambda pred, target: original(pred, target) * bad
            self._handle = _Restore(pl_module, "loss_fn", original)
        elif self.what == "grad":
            self._handle = next(pl_module.parameters()).register_hook(lambda g: g * bad)
        else:
            raise ValueError(f"what={self.what!r}")

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
        if self._handle is not None:
            self._handle.remove()
            self._handle = None


class _Restore:
    """A handle whose ``remove()`` puts an attribute back."""

    def __init__(self, obj, name, value):
        self.obj, self.name, self.value = obj, name, value

    def remove(self):
        setattr(self.obj, self.name, self.value)
