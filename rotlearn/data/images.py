"""Shared machinery of the image-pair data modules (KITTI, MAV): decoding, frame caches, the pair
dataset and its corrupted test splits (the corruptions themselves: :mod:`rotlearn.data.corruptions`).

Frames are decoded once, resized (and cropped), and kept as ``uint8`` ``(C, H, W)``. With the cache
on, every sequence's frames are written to one ``.npy`` file (memory-mapped when read) under the
cache directory; the file name holds the sequence, the channel mode, the frame size and a hash of
the preprocessing and of the source files (paths, sizes, modification times), so a changed image
or a different ``image_size`` never reads a stale cache. The file is written atomically
(:func:`rotlearn.artifacts.atomic_path`), so an interrupted run leaves no half-filled cache behind.
"""
from __future__ import annotations

import functools
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Subset

from rotlearn.artifacts import atomic_path, digest, stat_digest
from rotlearn.config_schema import ImageDataConfig
from rotlearn.data.base import (
    RotationDataModule,
    check_choice,
    check_non_negative_int,
    check_positive_int,
    check_range,
    stream_generator,
)
from rotlearn.data.corruptions import (
    IMAGE_CORRUPTIONS,
    PairContext,
    check_severity,
    corrupt_pair,
    corrupt_uint8_pair,
    cycled_kinds,
    erase_boxes,
    foreign_pair,
)

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".pgm", ".ppm", ".bmp")
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_END = b"IEND\xaeB`\x82"
_JPEG_START, _JPEG_END = b"\xff\xd8", b"\xff\xd9"


class DataFormatError(ValueError):
    """A dataset file that does not follow its documented layout; the message names the file (and line)."""


# --------------------------------------------------------------------------------------------------
# Decoding and preprocessing
# --------------------------------------------------------------------------------------------------

def check_image_file(path: Path) -> None:
    """Cheap structural check of an image file without decoding it: it exists, is not empty, and a
    PNG or JPEG has its start and end markers (a truncated download fails here, before training)."""
    try:
        size = path.stat().st_size
    except OSError as e:
        raise DataFormatError(f"image {path} cannot be read: {e.strerror}") from None
    if size == 0:
        raise DataFormatError(f"image {path} is empty (0 bytes)")
    suffix = path.suffix.lower()
    if suffix not in (".png", ".jpg", ".jpeg"):
        return
    with open(path, "rb") as f:
        head = f.read(8)
        f.seek(max(0, size - 8))
        tail = f.read(8)
    if suffix == ".png":
        if head != _PNG_SIGNATURE:
            raise DataFormatError(f"image {path} is not a PNG file (bad signature)")
        if tail != _PNG_END:
            raise DataFormatError(f"image {path} is truncated (no PNG end chunk)")
    else:
        if head[:2] != _JPEG_START:
            raise DataFormatError(f"image {path} is not a JPEG file (bad signature)")
        if tail[-2:] != _JPEG_END:
            raise DataFormatError(f"image {path} is truncated (no JPEG end marker)")


def read_image(path: Path, grey: bool) -> np.ndarray:
    """Decode ``path``. Returns: (H, W) uint8 if ``grey``, else (H, W, 3) uint8 RGB."""
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR)
    if img is None:
        if not path.is_file():
            raise DataFormatError(f"image {path} not found")
        raise DataFormatError(f"image {path} cannot be decoded (unreadable or truncated)")
    if img.dtype != np.uint8:  # 16-bit PNGs
        img = (img / 257.0).round().astype(np.uint8)
    return img if grey else cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


