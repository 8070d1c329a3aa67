"""Corruptions of the shift benchmark: image-pair and point-cloud corruptions at five severities.

Severities follow ImageNet-C (Hendrycks & Dietterich, ICLR 2019): 1 mild ... 5 strong, default 3;
where ImageNet-C has the corruption, its five parameters are used (blur's scaled to the frame size).
Each corruption is a function registered in :data:`IMAGE_CORRUPTIONS` or :data:`POINT_CORRUPTIONS`
with its five parameters in ``fn.levels`` (``fn.levels[severity - 1]``).

Image corruptions act on a pair ``frames`` (2, C, H, W) float32, intensities in [0, 1] (before
the normalisation ``(x - mean) / std``), except those registered with ``uint8=True`` (``fn.uint8``:
jpeg), which act on the pair's 8-bit frames (2, C, H, W) uint8, as stored, and return uint8: the data
module then skips a round trip through float for them, and :func:`corrupt_pair` converts for callers
with float frames. ``S`` is the frame side in pixels:

=========== ====================================================== ======================================
name        what                                                   parameter at severity 1 / 2 / 3 / 4 / 5
=========== ====================================================== ======================================
erase       a rectangle of each frame (or one for both,            area fraction U[0.02, 0.1] / U[0.1, 0.25]
            ``data.corrupt_boxes``) set to the value that           / **U[0.25, 0.5]** / U[0.5, 0.65] /
            normalises to 0 (intensity ``data.mean``); aspect       U[0.65, 0.8]; 3 is the paper's (and
            ratio log-U[0.33, 3] (torchvision's RandomErasing)      rotlearn's before severities)
noise       Gaussian noise, independent per pixel and frame,       std 0.08 / 0.12 / 0.18 / 0.26 / 0.38
            clipped to [0, 1]
blur        Gaussian blur of both frames (``cv2.GaussianBlur``)    std (1 / 2 / 3 / 4 / 6) * S / 224 px
brightness  ``+ c`` on both frames, clipped to [0, 1]              c = 0.1 / 0.2 / 0.3 / 0.4 / 0.5
contrast    ``(x - m) c + m``, m each frame's mean intensity       c = 0.4 / 0.3 / 0.2 / 0.1 / 0.05
jpeg        each frame JPEG-encoded and decoded (``cv2``)          quality 25 / 18 / 15 / 10 / 7
occlusion   one opaque rectangle of a random colour (U[0, 1] per   area fraction 0.05 / 0.1 / 0.2 / 0.3 /
            channel), the same pixels in both frames; aspect       0.4
            ratio log-U[0.5, 2]
swap        the second frame cross-faded into the second frame     weight a = 0.2 / 0.4 / 0.6 / 0.8 / 1.0
            of another pair of the split: ``(1 - a) x2 + a y2``    (5: the second frame is replaced, the
            (the other pair at a circular distance of at least     pair has no consistent rotation)
            a quarter of the split)
=========== ====================================================== ======================================

Point corruptions act on one sample ``x`` (N, 6), rows ``[p_i, q_i]`` with ``q_i = R p_i`` the
rotated cloud; the shape is kept, so that samples batch. ``s`` is the RMS distance of the rotated
points from their centroid:

=========== ====================================================== ======================================
name        what                                                   parameter at severity 1 / 2 / 3 / 4 / 5
=========== ====================================================== ======================================
noise       Gaussian noise on the rotated points ``q_i``           std (0.02 / 0.05 / 0.1 / 0.2 / 0.4) * s
outliers    a fraction of the ``q_i`` replaced by points uniform   fraction 0.05 / 0.1 / 0.2 / 0.3 / 0.5
            in the rotated cloud's bounding box
dropout     a fraction of the rows removed (both clouds); the      fraction 0.1 / 0.25 / 0.5 / 0.75 / 0.9
            freed rows are copies of kept rows drawn uniformly
            with replacement
partial     the rows whose ``q_i`` lie in a half-space of random   fraction 0.1 / 0.2 / 0.3 / 0.4 / 0.5
            direction removed (a fraction of them, the farthest
            along the direction); freed rows filled as dropout
=========== ====================================================== ======================================

Dropout and partial keep ``N`` rows by duplicating kept rows: a max-pooling network (PointNet)
sees exactly the kept subset.

Seeds: every sample is corrupted from its own seed, ``(*split key, sample id)``, so that its
corruption does not depend on the batch size or the order of reading: point corruptions draw from
a numpy generator (:func:`sample_rng`), image corruptions from :class:`PairContext` (Python's
``random.Random`` for a few scalars, OpenCV's RNG for noise). ``erase`` draws its rectangles for a
whole split at once (:func:`erase_boxes`, exactly as rotlearn did before severities, so earlier
numbers are reproduced bit for bit).
"""
from __future__ import annotations

