"""ood=swap (frame-swap test-time augmentation) on stub pair models whose answers are known by hand."""

import pytest
import torch

from rotlearn import build_representation
from rotlearn.ood import build_ood_method
from rotlearn.ood.augmentation import swap_frames


class StubPairModel:
    """A rotvec model of (B, 2, H, W) pairs: the rotation about z by ``f(mean frame 1, mean frame 2)`` rad."""

    def __init__(self, f):
        self.rep, self.f = build_representation("rotvec"), f

    def __call__(self, x):
        angle = self.f(x[:, 0].mean((1, 2)), x[:, 1].mean((1, 2)))
        return torch.stack([torch.zeros_like(angle), torch.zeros_like(angle), angle], -1)


def pairs():
    g = torch.Generator().manual_seed(0)
    return {"input": torch.rand(6, 2, 8, 8, generator=g, dtype=torch.float64)}


def test_swap_frames_exchanges_the_channel_halves():
    x = torch.arange(2 * 6 * 2 * 2.0).reshape(2, 6, 2, 2)
    assert torch.equal(swap_frames(x)[:, :3], x[:, 3:]) and torch.equal(swap_frames(swap_frames(x)), x)


def test_a_model_that_sees_the_order_scores_zero_and_one_that_does_not_twice_its_angle():
    """Catches a missing transpose (R_21 against R_12, not R_12^T) and an unswapped second pass."""
    method = build_ood_method("swap")
    batch = pairs()
    consistent = StubPairModel(lambda a, b: a - b)  # swapped: the opposite angle, the inverse rotation
    assert method.score(consistent, batch, consistent(batch["input"])).abs().max() < 1e-6
    blind = StubPairModel(lambda a, b: 0.1 * (a + b))  # the same rotation both ways: off by twice the angle
    a, b = batch["input"][:, 0].mean((1, 2)), batch["input"][:, 1].mean((1, 2))
    expected = torch.rad2deg(2 * 0.1 * (a + b))
    assert method.score(blind, batch, blind(batch["input"])) == pytest.approx(expected.tolist(), abs=1e-6)


def test_swap_needs_image_pairs():
    class Data:
        name, input_shape = "synthetic", (100, 3)

    with pytest.raises(ValueError, match="ood=swap needs image pairs"):
        build_ood_method("swap").check_compatible(None, Data())


def test_ood_all_with_methods_runs_only_those_and_each_must_apply():
    from types import SimpleNamespace

    from rotlearn.errors import UnknownNameError
    from rotlearn.evaluate import build_ood_methods

    module = torch.nn.Linear(1, 10)
    module.rep = build_representation("A")
    pairs_data = SimpleNamespace(name="kitti", input_shape=(6, 16, 16))
    points = SimpleNamespace(name="synthetic", input_shape=(100, 3))
    chosen = build_ood_methods({"name": "all", "methods": ["swap", "dt"], "dt": {"q": 0.5}}, module, pairs_data)
    assert [(m.name, q) for m, q in chosen] == [("dt", [0.5]), ("swap", [0.75])]
    everything = {m.name for m, _ in build_ood_methods({"name": "all", "ae": {"widths": [4]}}, module, pairs_data)}
    assert {"dt", "entropy", "dt_band", "sharpness", "swap", "ae"} <= everything
    with pytest.raises(ValueError, match="ood=swap needs image pairs"):
        build_ood_methods({"name": "all", "methods": ["dt", "swap"]}, module, points)
    with pytest.raises(UnknownNameError, match="unknown OOD method 'dtt'"):
        build_ood_methods({"name": "all", "methods": ["dtt"]}, module, points)
