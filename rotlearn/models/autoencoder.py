"""The convolutional autoencoder of the OOD baseline (NOTES.md section 3): L1 reconstruction of the
first image of a pair."""
from __future__ import annotations

import lightning as L
import torch
from torch import nn


class ConvAutoencoder(nn.Module):
    """Strided-conv encoder, transposed-conv decoder; input and output (B, C, H, W).

    Each of the ``len(widths)`` stages halves (encoder) or doubles (decoder) the spatial size, so
    ``H`` and ``W`` must be divisible by ``2 ** len(widths)``.
    """

    def __init__(self, channels: int, image_size: tuple[int, int], widths=(32, 64, 128, 256)):
        super().__init__()
        factor = 2 ** len(widths)
        if image_size[0] % factor or image_size[1] % factor:
            raise ValueError(f"the autoencoder with {len(widths)} stages needs image sides divisible by {factor}, "
                             f"got {tuple(image_size)} (set ood.widths or data.image_size)")
        enc: list[nn.Module] = []
        c = channels
        for w in widths:
            enc += [nn.Conv2d(c, w, 4, stride=2, padding=1), nn.PReLU()]
            c = w
        dec: list[nn.Module] = []
        outs = list(widths[-2::-1]) + [channels]
        for i, w in enumerate(outs):
            dec.append(nn.ConvTranspose2d(c, w, 4, stride=2, padding=1))
            if i < len(outs) - 1:  # linear output layer
                dec.append(nn.PReLU())
            c = w
        self.encoder = nn.Sequential(*enc)
        self.decoder = nn.Sequential(*dec)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.decoder(self.encoder(x))


def first_image(pair: torch.Tensor) -> torch.Tensor:
    """(B, 2c, H, W) two stacked images -> (B, c, H, W) the first."""
    return pair[:, : pair.shape[1] // 2]


def reconstruction_error(ae: nn.Module, pair: torch.Tensor) -> torch.Tensor:
    """(B, 2c, H, W) -> (B,) mean absolute reconstruction error of the first image."""
    x = first_image(pair)
    return (ae(x) - x).abs().flatten(1).mean(1)


class AutoencoderModule(L.LightningModule):
    """Trains ``ConvAutoencoder`` on the first image of each pair with the L1 loss.

    Args: input_shape (2c, H, W) of the pairs; widths of the stages; lr of Adam.
    """

    def __init__(self, input_shape: tuple[int, int, int], widths=(32, 64, 128, 256), lr: float = 1e-3):
        super().__init__()
        if len(input_shape) != 3 or input_shape[0] % 2:
            raise ValueError(f"the autoencoder needs image pairs (2c, H, W), got input_shape {tuple(input_shape)}")
        if not lr > 0:
            raise ValueError(f"autoencoder lr must be > 0, got {lr}")
        self.save_hyperparameters()
        self.ae = ConvAutoencoder(input_shape[0] // 2, tuple(input_shape[1:]), tuple(widths))

    def forward(self, pair: torch.Tensor) -> torch.Tensor:
        """(B, 2c, H, W) -> (B,) reconstruction error (the OOD score)."""
        return reconstruction_error(self.ae, pair)

    def training_step(self, batch, batch_idx):
        loss = self(batch["input"]).mean()
        self.log("train/recon_l1", loss, on_step=False, on_epoch=True, prog_bar=True, batch_size=len(batch["input"]))
        return loss

    def validation_step(self, batch, batch_idx):
        self.log("val/recon_l1", self(batch["input"]).mean(), prog_bar=True, batch_size=len(batch["input"]))

    def test_step(self, batch, batch_idx):
        self.log("test/recon_l1", self(batch["input"]).mean(), batch_size=len(batch["input"]))

    def configure_optimizers(self):
        return torch.optim.Adam(self.parameters(), lr=self.hparams.lr, fused=True)
