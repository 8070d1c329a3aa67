"""Shared fixtures: configs composed with Hydra's compose API and shrunk for fast CPU runs."""
from __future__ import annotations

import os
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig, open_dict

REPO = Path(__file__).resolve().parents[1]
CONF = REPO / "conf"


def find_shapenet() -> Path:
    """The real ShapeNet airplane benchmark: $ROTLEARN_SHAPENET, else ``shared/data/shapenet_airplane``
    beside the checkout or above it, else the development machine's ``/work/shared``."""
    if os.environ.get("ROTLEARN_SHAPENET"):
        return Path(os.environ["ROTLEARN_SHAPENET"])
    candidates = [p / "shared" / "data" / "shapenet_airplane" for p in REPO.parents]
    candidates.append(Path("/work/shared/data/shapenet_airplane"))
    return next((c for c in candidates if (c / "points").is_dir()), candidates[0])


SHAPENET = find_shapenet()


def compose_config(overrides: list[str] | None = None, config_name: str = "train") -> DictConfig:
    """The config ``python train.py <overrides>`` would run (without Hydra's runtime keys)."""
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name=config_name, overrides=overrides or [])


def shrink(cfg: DictConfig, out_dir: Path, epochs: int = 1, batches: int = 2) -> DictConfig:
    """Make ``cfg`` tiny: CPU, a few batches, no logger or progress bar, output under ``out_dir``."""
    with open_dict(cfg):
        cfg.paths.output_dir = str(out_dir)
        cfg.trainer.accelerator = "cpu"
        cfg.trainer.devices = 1
        cfg.trainer.max_epochs = epochs
        cfg.trainer.limit_train_batches = batches
        cfg.trainer.limit_val_batches = 1
        cfg.trainer.limit_test_batches = 1
        cfg.trainer.enable_progress_bar = False
        cfg.trainer.enable_model_summary = False
        cfg.logger = None
    return cfg


@pytest.fixture
def cfg_factory(tmp_path):
    """``cfg_factory(overrides, **shrink_kwargs)`` -> a tiny config writing under a fresh tmp dir."""
    counter = iter(range(1000))

    def make(overrides: list[str] | None = None, **kwargs) -> DictConfig:
        return shrink(compose_config(overrides), tmp_path / f"run{next(counter)}", **kwargs)

    return make
