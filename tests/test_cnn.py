"""The image-pair CNN (the paper, section VI-C): shapes, any image size, the paper's layer widths, model.norm."""
import pytest
import torch
from torch import nn

from rotlearn.models import MODELS, build_model
from rotlearn.models.cnn import CNN


@pytest.mark.parametrize("shape", [(6, 64, 64), (2, 64, 64), (6, 37, 53), (2, 16, 16)])
def test_output_shape_for_any_input_size(shape):
    net = CNN(out_dim=10, input_shape=shape, channels=(8, 8, 16, 16, 16, 16, 16), hidden=32)
    assert net(torch.randn(3, *shape)).shape == (3, 10)


def test_paper_architecture_at_224():
    net = build_model("cnn", out_dim=4, input_shape=(6, 224, 224), norm="none")
    assert not any(isinstance(m, (nn.BatchNorm2d, nn.GroupNorm)) for m in net.modules())
    convs = [m for m in net.modules() if isinstance(m, nn.Conv2d)]
    assert [c.out_channels for c in convs] == [64, 128, 256, 512, 1024, 1024, 1024]
    assert all(c.kernel_size == (3, 3) and c.stride == (2, 2) and c.padding == (1, 1) for c in convs)
    assert sum(isinstance(m, nn.PReLU) for m in net.modules()) == 8
    assert net.flat_dim == 1024 * 2 * 2  # 224 -> 112 -> 56 -> 28 -> 14 -> 7 -> 4 -> 2
    linears = [m for m in net.modules() if isinstance(m, nn.Linear)]
    assert [(l.in_features, l.out_features) for l in linears] == [(4096, 512), (512, 4)]


def test_size_64_flattens_to_one_pixel_and_trains():
    net = build_model("cnn", out_dim=6, input_shape=(2, 64, 64))
    assert net.flat_dim == 1024
    x = torch.randn(2, 2, 64, 64)
    net(x).square().sum().backward()
    assert all(p.grad is not None for p in net.parameters())


def test_registered_and_wrong_input_fails_clearly():
    assert "cnn" in MODELS.names()
    net = CNN(out_dim=4, input_shape=(6, 32, 32), channels=(4,) * 7, hidden=8)
    with pytest.raises(ValueError, match=r"expects \(B, 6, 32, 32\)"):
        net(torch.randn(2, 6, 64, 64))
    with pytest.raises(ValueError, match="input_shape"):
        CNN(out_dim=4, input_shape=(64, 6))


def test_kaiming_init_makes_the_output_depend_on_the_input():
    """PyTorch's default init leaves seven units' output almost constant across inputs (bias-dominated)."""
    x = torch.rand(16, 6, 64, 64)
    spread = {}
    for init in ("kaiming", "torch"):
        torch.manual_seed(0)
        net = CNN(out_dim=10, input_shape=(6, 64, 64), channels=(16, 32, 64, 128, 128, 128, 128), hidden=128, init=init,
                  norm="none")
        with torch.no_grad():
            spread[init] = net(x).std(0).mean().item()
    assert spread["kaiming"] > 100 * spread["torch"]
    with pytest.raises(ValueError, match="model.init='xavier' is not valid"):
        CNN(out_dim=4, input_shape=(6, 32, 32), init="xavier")


def test_dropout_zero_is_the_paper_network_and_range_is_checked():
    """dropout=0 adds no module (same state_dict, same outputs); dropout > 0 acts in training only."""
    shape, kw = (6, 32, 32), dict(channels=(4,) * 7, hidden=8, norm="none")
    x = torch.rand(4, *shape)
    torch.manual_seed(0)
    plain = CNN(out_dim=4, input_shape=shape, **kw)
    torch.manual_seed(0)
    zero = CNN(out_dim=4, input_shape=shape, dropout=0.0, **kw)
    torch.manual_seed(0)
    half = CNN(out_dim=4, input_shape=shape, dropout=0.5, **kw)
    assert list(zero.state_dict()) == list(plain.state_dict()) == list(half.state_dict())
    assert torch.equal(zero(x), plain(x))
    half.eval()
    assert torch.equal(half(x), plain(x))
    assert any(isinstance(m, nn.Dropout) and m.p == 0.5 for m in half.modules())
    for bad in (-0.1, 1.0):
        with pytest.raises(ValueError, match="model.dropout"):
            CNN(out_dim=4, input_shape=shape, dropout=bad, **kw)


