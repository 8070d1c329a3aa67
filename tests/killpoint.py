"""A callback for kill-and-resume tests: at a given training batch, announce it in a file and hang."""
import time
from pathlib import Path

import lightning as L


class HangAt(L.Callback):
    """At batch ``batch`` of epoch ``epoch``, write ``marker`` and sleep (the test then sends SIGKILL)."""

    def __init__(self, epoch: int, batch: int, marker: str):
        self.epoch, self.batch, self.marker = epoch, batch, Path(marker)

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        if trainer.current_epoch == self.epoch and batch_idx == self.batch:
            self.marker.write_text(f"epoch {self.epoch} batch {self.batch}\n")
            time.sleep(600)
