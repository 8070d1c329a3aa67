"""Evaluate a checkpoint, with OOD rejection: ``python eval.py ckpt_path=PATH [overrides]`` (see conf/eval.yaml)."""
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

import rotlearn.config_schema  # noqa: F401  (registers the config schema before @hydra.main composes)
from rotlearn.config_check import UnknownKeyError, check_cli_overrides
from rotlearn.evaluate import evaluate, training_run_config
from rotlearn.sweep import run_recorded

CONF = Path(__file__).resolve().parent / "conf"


def choose_training_data(argv: list[str]) -> list[str]:
    """Without ``data=...`` on the command line, select the data module the checkpoint was trained on."""
    if any(a.startswith("data=") for a in argv):
        return argv
    ckpt = next((a.split("=", 1)[1] for a in argv if a.startswith("ckpt_path=")), None)
    train_cfg = training_run_config(ckpt) if ckpt else None
    if train_cfg is not None and "data" in train_cfg:
        return argv + [f"data={train_cfg.data.name}"]
    return argv


def run(cfg: DictConfig) -> None:
    """One evaluation; prints the split metrics and the run directory."""
    metrics = evaluate(cfg, user_overrides=list(HydraConfig.get().overrides.task))
    for key, value in metrics.items():
        if "/" in key and not key.startswith("ood/"):
            print(f"{key:45s} {value:.4f}" if isinstance(value, float) else f"{key:45s} {value}")
    print(f"run directory: {cfg.paths.output_dir}")


@hydra.main(version_base="1.3", config_path="conf", config_name="eval")
def main(cfg: DictConfig) -> None:
    # A failing evaluation leaves error.txt and metrics.json (status invalid_config or failed), as a training run.
    run_recorded(cfg, run)


if __name__ == "__main__":
    sys.argv = [sys.argv[0]] + choose_training_data(sys.argv[1:])
    try:
        check_cli_overrides(sys.argv[1:], CONF, "eval")
    except UnknownKeyError as error:
        sys.exit(f"Error in the command line: {error}")
    main()