import functools
import math
import random
from collections import abc
from typing import Any, Callable, Sequence

import cv2
import numpy as np
import torch

from rotlearn.registry import Registry

#: ``data.severity``: 1 mild ... 5 strong.
SEVERITIES = (1, 2, 3, 4, 5)

IMAGE_CORRUPTIONS: Registry[Callable[..., np.ndarray]] = Registry("image corruption")
POINT_CORRUPTIONS: Registry[Callable[..., np.ndarray]] = Registry("point corruption")


def _corruption(registry: Registry, name: str, levels: tuple, uint8: bool = False):
    """Register ``fn`` under ``name`` with its five severity parameters ``levels``; ``uint8``: an image
    corruption of 8-bit frames (see the module docstring)."""
    def decorate(fn):
        fn.levels, fn.uint8 = levels, uint8
        return registry.register(name)(fn)

    return decorate


def check_corruptions(value: Any, registry: Registry, key: str = "data.corruption",
                      extra: Sequence[str] = ()) -> tuple[str, ...]:
    """``value`` (a name or a list of names) as a tuple of valid names, or ``ValueError`` naming ``key``
    and the valid names (``registry``'s and ``extra``)."""
    names = [value] if isinstance(value, str) else list(value) if isinstance(value, abc.Sequence) else []
    valid = [*extra, *registry.names()]
    bad = [v for v in names if v not in valid] if names else [value]  # an empty list or not a name at all
    if bad:
        raise ValueError(f"{key}={bad[0]!r} is not valid for {registry.kind.split()[0]} data; allowed: "
                         f"{', '.join(valid)} (or a list of them)")
    return tuple(names)


def check_severity(value: Any, key: str = "data.severity") -> int:
    """``value`` as a severity 1..5, or ``ValueError`` naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value not in SEVERITIES:
        raise ValueError(f"{key}={value!r} is not valid; allowed: 1, 2, 3, 4, 5 (1 mild ... 5 strong)")
    return int(value)


def cycled_kinds(corrupted: torch.Tensor, n_types: int) -> torch.Tensor:
    """Which corruption each sample gets: the corrupted ones, in order, cycle through ``n_types`` types.

    (..., ) bool -> (...,) int64, -1 where not corrupted (the order is the flattened one)."""
    kinds = torch.full(corrupted.shape, -1, dtype=torch.long)
    kinds[corrupted] = torch.arange(int(corrupted.sum())) % n_types
    return kinds


def sample_rng(key: Sequence[int], sample: int) -> np.random.Generator:
    """The generator of sample ``sample`` of the split seeded by ``key`` (e.g. ``(seed, stream, split)``)."""
    return np.random.default_rng([*(int(k) for k in key), int(sample)])


# --------------------------------------------------------------------------------------------------
# Image-pair corruptions
# --------------------------------------------------------------------------------------------------

class PairContext:
    """What image corruptions may need beyond the pair.

    ``seed``: the pair's seed, a tuple of ints (``(*split key, pair id)``); ``rng``: a
    ``random.Random`` seeded from it (:func:`int_seed`) on first use, for the few scalars a
    corruption draws (only ``rng.random()``, whose stream Python keeps across versions; a numpy
    generator costs 3x as much to make, and corruptions that draw nothing never pay for it);
    ``boxes`` (2, 4) ``[top, left, h, w]`` per frame (erase); ``fill``: the intensity erase writes;
    ``foreign(u)``: the (C, H, W) second frame of another pair of the split chosen by ``u`` in [0, 1) (swap).
    """

    def __init__(self, seed: tuple[int, ...], boxes: np.ndarray, fill: float, foreign: Callable[[float], np.ndarray]):
        self.seed, self.boxes, self.fill, self.foreign = seed, boxes, fill, foreign

    @functools.cached_property
    def rng(self) -> random.Random:
        return random.Random(int_seed(self.seed))


def int_seed(seed: Sequence[int]) -> int:
    """A 31-bit integer from a tuple of integers (splitmix64 steps): the seed of OpenCV's RNG."""
    mask, h = (1 << 64) - 1, 0
    for v in seed:
        z = (h ^ (int(v) & mask)) + 0x9E3779B97F4A7C15 & mask
        z = (z ^ z >> 30) * 0xBF58476D1CE4E5B9 & mask
        z = (z ^ z >> 27) * 0x94D049BB133111EB & mask
        h = z ^ z >> 31
    return h >> 33


