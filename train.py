"""Train a rotation regressor: ``python train.py [overrides]`` (see README and conf/train.yaml)."""
import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig

import rotlearn.config_schema  # noqa: F401  (registers the config schema before @hydra.main composes)
from rotlearn.config_check import UnknownKeyError, check_cli_overrides
from rotlearn.sweep import run_recorded
from rotlearn.train import format_summary, train

CONF = Path(__file__).resolve().parent / "conf"


def run(cfg: DictConfig) -> float | None:
    """One training run; returns the ``optimized_metric`` (what a sweeper such as Optuna minimises)."""
    metrics, _ = train(cfg)
    print(format_summary(metrics))
    return metrics.get(cfg.get("optimized_metric"))


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> float | None:
    # A failing job leaves error.txt and metrics.json (status invalid_config or failed; beside a finished
    # run, failed_<time>.json); inside a multirun it returns the worst value and the sweep goes on (rotlearn/sweep.py).
    return run_recorded(cfg, run)


if __name__ == "__main__":
    try:
        check_cli_overrides(sys.argv[1:], CONF, "train")
    except UnknownKeyError as error:
        sys.exit(f"Error in the command line: {error}")
    main()
