"""Predictions for new image pairs: ``python predict.py ckpt_path=PATH input=<folder | manifest.csv | inputs.npy>
out=predictions.csv [ood=auto|none|dt|entropy|swap|any] [batch_size=64] [device=auto]`` (see conf/predict.yaml;
columns and conventions: docs/interface.md#predictions)."""
import sys
from pathlib import Path

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

CONFIG = OmegaConf.load(Path(__file__).resolve().parent / "conf" / "predict.yaml")
# The config is stored rather than read from conf/, where `ood` is a config group: here it is a plain key.
ConfigStore.instance().store(name="predict", node=CONFIG)


def check_keys(argv: list[str]) -> None:
    """Exit with the valid keys if an override names a key conf/predict.yaml does not have."""
    valid = [k for k in CONFIG if k not in ("defaults", "hydra")]
    for arg in argv:
        key = arg.split("=", 1)[0]
        if "=" in arg and not key.startswith("hydra") and key not in valid:
            sys.exit(f"Error in the command line: unknown key {key!r} in {arg!r}; valid keys: {', '.join(valid)}")


@hydra.main(version_base="1.3", config_path=None, config_name="predict")
def main(cfg: DictConfig) -> None:
    from rotlearn.data.images import DataFormatError
    from rotlearn.predict import PredictError, predict_command

    missing = [key for key in ("ckpt_path", "input") if OmegaConf.is_missing(cfg, key)]
    if missing:
        sys.exit(f"Error: {' and '.join(missing)} must be given, e.g. predict.py ckpt_path=<run>/checkpoints/last.ckpt "
                 "input=<folder | manifest.csv | inputs.npy> out=predictions.csv")
    try:
        out = predict_command(str(cfg.ckpt_path), str(cfg.input), str(cfg.out), ood=str(cfg.ood),
                              batch_size=cfg.batch_size, device=str(cfg.device),
                              thresholds=None if cfg.thresholds is None else str(cfg.thresholds))
    except (PredictError, DataFormatError) as error:
        sys.exit(f"Error: {error}")
    print(f"predictions: {out}")


if __name__ == "__main__":
    check_keys(sys.argv[1:])
    main()
