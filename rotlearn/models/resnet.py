"""``model=resnet``: a torchvision ResNet-18/34/50 trunk and a two-layer head, for single images and image pairs.

Conventions (docs/models.md):

- Input (B, C, H, W). C = 1 or 3 is one grey or colour image; C = 2 or 6 is a pair of them stacked on the
  channel axis, frame 1 on channels ``[:c]`` (the image data modules' layout). The channel count alone tells
  them apart: a frame always has c = 1 or 3 channels. A pair's frames go through the same trunk and their
  features are concatenated, frame 1 first, as the paper's pair CNN joins its frames before the head.
- The inputs arrive normalised as (x / 255 - input_mean) / input_std with the data's scalar mean and std; a
  fixed per-channel affine map inside the model turns that into ImageNet's per-channel normalisation, so the
  trunk always sees frames as torchvision's pretrained weights expect them (grey frames: ImageNet's mean and
  std averaged over R, G, B).
- Grey frames (c = 1): the first conv has one input channel; pretrained weights get the sum of their R, G
  and B filters, which is the pretrained conv applied to the grey frame copied into R, G and B (the usual
  adaptation; averaging instead would scale its response by 1/3, which the pretrained BatchNorm after it does
  not expect).
"""
from __future__ import annotations

import pickle
from pathlib import Path
from typing import Mapping, Sequence

import torch
from torch import nn
from torchvision.models import resnet as tv

from rotlearn.config_schema import ResNetConfig
from rotlearn.models.cnn import BatchNorm
from rotlearn.models.registry import MODELS

#: ``model.depth`` -> (torchvision's constructor, its ImageNet weights).
DEPTHS = {
    18: (tv.resnet18, tv.ResNet18_Weights.IMAGENET1K_V1),
    34: (tv.resnet34, tv.ResNet34_Weights.IMAGENET1K_V1),
    50: (tv.resnet50, tv.ResNet50_Weights.IMAGENET1K_V1),
}
#: Channels of one frame: grey or colour.
FRAME_CHANNELS = (1, 3)


def imagenet_file(depth: int) -> Path:
    """Where torchvision's ImageNet weights of ResNet-``depth`` are cached: ``<torch.hub.get_dir()>/checkpoints/<file>``
    (``TORCH_HOME``, by default ~/.cache/torch), the path ``load_state_dict_from_url`` reads and writes."""
    url = DEPTHS[depth][1].url
    return Path(torch.hub.get_dir()) / "checkpoints" / url.rsplit("/", 1)[-1]


def load_imagenet(depth: int) -> dict[str, torch.Tensor]:
    """The ImageNet state dict of torchvision's ResNet-``depth``, read from the cache only (never downloaded:
    a missing file is a FileNotFoundError naming the file, the folder and where to get it)."""
    path = imagenet_file(depth)
    if not path.is_file():
        raise FileNotFoundError(
            f"model.weights=imagenet needs torchvision's {DEPTHS[depth][1]} file {path.name} in {path.parent} "
            f"(torch.hub's cache; set TORCH_HOME to use another); rotlearn does not download it: fetch "
            f"{DEPTHS[depth][1].url} and put it there")
    return torch.load(path, map_location="cpu", weights_only=True)


