"""Train a rotation regressor: ``python train.py [overrides]`` (see README and conf/train.yaml)."""
import hydra
from omegaconf import DictConfig

from rotlearn.train import format_summary, train


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> float | None:
    metrics, _ = train(cfg)
    print(format_summary(metrics))
    return metrics.get(cfg.get("optimized_metric"))


if __name__ == "__main__":
    main()