@dataclass(frozen=True)
class Preprocess:
    """How a decoded frame becomes a ``(C, H, W)`` uint8 array.

    ``mode="stretch"``: resize to ``size x size`` ignoring the aspect ratio (the KITTI protocol).
    ``mode="resize_crop"``: resize the shorter side to ``resize``, then crop the centre ``size x size``
    (torchvision's ``Resize(resize)`` + ``CenterCrop(size)``, the MAV protocol).
    """

    size: int
    grey: bool
    mode: str = "stretch"
    resize: int | None = None

    @property
    def channels(self) -> int:
        return 1 if self.grey else 3

    @property
    def shape(self) -> tuple[int, int, int]:
        return (self.channels, self.size, self.size)

    def spec(self) -> str:
        return f"{self.mode}-{'grey' if self.grey else 'rgb'}-{self.size}-{self.resize}-cv2{cv2.__version__}"

    def __call__(self, img: np.ndarray) -> np.ndarray:
        s = self.size
        if self.mode == "stretch":
            h, w = img.shape[:2]
            interp = cv2.INTER_AREA if (s < h or s < w) else cv2.INTER_LINEAR
            out = cv2.resize(img, (s, s), interpolation=interp)
        elif self.mode == "resize_crop":
            r = self.resize if self.resize is not None else s
            h, w = img.shape[:2]
            scale = r / min(h, w)
            nh, nw = max(s, round(h * scale)), max(s, round(w * scale))
            interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
            out = cv2.resize(img, (nw, nh), interpolation=interp)
            top, left = (nh - s) // 2, (nw - s) // 2
            out = out[top:top + s, left:left + s]
        else:
            raise ValueError(f"unknown preprocessing mode {self.mode!r}")
        if out.ndim == 2:
            out = out[None]
        else:
            out = out.transpose(2, 0, 1)
        return np.ascontiguousarray(out)


# --------------------------------------------------------------------------------------------------
# Frame stores: decoded frames of one sequence, cached or not
# --------------------------------------------------------------------------------------------------

def default_cache_dir(root: Path) -> Path:
    """``<root>/.rotlearn_cache`` when ``root`` is writable, else ``~/.cache/rotlearn/<name>-<hash of root>``.

    A folder without its owner's write bit counts as read-only even for root (a shared dataset)."""
    root = Path(root).resolve()
    if os.access(root, os.W_OK) and root.stat().st_mode & 0o200:
        return root / ".rotlearn_cache"
    key = digest(str(root), length=12)
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "rotlearn" / f"{root.name}-{key}"


class FrameStore:
    """The preprocessed frames of one image sequence: ``store[i]`` is frame ``i`` as (C, H, W) uint8.

    With ``cache_dir``, :meth:`prepare` decodes every frame once into a ``.npy`` file that later
    reads (and later runs) memory-map; without it, every access decodes the image file.
    """

    def __init__(self, paths: Sequence[Path], preprocess: Preprocess, name: str, cache_dir: Path | None):
        self.paths = [Path(p) for p in paths]
        self.preprocess = preprocess
        self.name = name
        self.cache_dir = Path(cache_dir) if cache_dir is not None else None
        self._array: np.ndarray | None = None
        self.cache_path: Path | None = None
        if self.cache_dir is not None:
            self.cache_path = self.cache_dir / f"{name}_{'x'.join(map(str, preprocess.shape))}_{self.digest}.npy"

    def __len__(self) -> int:
        return len(self.paths)

    @functools.cached_property
    def digest(self) -> str:
        """A hash of the preprocessing and of every source file's path, size and modification time."""
        return stat_digest(self.paths, self.preprocess.spec())

    def fingerprint(self) -> str:
        """Identifies the frames this store serves: its name, frame shape, preprocessing and source files."""
        return f"{self.name}|{'x'.join(map(str, self.preprocess.shape))}|{self.digest}"

    @property
    def cached(self) -> bool:
        return self.cache_path is not None and self.cache_path.is_file()

    def check_files(self) -> None:
        """Structural check of every source file (see :func:`check_image_file`); skipped when cached."""
        if self.cached:
            return
        for p in self.paths:
            check_image_file(p)

    def decode(self, i: int) -> np.ndarray:
        return self.preprocess(read_image(self.paths[i], self.preprocess.grey))

    def prepare(self) -> None:
        """Fill the cache file if there is a cache and it is not complete yet."""
        if self.cache_path is None or self.cached:
            return
        t0 = time.perf_counter()
        with atomic_path(self.cache_path) as tmp:
            arr = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.uint8, shape=(len(self), *self.preprocess.shape))
            for i in range(len(self)):
                arr[i] = self.decode(i)
            arr.flush()
            del arr
        log.info("cached %d frames of %s in %.1fs: %s", len(self), self.name, time.perf_counter() - t0, self.cache_path)

    def __getitem__(self, i: int) -> np.ndarray:
        if self.cache_path is None:
            return self.decode(i)
        if self._array is None:
            if not self.cached:
                self.prepare()
            self._array = np.load(self.cache_path, mmap_mode="r")
            if self._array.shape != (len(self), *self.preprocess.shape):
                raise DataFormatError(f"cache {self.cache_path} has shape {self._array.shape}, expected "
                                      f"{(len(self), *self.preprocess.shape)}; delete it to rebuild")
        return self._array[i]

    def __getstate__(self):  # worker processes open their own memory map
        state = dict(self.__dict__)
        state["_array"] = None
        return state