#: erase's area fraction range at severities 1..5 (3: the paper's).
ERASE_AREA = ((0.02, 0.1), (0.1, 0.25), (0.25, 0.5), (0.5, 0.65), (0.65, 0.8))


def random_erasing_boxes(n: int, height: int, width: int, generator: torch.Generator,
                         scale: tuple[float, float] = (0.25, 0.5), ratio: tuple[float, float] = (0.33, 3.0),
                         attempts: int = 10) -> torch.Tensor:
    """Rectangles as torchvision's ``RandomErasing`` draws them, ``n`` at once.

    Area fraction ``U[scale]``, aspect ratio (h / w) log-uniform in ``ratio``, position uniform; of
    ``attempts`` draws the first that fits the image is kept; if none fits, the last draw is
    clipped to the image, so every sample is erased.
    Returns: (n, 4) int64 ``[top, left, h, w]``.
    """
    area = height * width * (scale[0] + (scale[1] - scale[0]) * torch.rand(n, attempts, generator=generator, dtype=torch.float64))
    log_r = np.log(ratio[0]) + (np.log(ratio[1]) - np.log(ratio[0])) * torch.rand(n, attempts, generator=generator, dtype=torch.float64)
    r = torch.exp(log_r)
    h = torch.sqrt(area * r).round().long()
    w = torch.sqrt(area / r).round().long()
    fits = (h < height) & (w < width) & (h > 0) & (w > 0)
    first = torch.where(fits.any(1), fits.long().argmax(1), torch.full((n,), attempts - 1))
    rows = torch.arange(n)
    h = h[rows, first].clamp(1, height)
    w = w[rows, first].clamp(1, width)
    u = torch.rand(n, 2, generator=generator, dtype=torch.float64)
    top = (u[:, 0] * (height - h + 1)).floor().long().clamp(max=height - h)
    left = (u[:, 1] * (width - w + 1)).floor().long().clamp(max=width - w)
    return torch.stack([top, left, h, w], 1)


def erase_boxes(n: int, size: int, severity: int, generator: torch.Generator, shared: bool) -> torch.Tensor:
    """Erase rectangles of ``n`` pairs of ``size`` x ``size`` frames at ``severity``: one per frame, or
    (``shared``) the first frame's for both. Returns: (n, 2, 4) int64 ``[top, left, h, w]``."""
    drawn = random_erasing_boxes(2 * n, size, size, generator, scale=ERASE_AREA[severity - 1]).view(n, 2, 4)
    return drawn[:, :1].expand(n, 2, 4).clone() if shared else drawn


@_corruption(IMAGE_CORRUPTIONS, "erase", ERASE_AREA)
def erase(frames: np.ndarray, level, ctx: PairContext) -> np.ndarray:
    """Set rectangle ``ctx.boxes[f]`` of frame ``f`` to ``ctx.fill`` (the boxes carry the severity)."""
    for f, (top, left, h, w) in enumerate(ctx.boxes):
        frames[f, :, top:top + h, left:left + w] = ctx.fill
    return frames


@_corruption(IMAGE_CORRUPTIONS, "noise", (0.08, 0.12, 0.18, 0.26, 0.38))
def image_noise(frames: np.ndarray, std: float, ctx: PairContext) -> np.ndarray:
    """OpenCV's RNG (``cv2.randn``, seeded by :func:`int_seed`): 5x faster than numpy's normals here."""
    noise = np.empty_like(frames)
    cv2.setRNGSeed(int_seed(ctx.seed))
    cv2.randn(noise.reshape(-1, frames.shape[-1]), 0.0, std)
    frames += noise
    return np.clip(frames, 0.0, 1.0, out=frames)


@_corruption(IMAGE_CORRUPTIONS, "blur", (1.0, 2.0, 3.0, 4.0, 6.0))
def blur(frames: np.ndarray, std_at_224: float, ctx: PairContext) -> np.ndarray:
    planes = frames.reshape(-1, *frames.shape[-2:])
    out = np.empty_like(planes)
    for plane, dst in zip(planes, out):
        cv2.GaussianBlur(plane, (0, 0), std_at_224 * frames.shape[-1] / 224.0, dst=dst)
    return out.reshape(frames.shape)