@pytest.mark.parametrize("norm", ["batch", "group", "layer"])
def test_each_norm_builds_trains_and_is_deterministic_in_eval(norm):
    """Every model.norm option: the layer after each conv, any width, output shape, eval mode repeatable."""
    shape = (2, 64, 64)
    net = CNN(out_dim=10, input_shape=shape, channels=(8, 12, 16, 16, 16, 16, 16), hidden=16, norm=norm)
    kind = nn.BatchNorm2d if norm == "batch" else nn.GroupNorm
    assert sum(isinstance(m, kind) for m in net.features) == 7
    x = torch.rand(4, *shape)
    net(x).square().sum().backward()
    assert all(p.grad is not None for p in net.parameters())
    net.eval()
    with torch.no_grad():
        out = net(x)
        assert out.shape == (4, 10)
        assert torch.equal(net(x), out)
        assert torch.allclose(net(x[:1]), out[:1], atol=1e-5)  # one sample's output does not depend on the batch


def paper_network(out_dim: int, shape: tuple, channels: tuple, hidden: int) -> nn.Module:
    """The CNN as it was before model.norm: Conv2d + PReLU units, Kaiming init, the same module names."""
    net, layers, (c, h, w) = nn.Module(), [], shape
    for width in channels:
        layers += [nn.Conv2d(c, width, kernel_size=3, stride=2, padding=1), nn.PReLU()]
        c, h, w = width, (h - 1) // 2 + 1, (w - 1) // 2 + 1
    net.features = nn.Sequential(*layers, nn.Flatten())
    net.head = nn.Sequential(nn.Linear(c * h * w, hidden), nn.PReLU(), nn.Linear(hidden, out_dim))
    for m in net.modules():
        if isinstance(m, (nn.Conv2d, nn.Linear)):
            nn.init.kaiming_normal_(m.weight, a=0.25, nonlinearity="leaky_relu")
            nn.init.zeros_(m.bias)
    return net


def test_norm_none_is_the_paper_network_and_bad_norm_fails():
    """norm=none builds the paper's modules: same state_dict, same initial weights, same outputs."""
    shape, kw = (6, 32, 32), dict(channels=(4,) * 7, hidden=8)
    torch.manual_seed(0)
    paper = paper_network(4, shape, **kw)
    torch.manual_seed(0)
    none = CNN(out_dim=4, input_shape=shape, norm="none", **kw)
    assert [type(m) for m in none.features] == [nn.Conv2d, nn.PReLU] * 7 + [nn.Flatten]
    assert list(none.state_dict()) == list(paper.state_dict())
    assert all(torch.equal(a, b) for a, b in zip(none.state_dict().values(), paper.state_dict().values()))
    x = torch.rand(3, *shape)
    assert torch.equal(none(x), paper.head(paper.features(x)))
    with pytest.raises(ValueError, match="model.norm='instance' is not valid"):
        CNN(out_dim=4, input_shape=shape, norm="instance", **kw)


def test_batch_norm_is_the_default_and_takes_a_batch_of_one():
    """norm=batch (the default): a training batch of one (an epoch's last) uses the running statistics."""
    net = CNN(out_dim=4, input_shape=(2, 64, 64), channels=(8,) * 7, hidden=8)
    assert sum(isinstance(m, nn.BatchNorm2d) for m in net.features) == 7
    x = torch.rand(5, 2, 64, 64)
    net(x)  # a batch of five updates the running statistics
    state = {k: v.clone() for k, v in net.state_dict().items()}
    one = net(x[:1])
    assert all(torch.equal(v, net.state_dict()[k]) for k, v in state.items())  # not updated by the batch of one
    net.eval()
    assert torch.allclose(one, net(x[:1]), atol=1e-6)


def test_checkpoint_from_before_model_norm_loads_as_the_paper_network(tmp_path):
    """A checkpoint whose hyperparameters lack model.norm (written before the option, default now batch)
    was trained without normalisation layers: it loads as norm=none with its weights and outputs."""
    import lightning as L

    from rotlearn.module import RotationModule
    kwargs = dict(channels=[4] * 7, hidden=8, init="kaiming", dropout=0.0)
    torch.manual_seed(0)
    old = RotationModule(rep="A", model="cnn", model_kwargs={**kwargs, "norm": "none"}, input_shape=(2, 32, 32))
    trainer = L.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False)
    trainer.strategy.connect(old)
    path = tmp_path / "old.ckpt"
    trainer.save_checkpoint(path)
    ckpt = torch.load(path, weights_only=False)
    del ckpt["hyper_parameters"]["model_kwargs"]["norm"]
    torch.save(ckpt, path)
    loaded = RotationModule.load_from_checkpoint(path).eval()
    assert not any(isinstance(m, nn.BatchNorm2d) for m in loaded.modules())
    assert loaded.hparams.model_kwargs["norm"] == "none"
    x = torch.rand(3, 2, 32, 32)
    with torch.no_grad():
        assert torch.equal(loaded.net(x), old.eval().net(x))
    fresh = RotationModule(rep="A", model="cnn", model_kwargs=kwargs, input_shape=(2, 32, 32))
    assert any(isinstance(m, nn.BatchNorm2d) for m in fresh.modules())  # a new model gets the default, batch,
    assert fresh.hparams.model_kwargs["norm"] == "batch"  # and records it, so that its checkpoints load as batch
