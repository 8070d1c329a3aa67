"""Config composition, the registries behind each group, and bad input."""
import subprocess
import sys
from pathlib import Path

import pytest
from hydra.errors import ConfigCompositionException
from omegaconf.errors import ConfigAttributeError, ConfigKeyError

from conftest import CONF, REPO, compose_config
from rotlearn import REPRESENTATIONS
from rotlearn.data import DATAMODULES
from rotlearn.losses import LOSSES
from rotlearn.models import MODELS
from rotlearn.train import train

GROUP_REGISTRIES = {"rep": REPRESENTATIONS, "data": DATAMODULES, "loss": LOSSES, "model": MODELS}


def options(group: str) -> set[str]:
    return {p.stem for p in (CONF / group).glob("*.yaml")}


@pytest.mark.parametrize("group", sorted(GROUP_REGISTRIES))
def test_config_files_and_registry_names_are_the_same_set(group):
    assert options(group) == set(GROUP_REGISTRIES[group].names())
    for name in options(group):
        assert compose_config([f"{group}={name}"])[group].name == name


@pytest.mark.parametrize("group", ["rep", "loss", "trainer", "logger", "ood", "debug", "experiment"])
def test_every_option_composes(group):
    for name in options(group):
        compose_config([f"{group}={name}"])


def test_default_config_is_A_on_synthetic():
    cfg = compose_config()
    assert (cfg.rep.name, cfg.data.name, cfg.model.name, cfg.loss.name) == ("A", "synthetic", "pointnet", "chordal")


def test_experiments_express_the_papers_studies():
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        fig3 = compose("train", overrides=["experiment=wahba_fig3"], return_hydra_config=True)
        fig4 = compose("train", overrides=["experiment=wahba_fig4"], return_hydra_config=True)
    assert fig3.hydra.sweeper.params == {"rep": "quat,6D,A", "seed": "range(25)"}
    assert list(fig3.optim.lr_range) == [1e-4, 1e-3] and fig3.trainer.max_epochs == 250 and fig3.data.phi_max == 180
    assert fig4.hydra.sweeper.params["data.phi_max"] == "10,100,180"


def test_unknown_option_lists_the_available_ones():
    with pytest.raises(ConfigCompositionException, match="Could not find 'rep/B'"):
        compose_config(["rep=B"])


def test_misspelt_key_is_rejected():
    with pytest.raises((ConfigCompositionException, ConfigKeyError, ConfigAttributeError), match="lrr"):
        compose_config(["optim.lrr=1e-3"])
    with pytest.raises(ConfigCompositionException, match="limit_train_batchs"):
        compose_config(["trainer.limit_train_batchs=2"])


def test_every_trainer_argument_is_overridable():
    cfg = compose_config(["trainer.limit_train_batches=3", "trainer.gradient_clip_val=1.0", "trainer.devices=1"])
    assert cfg.trainer.limit_train_batches == 3 and cfg.trainer.gradient_clip_val == 1.0


@pytest.mark.parametrize(
    "override, message",
    [
        ("data.sigma=-0.1", "data.sigma must be in \\[0.0, inf\\], got -0.1"),
        ("data.phi_max=0", "data.phi_max must be in \\(0.0, 180.0\\], got 0"),
        ("data.phi_max=181", "data.phi_max must be in \\(0.0, 180.0\\], got 181"),
        ("data.rotations_per_batch=0", "data.rotations_per_batch must be a positive integer, got 0"),
        ("data.matches_per_rotation=-5", "data.matches_per_rotation must be a positive integer, got -5"),
        ("optim.lr=0", "optim.lr must be > 0, got 0"),
        ("optim.lr=-1e-3", "optim.lr must be > 0"),
        ("optim.lr_range=[1e-3,1e-4]", "optim.lr_range must be \\[lo, hi\\]"),
        ("optim.name=rmsprop", "optim.name='rmsprop' is not valid; allowed: adam, adamw, sgd"),
        ("rep.solver=qr", "rep.solver='qr' is not valid"),
        ("seed=-1", "seed must be a non-negative integer"),
    ],
)
def test_invalid_values_fail_before_training_naming_the_key(cfg_factory, override, message):
    cfg = cfg_factory([override])
    with pytest.raises(ValueError, match=message):
        train(cfg)
    assert not (Path(cfg.paths.output_dir) / "checkpoints").exists()


def test_command_line_bad_value_exits_with_the_message(tmp_path):
    proc = subprocess.run(
        [sys.executable, "train.py", "data.sigma=-1", f"hydra.run.dir={tmp_path}"],
        cwd=REPO, capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode != 0
    assert "data.sigma must be in [0.0, inf], got -1" in proc.stderr


def test_registry_entry_rejects_an_option_it_does_not_take():
    """An option that reaches a registry entry it does not belong to (e.g. from an experiment file) is named."""
    from rotlearn.ood.methods import OOD_METHODS
    from rotlearn.representations import REPRESENTATIONS

    with pytest.raises(TypeError, match=r"OOD method 'dt' has no option 'ae'; its options: none"):
        OOD_METHODS.build("dt", ae={"epochs": 3})
    with pytest.raises(TypeError, match=r"representation 'A' has no option 'solvr'; its options: solver, gap_eps_rel"):
        REPRESENTATIONS.build("A", solvr="eigh")
    assert REPRESENTATIONS.build("A", solver="eigh").solver == "eigh"