@_corruption(IMAGE_CORRUPTIONS, "brightness", (0.1, 0.2, 0.3, 0.4, 0.5))
def brightness(frames: np.ndarray, shift: float, ctx: PairContext) -> np.ndarray:
    frames += np.float32(shift)
    return np.clip(frames, 0.0, 1.0, out=frames)


@_corruption(IMAGE_CORRUPTIONS, "contrast", (0.4, 0.3, 0.2, 0.1, 0.05))
def contrast(frames: np.ndarray, factor: float, ctx: PairContext) -> np.ndarray:
    m = frames.mean(axis=(1, 2, 3), keepdims=True)
    frames -= m
    frames *= np.float32(factor)
    frames += m
    return frames


@_corruption(IMAGE_CORRUPTIONS, "jpeg", (25, 18, 15, 10, 7), uint8=True)
def jpeg(frames: np.ndarray, quality: int, ctx: PairContext) -> np.ndarray:
    """Each frame of the 8-bit pair (2, C, H, W) uint8 JPEG-encoded and decoded by OpenCV (its default
    4:2:0 chroma subsampling), in place.

    On the 8-bit frames the data module stores, as a codec sees them: the float pipeline's round trip
    (8 bits to float, back to 8 bits for the codec, float again) cost a quarter of the corruption's
    time and changed nothing (the 8-bit values survive it exactly).
    """
    c = frames.shape[1]
    read = cv2.IMREAD_GRAYSCALE if c == 1 else cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)]
    for frame in frames:
        image = frame[0] if c == 1 else cv2.merge((frame[2], frame[1], frame[0]))  # BGR, as cv2 encodes
        ok, buf = cv2.imencode(".jpg", image, params)
        if not ok:
            raise RuntimeError(f"OpenCV could not JPEG-encode a {image.shape} frame")
        decoded = cv2.imdecode(buf, read)
        if c == 1:
            frame[0] = decoded
        else:
            blue, green, red = cv2.split(decoded)
            frame[0], frame[1], frame[2] = red, green, blue
    return frames


@_corruption(IMAGE_CORRUPTIONS, "occlusion", (0.05, 0.1, 0.2, 0.3, 0.4))
def occlusion(frames: np.ndarray, area: float, ctx: PairContext) -> np.ndarray:
    _, c, height, width = frames.shape
    u = [ctx.rng.random() for _ in range(3 + c)]
    r = 2.0 ** (2.0 * u[0] - 1.0)  # log-uniform in [0.5, 2]
    h = min(max(round(math.sqrt(area * height * width * r)), 1), height)
    w = min(max(round(area * height * width / h), 1), width)
    top, left = int(u[1] * (height - h + 1)), int(u[2] * (width - w + 1))
    frames[:, :, top:top + h, left:left + w] = np.array(u[3:], dtype=np.float32)[:, None, None]
    return frames


@_corruption(IMAGE_CORRUPTIONS, "swap", (0.2, 0.4, 0.6, 0.8, 1.0))
def swap(frames: np.ndarray, weight: float, ctx: PairContext) -> np.ndarray:
    frames[1] *= np.float32(1.0 - weight)
    frames[1] += np.float32(weight) * ctx.foreign(ctx.rng.random())
    return frames


