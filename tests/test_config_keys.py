"""Misspelt config keys on the command line are rejected with the valid keys listed."""
import subprocess
import sys

import pytest

from conftest import CONF, REPO
from rotlearn.config_check import UnknownKeyError, check_cli_overrides


def check(*argv):
    check_cli_overrides(list(argv), CONF, "train")


@pytest.mark.parametrize("argv, expected", [
    (["optim.lrr=1e-3"], ["unknown config key 'optim.lrr'", "Did you mean 'optim.lr'?",
                          "Valid keys of optim: lr, lr_range, name, weight_decay."]),
    (["data.sigmaa=0.1"], ["unknown config key 'data.sigmaa'", "Did you mean 'data.sigma'?", "phi_max",
                           "rotations_per_batch"]),
    (["trainer.limit_train_batchs=2"], ["Did you mean 'trainer.limit_train_batches'", "max_epochs"]),
    (["data=kitti", "data.phi_max=10"], ["data has no key 'phi_max'", "test_seq, train_seqs"]),
    (["-m", "rep=quat,6D", "seed=0,1", "optim.lrr=1e-3,1e-4"], ["optim.lrr"]),
    (["sed=1"], ["the top level has no key 'sed'", "Did you mean 'seed'?"]),
])
def test_unknown_keys_are_rejected_with_the_valid_ones(argv, expected):
    with pytest.raises(UnknownKeyError) as info:
        check(*argv)
    for text in expected:
        assert text in str(info.value)
    assert f"in the override {argv[-1]!r}" in str(info.value)


@pytest.mark.parametrize("argv", [
    ["optim.lr=1e-3", "data.sigma=0.1", "trainer.limit_train_batches=2", "seed=3"],
    ["data=kitti", "data.root=/x", "data.test_seq=02"],
    ["-m", "rep=quat,6D,A", "seed=range(3)", "optim.lr=1e-3,1e-4"],
    ["+optim.momentum=0.9", "hydra.run.dir=/tmp/x", "hydra/launcher=joblib", "hparams_search=optuna_lr"],
    ["experiment=wahba_fig3", "data.phi_max=10"],
    ["rep=B"],  # a bad group option is Hydra's to report (with its options listed)
])
def test_valid_overrides_pass(argv):
    check(*argv)


def test_train_py_exits_with_the_message():
    proc = subprocess.run([sys.executable, "train.py", "optim.lrr=1e-3"], cwd=REPO, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 1
    assert "unknown config key 'optim.lrr'" in proc.stderr and "lr, lr_range, name, weight_decay" in proc.stderr
