"""Batches that cannot poison training: nonfinite=error names the batch, nonfinite=skip skips and counts it,
and no optimiser step is ever taken with a NaN/Inf gradient."""
import copy
import math

import pytest
import torch
from omegaconf import open_dict

from rotlearn.guard import NonFiniteError
from rotlearn.train import train


def run(cfg_factory, what, at, mode="error", value="nan", epochs=2, batches=3):
    cfg = cfg_factory(["data.rotations_per_batch=4", "data.matches_per_rotation=8", "data.n_val=4", "data.n_test=4",
                       f"nonfinite={mode}"], epochs=epochs, batches=batches)
    with open_dict(cfg):
        cfg.callbacks.poison = {"_target_": "probes.Poison", "what": what, "at": at, "value": value}
    return train(cfg)


@pytest.mark.parametrize("what, value, message", [
    ("input", "nan", r"non-finite values \(input: 1 NaN, 0 Inf\) in training batch 1 of epoch 0 \(rank 0\)"),
    ("target", "inf", r"non-finite values \(target: 0 NaN, 1 Inf\) in training batch 1 of epoch 0"),
    ("output", "nan", r"non-finite network output \(A layer input is not finite.*\) in training batch 1 of epoch 0"),
    ("loss", "inf", r"non-finite loss \(inf\) in training batch 1 of epoch 0"),
    ("grad", "nan", r"non-finite gradient \(\d+ NaN/Inf entries\) in training batch 1 of epoch 0"),
])
def test_error_mode_names_the_batch(cfg_factory, what, value, message):
    with pytest.raises(NonFiniteError, match=message) as info:
        run(cfg_factory, what, [[0, 1]], value=value)
    assert "set nonfinite=skip" in str(info.value)


@pytest.mark.parametrize("what", ["input", "target", "output", "loss", "grad"])
def test_skip_mode_skips_and_counts(cfg_factory, what):
    metrics, objects = run(cfg_factory, what, [[0, 1], [1, 0], [1, 2]], mode="skip")
    assert metrics["train/skipped_batches"] == 3 and metrics["epochs"] == 2
    assert all(torch.isfinite(p).all() for p in objects["module"].parameters())
    assert math.isfinite(metrics["test/err_mean_deg"]) and math.isfinite(metrics["val/err_mean_deg"])


@pytest.mark.parametrize("what", ["input", "grad"])
def test_skipped_batches_never_update_the_weights(cfg_factory, what, monkeypatch):
    """Every batch poisoned: the weights and the optimiser state stay as initialised."""
    from rotlearn import train as train_mod

    built = {}
    original = train_mod.build_module

    def spy(*args, **kwargs):
        built["module"] = original(*args, **kwargs)
        built["initial"] = copy.deepcopy(built["module"].state_dict())
        return built["module"]

    monkeypatch.setattr(train_mod, "build_module", spy)
    metrics, objects = run(cfg_factory, what, [[e, b] for e in range(2) for b in range(3)], mode="skip")
    assert metrics["train/skipped_batches"] == 6
    state = objects["module"].state_dict()
    assert all(torch.equal(state[k], built["initial"][k]) for k in state)
    assert objects["trainer"].optimizers[0].state_dict()["state"] == {}