def foreign_pair(k: int, n: int, u: float) -> int:
    """The pair of a split of ``n`` whose second frame :func:`swap` uses for pair ``k``, chosen by ``u``
    in [0, 1): uniform among those at a circular distance of at least ``max(1, n // 4)`` (``k`` itself
    if ``n == 1``)."""
    gap = max(1, n // 4)
    count = max(1, n - 2 * gap + 1)
    return (k + gap + min(int(u * count), count - 1)) % n


def corrupt_pair(frames: np.ndarray, name: str, severity: int, ctx: PairContext) -> np.ndarray:
    """Corruption ``name`` at ``severity`` of a pair (2, C, H, W) float32 in [0, 1], which it may
    change in place; returns the corrupted pair (2, C, H, W) float32.

    A corruption of 8-bit frames (``fn.uint8``) gets ``frames`` rounded to 8 bits, and its result is
    scaled back to [0, 1] (``v / 255`` in float32, as the data modules scale stored frames); on 8-bit
    pairs, call it directly (:func:`corrupt_uint8_pair`)."""
    fn = IMAGE_CORRUPTIONS.get(name)
    if fn.uint8:
        w = frames.shape[-1]
        u8 = cv2.convertScaleAbs(frames.reshape(-1, w), alpha=255.0).reshape(frames.shape)  # rounded to 8 bits
        out = fn(u8, fn.levels[severity - 1], ctx)
        return np.multiply(out, np.float32(1.0 / 255.0), out=frames, dtype=np.float32)
    return fn(frames, fn.levels[severity - 1], ctx)


def corrupt_uint8_pair(frames: np.ndarray, name: str, severity: int, ctx: PairContext) -> np.ndarray:
    """Corruption ``name`` (one with ``fn.uint8``) at ``severity`` of an 8-bit pair (2, C, H, W) uint8,
    which it may change in place; returns the corrupted pair (2, C, H, W) uint8."""
    fn = IMAGE_CORRUPTIONS.get(name)
    if not fn.uint8:
        raise ValueError(f"image corruption {name!r} acts on float intensities; use corrupt_pair")
    return fn(frames, fn.levels[severity - 1], ctx)


# --------------------------------------------------------------------------------------------------
# Point-cloud corruptions: x (N, 6) rows [p_i, q_i], q_i the rotated cloud
# --------------------------------------------------------------------------------------------------

def _rms_radius(q: np.ndarray) -> float:
    return float(np.sqrt(((q - q.mean(0)) ** 2).sum(1).mean()))


def _refill(x: np.ndarray, removed: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``x`` with the rows ``removed`` (bool (N,)) replaced by copies of kept rows, drawn uniformly with replacement."""
    kept = np.flatnonzero(~removed)
    out = x.copy()
    out[removed] = x[kept[rng.integers(len(kept), size=int(removed.sum()))]]
    return out


def _count(fraction: float, n: int) -> int:
    """How many of ``n`` rows a fraction removes or replaces: ``round(fraction n)``, at most ``n - 1``."""
    return min(int(round(fraction * n)), n - 1)


@_corruption(POINT_CORRUPTIONS, "noise", (0.02, 0.05, 0.1, 0.2, 0.4))
def point_noise(x: np.ndarray, std: float, rng: np.random.Generator) -> np.ndarray:
    out = x.copy()
    out[:, 3:] += (std * _rms_radius(x[:, 3:]) * rng.standard_normal((len(x), 3))).astype(x.dtype)
    return out


@_corruption(POINT_CORRUPTIONS, "outliers", (0.05, 0.1, 0.2, 0.3, 0.5))
def outliers(x: np.ndarray, fraction: float, rng: np.random.Generator) -> np.ndarray:
    q = x[:, 3:]
    rows = rng.choice(len(x), size=_count(fraction, len(x)), replace=False)
    out = x.copy()
    out[rows, 3:] = rng.uniform(q.min(0), q.max(0), size=(len(rows), 3)).astype(x.dtype)
    return out


@_corruption(POINT_CORRUPTIONS, "dropout", (0.1, 0.25, 0.5, 0.75, 0.9))
def dropout(x: np.ndarray, fraction: float, rng: np.random.Generator) -> np.ndarray:
    removed = np.zeros(len(x), dtype=bool)
    removed[rng.choice(len(x), size=_count(fraction, len(x)), replace=False)] = True
    return _refill(x, removed, rng)


@_corruption(POINT_CORRUPTIONS, "partial", (0.1, 0.2, 0.3, 0.4, 0.5))
def partial(x: np.ndarray, fraction: float, rng: np.random.Generator) -> np.ndarray:
    d = rng.standard_normal(3)
    along = x[:, 3:] @ (d / np.linalg.norm(d))
    removed = np.zeros(len(x), dtype=bool)
    removed[np.argsort(-along, kind="stable")[:_count(fraction, len(x))]] = True
    return _refill(x, removed, rng)


def corrupt_points(x: np.ndarray, name: str, severity: int, rng: np.random.Generator) -> np.ndarray:
    """Corruption ``name`` at ``severity`` of one sample (N, 6) ``[p_i, q_i]``; returns a new (N, 6) array."""
    fn = POINT_CORRUPTIONS.get(name)
    return fn(x, fn.levels[severity - 1], rng)
