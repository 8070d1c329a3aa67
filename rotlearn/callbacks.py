"""Callbacks that every run uses."""
from __future__ import annotations

import csv
import os
import time
from pathlib import Path

import lightning as L


class EpochHistory(L.Callback):
    """Appends one CSV row per training epoch: epoch, seconds, and every epoch-level metric.

    A resumed run (``ckpt_path`` set) appends to the file; a fresh run starts it anew. Written by
    rank 0 only; ``scripts/results.py`` plots learning curves from it.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._t0 = 0.0
        self._columns: list[str] | None = None

    def on_fit_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.is_global_zero and trainer.ckpt_path is None and self.path.exists():
            self.path.unlink()

    def on_train_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._t0 = time.perf_counter()

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking or not trainer.is_global_zero:
            return
        row = {"epoch": trainer.current_epoch, "epoch_time_s": round(time.perf_counter() - self._t0, 4)}
        for key, value in sorted(trainer.callback_metrics.items()):
            if not key.endswith("_step"):
                row[key.removesuffix("_epoch")] = float(value)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        new = not self.path.exists()
        if self._columns is None:
            self._columns = list(row) if new else next(csv.reader(self.path.open()))
        with self.path.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self._columns, extrasaction="ignore")
            if new:
                writer.writeheader()
            writer.writerow(row)
