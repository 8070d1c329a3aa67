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