# --------------------------------------------------------------------------------------------------
# The pair dataset
# --------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SplitCorruption:
    """How a split's pairs are corrupted (:mod:`rotlearn.data.corruptions`).

    ``kinds`` (n,) int64: the corruption of each pair, an index into ``names`` (-1: clean);
    ``boxes`` (n, 2, 4) int64 ``[top, left, h, w]`` per frame, erase's rectangles; ``ids`` (n,)
    int64 each pair's seed id (its position in the split): pair ``k`` is corrupted from the seed
    ``(*key, ids[k])`` (:class:`~rotlearn.data.corruptions.PairContext`).
    """

    names: tuple[str, ...]
    severity: int
    kinds: torch.Tensor
    boxes: torch.Tensor
    ids: torch.Tensor
    key: tuple[int, ...]

    def subset(self, rows: torch.Tensor) -> "SplitCorruption":
        return SplitCorruption(self.names, self.severity, self.kinds[rows], self.boxes[rows], self.ids[rows], self.key)

    def fingerprint(self) -> bytes:
        tensors = b"".join(t.contiguous().numpy().tobytes() for t in (self.kinds, self.boxes, self.ids))
        return tensors + f"{self.names}|{self.severity}|{self.key}".encode()


class PairDataset(Dataset):
    """Pairs of frames with their relative rotation.

    Item ``k``: ``{"input": (2C, H, W) float32, "target": (3, 3), "corrupted": () bool, "corruption": int (the
    pair's corruption type, an index into ``corruption.names``, -1 clean), "index": () k}``; the input is
    the two frames stacked on the channel axis, scaled to [0, 1], corrupted where ``corruption``
    says so (in intensity space; erase writes intensity ``mean``, i.e. 0 after the normalisation, as
    ``RandomErasing`` applied after normalisation) and normalised ``(x - mean) / std``.

    Args:
        stores: the frame stores the pairs refer to.
        index: (n, 3) int64 rows ``(store, i, j)``: input ``[frame i, frame j]``.
        targets: (n, 3, 3) rotation matrices.
        corruption: which pairs are corrupted and how; ``None``: a clean set.
    """

    def __init__(self, stores: Sequence[FrameStore], index: torch.Tensor, targets: torch.Tensor,
                 mean: float = 0.0, std: float = 1.0, corruption: SplitCorruption | None = None):
        self.stores = list(stores)
        self.index = index.long()
        self.targets = targets.float()
        n = len(self.index)
        self.corruption = corruption
        self.corrupted = corruption.kinds >= 0 if corruption is not None else torch.zeros(n, dtype=torch.bool)
        self._kinds = [-1] * n  # per-item reads from lists and numpy: torch indexing costs microseconds
        self._uint8: list[bool] = []  # per corruption type: does it act on the 8-bit frames (fn.uint8)?
        if corruption is not None:
            self._kinds, self._ids = corruption.kinds.tolist(), corruption.ids.tolist()
            self._boxes = corruption.boxes.numpy()
            self._uint8 = [IMAGE_CORRUPTIONS.get(name).uint8 for name in corruption.names]
        if not (len(self.targets) == len(self.corrupted) == n):
            raise ValueError("index, targets and the corruption must have the same length")
        self.mean, self.std = float(mean), float(std)

    @property
    def boxes(self) -> torch.Tensor:
        """(n, 2, 4) erase rectangles ``[top, left, h, w]`` per frame (of a corrupted split)."""
        return self.corruption.boxes

    def __len__(self) -> int:
        return len(self.index)

    def fingerprint(self) -> str:
        """A hash of what the dataset serves (frames, pairs, targets, normalisation, corruption)."""
        parts = [store.fingerprint().encode() for store in self.stores]
        parts += [t.contiguous().numpy().tobytes() for t in (self.index, self.targets)]
        if self.corruption is not None:
            parts.append(self.corruption.fingerprint())
        return digest(b"".join(parts) + f"{self.mean}|{self.std}".encode())

    def with_corruption(self, corruption: SplitCorruption) -> "PairDataset":
        """The same pairs, corrupted as ``corruption`` says."""
        return PairDataset(self.stores, self.index, self.targets, self.mean, self.std, corruption)

    def subset(self, rows: torch.Tensor) -> "PairDataset":
        corruption = self.corruption.subset(rows) if self.corruption is not None else None
        return PairDataset(self.stores, self.index[rows], self.targets[rows], self.mean, self.std, corruption)

    def second_frame(self, k: int) -> np.ndarray:
        """The second frame of pair ``k``: (C, H, W) float32 in [0, 1]."""
        s, _, j = (int(v) for v in self.index[k])
        return np.multiply(self.stores[s][j], np.float32(1.0 / 255.0), dtype=np.float32)

    def _corrupt(self, k: int, x: np.ndarray) -> np.ndarray:
        """Pair ``k``'s corruption of its (2C, H, W) ``x``: float32 intensities, or for a corruption of
        8-bit frames (``fn.uint8``) the stored uint8 frames (changed in place or replaced)."""
        c = self.corruption
        kind = self._kinds[k]
        frames = x.reshape(2, x.shape[0] // 2, *x.shape[1:])
        ctx = PairContext((*c.key, self._ids[k]), self._boxes[k], self.mean,
                          lambda u: self.second_frame(foreign_pair(k, len(self), u)))
        out = (corrupt_uint8_pair if self._uint8[kind] else corrupt_pair)(frames, c.names[kind], c.severity, ctx)
        return out.reshape(x.shape)

    def __getitem__(self, k: int) -> dict[str, torch.Tensor]:
        s, i, j = (int(v) for v in self.index[k])
        store = self.stores[s]
        pair = np.concatenate([store[i], store[j]], 0)
        kind = self._kinds[k]
        if kind >= 0 and self._uint8[kind]:  # corrupted before the scaling, in 8 bits
            pair = self._corrupt(k, pair)
        x = torch.from_numpy(pair).float().mul_(1.0 / 255.0)
        if kind >= 0 and not self._uint8[kind]:
            x = torch.from_numpy(self._corrupt(k, x.numpy()))
        if self.mean != 0.0 or self.std != 1.0:
            x.sub_(self.mean).div_(self.std)
        return {"input": x, "target": self.targets[k], "corrupted": self.corrupted[k], "corruption": kind,
                "index": torch.tensor(k)}


#: ``data.corrupt_boxes``: erase draws a rectangle for each frame of a pair (the authors' code applies
#: ``RandomErasing`` to each image), or one rectangle erased from both frames.
CORRUPT_BOXES = ("independent", "shared")
#: ``data.ood_fit_split`` options: the OOD thresholds' fitting set.
OOD_FIT_SPLITS = ("train", "val")


# --------------------------------------------------------------------------------------------------
# The common base of the image-pair data modules
# --------------------------------------------------------------------------------------------------

class ImagePairDataModule(RotationDataModule):
    """Shared behaviour of KITTI and MAV: the shared options, loaders over :class:`PairDataset` and
    named test splits.

    ``__init__`` checks the options every image data module has (:class:`rotlearn.config_schema.ImageDataConfig`:
    root, image_size, reverse_pairs, mean, std, batch_size, eval_batch_size, num_workers, cache,
    cache_dir, corrupt_fraction, corrupt_boxes, corruption, severity, seed, ood_fit_pairs) and sets them as attributes.
    Subclasses fill ``self._train`` (a PairDataset), ``self._val`` and ``self._test_splits`` (an
    ordered dict name -> PairDataset, each clean split followed by its ``<name>_corrupted`` copy,
    :meth:`named_test_splits`) in ``setup``, and set ``self._primary_test`` to the name of the first
    clean test split.
    """

    corruption_registry = IMAGE_CORRUPTIONS

    #: How the dataset is called in messages ("KITTI") and what ``data.root`` must be.
    dataset_name: str = "image"
    root_help: str = "the dataset folder"

    def __init__(self, options: ImageDataConfig) -> None:
        super().__init__()
        o = options
        if o.root is None or str(o.root).strip() in ("", "???"):
            raise ValueError(f"data.root must be set to {self.root_help}")
        self.root = Path(o.root).expanduser()
        if not self.root.is_dir():
            raise DataFormatError(f"data.root: {self.dataset_name} folder {self.root} not found")
        self.image_size = check_positive_int("data.image_size", o.image_size)
        self.reverse_pairs = bool(o.reverse_pairs)
        self.mean = float(o.mean)
        self.std = check_range("data.std", o.std, 0.0, float("inf"), low_open=True)
        self.batch_size = check_positive_int("data.batch_size", o.batch_size)
        self.eval_batch_size = check_positive_int("data.eval_batch_size", o.eval_batch_size)
        self.num_workers = check_non_negative_int("data.num_workers", o.num_workers)
        self.cache = bool(o.cache)
        self.cache_dir = Path(o.cache_dir).expanduser() if o.cache_dir else default_cache_dir(self.root)
        self.corrupt_fraction = check_range("data.corrupt_fraction", o.corrupt_fraction, 0.0, 1.0)
        self.corrupt_boxes = check_choice("data.corrupt_boxes", o.corrupt_boxes, CORRUPT_BOXES)
        self.corruption = self.check_corruption(o.corruption)
        self.severity = check_severity(o.severity)
        self.seed = int(o.seed)
        self.ood_fit_pairs = None if o.ood_fit_pairs is None else check_positive_int("data.ood_fit_pairs",
                                                                                      o.ood_fit_pairs)
        self.ood_fit_split = check_choice("data.ood_fit_split", o.ood_fit_split, OOD_FIT_SPLITS)
        self._train: PairDataset | None = None
        self._val: PairDataset | None = None
        self._test_splits: dict[str, PairDataset] = {}
        self._primary_test: str = "test"

    def _loader(self, ds: Dataset, batch_size: int, shuffle: bool) -> DataLoader:
        g = torch.Generator().manual_seed(int(self.seed)) if shuffle else None
        return DataLoader(ds, batch_size=batch_size, shuffle=shuffle, generator=g, num_workers=self.num_workers,
                          persistent_workers=self.num_workers > 0, drop_last=False)

    def prepare_data(self) -> None:
        self.setup()

    def train_dataloader(self) -> DataLoader:
        self.setup()
        return self._loader(self._train, self.batch_size, shuffle=True)

    def check_ood_fit_split(self, held_out_validation: bool, how: str) -> None:
        """Refuse ``data.ood_fit_split=val`` unless the validation split is held out from training and test
        (``held_out_validation``; ``how`` says how to make it so): thresholds fitted on the test split would
        be chosen on the data they are judged on."""
        if self.ood_fit_split == "val" and not held_out_validation:
            raise ValueError(f"data.ood_fit_split=val fits the OOD thresholds on the validation split, which here is "
                             f"a test split; {how}")

    def ood_fit_dataloader(self) -> DataLoader:
        """The OOD fitting set in order, what OOD methods fit their thresholds on: the training pairs
        (``data.ood_fit_split=train``) or the validation split (``val``: a held-out sequence, e.g. of a
        scene the training did not see, so that the thresholds are those of new scenes). With
        ``data.ood_fit_pairs`` = n below its number N of pairs, the n pairs at ``round(linspace(0, N - 1, n))``,
        evenly spread over the sequences (fewer passes' worth of work for every method's fit, the same pairs
        every time)."""
        self.setup()
        data: Dataset = self._train if self.ood_fit_split == "train" else self._val
        n = len(data)
        if self.ood_fit_pairs is not None and self.ood_fit_pairs < n:
            data = Subset(data, torch.linspace(0, n - 1, self.ood_fit_pairs).round().long().tolist())
        return self._loader(data, self.eval_batch_size, shuffle=False)

    def train_fingerprint(self) -> str:
        """Identifies the training stream: the training pairs, the batch size and the shuffling seed."""
        self.setup()
        return f"{self._train.fingerprint()}-b{self.batch_size}-s{int(self.seed)}"

    def val_dataloader(self) -> DataLoader:
        self.setup()
        return self._loader(self._val, self.eval_batch_size, shuffle=False)

    def test_dataloader(self) -> DataLoader:
        """The first test split, clean (whatever ``corrupt_fraction``); batches carry ``"corrupted"`` (all false).

        The corrupted copy is ``test_dataloaders()["<name>_corrupted"]``."""
        self.setup()
        return self._loader(self._test_splits[self._primary_test], self.eval_batch_size, shuffle=False)

    @property
    def test_split_names(self) -> list[str]:
        """The names of :meth:`test_dataloaders`, e.g. ``["test"]`` or ``["test", "test_corrupted"]``."""
        self.setup()
        return list(self.test_datasets())

    def test_datasets(self) -> dict[str, PairDataset]:
        """Named test sets, the first clean test split (:meth:`test_dataloader`'s) first: each clean
        test split under its own name, and, when ``corrupt_fraction > 0``, right after it the same
        pairs with the last fraction corrupted under ``<name>_corrupted``."""
        self.setup()
        primary = self._primary_test
        return {primary: self._test_splits[primary], **{k: v for k, v in self._test_splits.items() if k != primary}}

    def test_dataloaders(self) -> dict[str, DataLoader]:
        return {k: self._loader(v, self.eval_batch_size, shuffle=False) for k, v in self.test_datasets().items()}

    def named_test_splits(self, name: str, clean: PairDataset, *stream: int) -> dict[str, PairDataset]:
        """``{name: clean}``, plus, when ``corrupt_fraction > 0``, ``{name + "_corrupted": ...}``: the
        last ``round(corrupt_fraction * n)`` of the ``n`` pairs corrupted, ``data.corruption``'s types
        cycled over them in order, at ``data.severity``, seeded by ``(seed, *stream)``."""
        out = {name: clean}
        if self.corrupt_fraction > 0:
            n = len(clean)
            corrupted = torch.arange(n) >= n - int(round(self.corrupt_fraction * n))
            boxes = erase_boxes(n, self.image_size, self.severity, stream_generator(self.seed, *stream),
                                shared=self.corrupt_boxes == "shared")
            corruption = SplitCorruption(self.corruption, self.severity, cycled_kinds(corrupted, len(self.corruption)),
                                         boxes, torch.arange(n), (self.seed, *stream))
            out[f"{name}_corrupted"] = clean.with_corruption(corruption)
        return out


def normalise_seq_id(key: str, value, width: int = 2) -> str:
    """A sequence id as a string; ints (``data.test_seq=5`` or YAML's ``05``) become zero-padded."""
    if isinstance(value, bool):
        raise ValueError(f"{key} must be a sequence name like \"00\", got {value!r}")
    if isinstance(value, (int, np.integer)):
        return f"{int(value):0{width}d}"
    if isinstance(value, str) and value.strip():
        return value.strip()
    raise ValueError(f"{key} must be a sequence name like \"00\", got {value!r}")