def load_state_file(path: str) -> dict[str, torch.Tensor]:
    """A state dict saved with ``torch.save`` (``model.weights=PATH``)."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError) as error:
        raise ValueError(f"model.weights={path!r} is not a state dict torch.load can read: {error}") from error
    if not isinstance(state, Mapping) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError(f"model.weights={path!r} is not a state dict (a mapping of names to tensors)")
    return dict(state)


def load_exactly(module: nn.Module, state: Mapping[str, torch.Tensor], source: str) -> None:
    """``module.load_state_dict(state)`` that fails first, with a ValueError naming ``source``, on any key
    missing, unexpected or of another shape."""
    own = module.state_dict()
    problems = {
        "missing keys": sorted(own.keys() - state.keys()),
        "unexpected keys": sorted(state.keys() - own.keys()),
        "keys of another shape": sorted(k for k in own.keys() & state.keys() if own[k].shape != state[k].shape),
    }
    found = [f"{len(keys)} {what} ({', '.join(keys[:4])}{', ...' if len(keys) > 4 else ''})"
             for what, keys in problems.items() if keys]
    if found:
        raise ValueError(f"{source} does not fit this network: {'; '.join(found)}")
    module.load_state_dict(state)


@MODELS.register("resnet")
class ResNet(nn.Module):
    """Affine input map, torchvision ResNet trunk without its classifier (per frame), Linear-hidden, ReLU, Linear-out.

    Input: (B, C, H, W), C = c (one image) or 2c (a pair, frame 1 on channels ``[:c]``), c = 1 or 3; any
    H, W of at least 1 (the trunk ends in global average pooling; a 32 px frame reaches it as 1 x 1).
    Output: (B, out_dim).

    Args:
        out_dim: outputs (the representation's number of parameters).
        input_shape: (C, H, W) of one sample, from the data module.
        depth: 18, 34 or 50 (trunk features: 512, 512, 2048 per frame).
        weights: ``none`` (torchvision's random init), ``imagenet`` (torchvision's IMAGENET1K_V1 weights,
            read from torch.hub's cache), or the path of a state dict file: one of this network (keys
            ``trunk.*`` and ``head.*``, loaded whole) or of a torchvision ResNet (its classifier ``fc.*``
            dropped, loaded into the trunk as the ImageNet weights are).
        freeze_bn: the trunk's BatchNorm layers stay in eval mode (running statistics, not updated) and
            their affine parameters are frozen, also while training; meant for pretrained weights.
        hidden: the head's hidden width.
        input_mean, input_std: the normalisation the inputs arrive in, (x / 255 - input_mean) / input_std
            (the data's ``data.mean``, ``data.std``).
    """

    def __init__(self, out_dim: int, input_shape: Sequence[int], depth: int = ResNetConfig.depth,
                 weights: str = ResNetConfig.weights, freeze_bn: bool = ResNetConfig.freeze_bn,
                 hidden: int = ResNetConfig.hidden, input_mean: float = ResNetConfig.input_mean,
                 input_std: float = ResNetConfig.input_std):
        super().__init__()
        input_shape = tuple(int(v) for v in input_shape)
        if len(input_shape) != 3 or min(input_shape) <= 0 or input_shape[0] not in (1, 2, 3, 6):
            raise ValueError(f"model=resnet needs image input (C, H, W) with C = 1 or 3 (a grey or colour image) "
                             f"or 2 or 6 (a pair of them), got input_shape {input_shape}")
        if depth not in DEPTHS:
            raise ValueError(f"model.depth={depth!r} is not valid; allowed: {', '.join(map(str, DEPTHS))}")
        if isinstance(hidden, bool) or not isinstance(hidden, int) or hidden <= 0:
            raise ValueError(f"model.hidden={hidden!r} is not valid; it must be a positive integer")
        if not input_std > 0:
            raise ValueError(f"model.input_std={input_std!r} is not valid; it must be > 0")
        if not isinstance(weights, str) or weights not in ("none", "imagenet") and not Path(weights).is_file():
            raise ValueError(f"model.weights={weights!r} is not valid; allowed: none, imagenet or the path of a "
                             f"state dict file (no file there)")
        self.input_shape = input_shape
        self.frames = 2 if input_shape[0] % 2 == 0 else 1
        self.channels = input_shape[0] // self.frames
        self.freeze_bn = bool(freeze_bn)

        build, imagenet = DEPTHS[depth]
        self.trunk = build(weights=None, norm_layer=BatchNorm)
        self.feature_dim = self.trunk.fc.in_features
        self.trunk.fc = nn.Identity()
        if self.channels == 1:
            self.trunk.conv1 = nn.Conv2d(1, 64, kernel_size=7, stride=2, padding=3, bias=False)
            nn.init.kaiming_normal_(self.trunk.conv1.weight, mode="fan_out", nonlinearity="relu")
        self.head = nn.Sequential(nn.Linear(self.frames * self.feature_dim, hidden), nn.ReLU(),
                                  nn.Linear(hidden, out_dim))

        preset = imagenet.transforms()
        mean, std = torch.tensor(preset.mean), torch.tensor(preset.std)
        if self.channels == 1:
            mean, std = mean.mean(0, keepdim=True), std.mean(0, keepdim=True)
        # x / 255 = input_std * z + input_mean, and the trunk's input is (x / 255 - mean) / std per channel.
        self.register_buffer("scale", (input_std / std).view(1, -1, 1, 1), persistent=False)
        self.register_buffer("shift", ((input_mean - mean) / std).view(1, -1, 1, 1), persistent=False)

        if weights == "imagenet":
            self.load_trunk(load_imagenet(depth), f"model.weights=imagenet (ResNet-{depth})")
        elif weights != "none":
            state = load_state_file(weights)
            source = f"model.weights={weights!r} (model.depth={depth}, input_shape {input_shape}, out_dim {out_dim})"
            if any(k.startswith("trunk.") for k in state):
                load_exactly(self, state, source)
            else:
                self.load_trunk(state, source)
        if self.freeze_bn:
            for m in self.batch_norms():
                m.requires_grad_(False)

    def load_trunk(self, state: Mapping[str, torch.Tensor], source: str) -> None:
        """Load a torchvision ResNet state dict into the trunk: its classifier dropped, its first conv's
        R, G, B filters summed for grey frames."""
        state = {k: v for k, v in state.items() if not k.startswith("fc.")}
        conv1 = state.get("conv1.weight")
        if self.channels == 1 and conv1 is not None and conv1.ndim == 4 and conv1.shape[1] == 3:
            state["conv1.weight"] = conv1.sum(1, keepdim=True)
        load_exactly(self.trunk, state, source)

    def batch_norms(self) -> list[nn.BatchNorm2d]:
        return [m for m in self.trunk.modules() if isinstance(m, nn.BatchNorm2d)]

    def train(self, mode: bool = True) -> ResNet:
        """As ``nn.Module.train``; with ``freeze_bn`` the trunk's BatchNorm layers stay in eval mode."""
        super().train(mode)
        if self.freeze_bn:
            for m in self.batch_norms():
                m.eval()
        return self

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) -> (B, frames * feature_dim): the trunk's features of each frame, frame 1 first."""
        if x.ndim != 4 or tuple(x.shape[1:]) != self.input_shape:
            raise ValueError(f"ResNet expects (B, {', '.join(map(str, self.input_shape))}) images, got {tuple(x.shape)}")
        b, _, h, w = x.shape
        frames = x.reshape(b * self.frames, self.channels, h, w)
        return self.trunk(frames * self.scale + self.shift).reshape(b, -1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x))
