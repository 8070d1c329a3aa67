"""KITTI odometry: the relative camera rotation between consecutive frames (Peretroukhin et al., RSS 2020,
section VI-C).

Layout (the official odometry download, ``data.root`` is the folder holding ``sequences/``)::

    <root>/sequences/NN/image_2/000000.png ...   colour camera (``image_3`` too; ``image_0/1`` grey)
    <root>/sequences/NN/times.txt                one timestamp per frame (checked when present)
    <root>/poses/NN.txt                          one 3x4 row-major camera-to-world pose T_w_k per frame

Samples: consecutive frames ``(k, k+1)``, input ``[frame k, frame k+1]`` stacked on the channel axis
(6 channels for colour, 2 for grey), scaled to [0, 1], resized to ``image_size`` x ``image_size``.
Target: the rotation part of ``T_21 = T_w2^-1 T_w1``, i.e. ``R_21 = R_w2^T R_w1`` (maps vectors in
camera 1 coordinates to camera 2 coordinates). With ``reverse_pairs`` (the paper's training set)
every training pair is also used reversed, ``[frame k+1, frame k]`` with target ``R_21^T``.

Splits: training pairs from ``train_seqs`` (default: the paper's 00, 02, 05, 06, 07, 08, 09, 10
without ``test_seq`` and ``val_seq``); test pairs from ``test_seq``; validation: every ``val_stride``-th
clean pair of ``test_seq`` (``val_seq: null``, the paper's protocol, which reports the test sequence) or
of ``val_seq``, a sequence held out from training (what ``calibrate=temperature`` needs, so that the
belief's scale is never fitted on the test pairs).

Corruption (OOD study, shift benchmark): with ``corrupt_fraction = f > 0`` the last ``round(f n)`` of
the ``n`` test pairs are corrupted by ``corruption`` at ``severity`` (:mod:`rotlearn.data.corruptions`;
a list cycles its types over the corrupted pairs). The default, ``erase`` at severity 3, is the
paper's: random rectangles (value 0, area 0.25-0.5, aspect 0.33-3) drawn from the seed, with
``corrupt_boxes="independent"`` (default, as the authors' code, which applies ``RandomErasing``
to each image) one rectangle per frame, with ``"shared"`` the same rectangle on both frames. API:

- ``dm.test_dataloader()``: the clean test pairs, whatever ``corrupt_fraction``; every batch has
  ``"corrupted"`` (all false).
- ``dm.test_dataloaders()``: ``{"test": the clean test pairs, "test_corrupted": the same pairs with
  the last fraction corrupted}``, clean first (only ``"test"`` when ``f = 0``); ``dm.test_split_names``
  lists them.

Options and defaults: :class:`rotlearn.config_schema.KittiConfig` (the options shared with MAV in
:class:`~rotlearn.config_schema.ImageDataConfig`).

Cache: with ``cache=true`` (default) the decoded, resized frames of each sequence are written once
to ``<cache_dir>/kitti_<NN>_<camera>_<C>x<H>x<W>_<hash>.npy`` (default ``cache_dir``:
``<root>/.rotlearn_cache``, or ``~/.cache/rotlearn/...`` if ``root`` is read-only) during ``setup``
and memory-mapped afterwards. ``measure_loading`` times pair loading with and without the cache
(``python scripts/measure_kitti_loading.py ROOT``).
"""
from __future__ import annotations

import logging
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from rotlearn.config_schema import KittiConfig, take_options
from rotlearn.data.base import DATAMODULES, check_choice, check_positive_int, takes_options
from rotlearn.data.corruptions import IMAGE_CORRUPTIONS, erase_boxes
from rotlearn.data.images import (
    IMAGE_SUFFIXES,
    DataFormatError,
    FrameStore,
    ImagePairDataModule,
    PairDataset,
    Preprocess,
    SplitCorruption,
    normalise_seq_id,
)

log = logging.getLogger(__name__)

PAPER_SEQUENCES = ("00", "02", "05", "06", "07", "08", "09", "10")
CAMERAS = ("image_0", "image_1", "image_2", "image_3")
CORRUPT_STREAM = 3


def read_kitti_poses(path: Path) -> np.ndarray:
    """Read a KITTI pose file. Returns: (n, 4, 4) float64 camera-to-world poses T_w_k."""
    if not path.is_file():
        raise DataFormatError(f"KITTI pose file {path} not found")
    poses = []
    with open(path) as f:
        for line_no, line in enumerate(f, 1):
            if not line.strip():
                continue
            fields = line.split()
            if len(fields) != 12:
                raise DataFormatError(f"{path} line {line_no}: expected 12 values (a 3x4 row-major pose), "
                                      f"found {len(fields)}")
            try:
                values = [float(v) for v in fields]
            except ValueError:
                raise DataFormatError(f"{path} line {line_no}: not a number in {line.strip()!r}") from None
            T = np.eye(4)
            T[:3, :] = np.asarray(values).reshape(3, 4)
            if not np.all(np.isfinite(T)):
                raise DataFormatError(f"{path} line {line_no}: non-finite value")
            err = np.abs(T[:3, :3].T @ T[:3, :3] - np.eye(3)).max()
            if err > 1e-3:
                raise DataFormatError(f"{path} line {line_no}: the 3x3 part is not a rotation "
                                      f"(|R^T R - I| = {err:.2g})")
            poses.append(T)
    if not poses:
        raise DataFormatError(f"KITTI pose file {path} is empty")
    return np.stack(poses)


def relative_rotations(R_w: np.ndarray) -> np.ndarray:
    """Consecutive relative rotations ``R_21 = R_w2^T R_w1``. (n, 3, 3) -> (n - 1, 3, 3)."""
    R = R_w[1:].transpose(0, 2, 1) @ R_w[:-1]
    return project_to_so3(R)


def project_to_so3(M: np.ndarray) -> np.ndarray:
    """The nearest rotations (SVD) of (..., 3, 3) matrices: text poses are rounded to a few digits."""
    u, _, vt = np.linalg.svd(M)
    d = np.ones(M.shape[:-1])
    d[..., -1] = np.sign(np.linalg.det(u @ vt))
    return (u * d[..., None, :]) @ vt


def list_frames(folder: Path, what: str) -> list[Path]:
    if not folder.is_dir():
        raise DataFormatError(f"{what}: image folder {folder} not found")
    frames = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not frames:
        raise DataFormatError(f"{what}: no images ({', '.join(IMAGE_SUFFIXES)}) in {folder}")
    return frames


class KittiSequence:
    """One sequence: its frame paths, camera-to-world rotations and (if present) timestamps."""

    def __init__(self, root: Path, seq: str, camera: str):
        seq_root = root / "sequences"
        seq_dir = seq_root / seq
        if not seq_dir.is_dir():
            found = sorted(p.name for p in seq_root.iterdir() if p.is_dir()) if seq_root.is_dir() else []
            raise DataFormatError(f"KITTI sequence {seq} not found under {seq_root} (found: {', '.join(found) or 'none'})")
        self.seq = seq
        self.frames = list_frames(seq_dir / camera, f"KITTI sequence {seq}")
        pose_path = root / "poses" / f"{seq}.txt"
        if not pose_path.is_file():
            raise DataFormatError(f"KITTI pose file {pose_path} for sequence {seq} not found "
                                  f"(ground truth is published for sequences 00-10)")
        poses = read_kitti_poses(pose_path)
        if len(poses) != len(self.frames):
            shorter = "shorter than" if len(poses) < len(self.frames) else "longer than"
            raise DataFormatError(f"{pose_path} has {len(poses)} poses, {shorter} the {len(self.frames)} images "
                                  f"in {seq_dir / camera}")
        self.R_w = poses[:, :3, :3]
        times_path = seq_dir / "times.txt"
        self.times: np.ndarray | None = None
        if times_path.is_file():
            times = []
            with open(times_path) as f:
                for line_no, line in enumerate(f, 1):
                    if not line.strip():
                        continue
                    try:
                        times.append(float(line))
                    except ValueError:
                        raise DataFormatError(f"{times_path} line {line_no}: expected one timestamp, "
                                              f"found {line.strip()!r}") from None
            if len(times) != len(self.frames):
                raise DataFormatError(f"{times_path} has {len(times)} timestamps but {seq_dir / camera} has "
                                      f"{len(self.frames)} images")
            self.times = np.asarray(times)
        else:
            log.info("KITTI sequence %s: no times.txt (timestamps are not used)", seq)
        if len(self.frames) < 2:
            raise DataFormatError(f"KITTI sequence {seq}: {len(self.frames)} frame, at least 2 are needed for a pair")


@DATAMODULES.register("kitti")
@takes_options(KittiConfig)
class KittiDataModule(ImagePairDataModule):
    """KITTI odometry image pairs (see the module docstring).

    Options (keywords; those not given take their defaults): :class:`rotlearn.config_schema.KittiConfig`,
    e.g. ``KittiDataModule(root=..., image_size=64)``. ``mean`` / ``std``: the random erasing of the
    corruption writes 0 after the normalisation, so ``mean`` is the erased value's intensity (0: black).
    """

    dataset_name = "KITTI"
    root_help = "the KITTI odometry folder (the one holding sequences/ and poses/)"

    def __init__(self, **options: Any):
        o = take_options(KittiConfig, options, "data module 'kitti'")
        super().__init__(o)
        self.test_seq = normalise_seq_id("data.test_seq", o.test_seq)
        self.val_seq = None if o.val_seq is None else normalise_seq_id("data.val_seq", o.val_seq)
        if self.val_seq == self.test_seq:
            raise ValueError(f"data.val_seq {self.val_seq} is the test sequence; set data.val_seq=null to validate on "
                             "the test sequence (the paper's protocol), or name a sequence held out from training")
        train_seqs = o.train_seqs
        if train_seqs is None:
            self.train_seqs = [s for s in PAPER_SEQUENCES if s not in (self.test_seq, self.val_seq)]
        else:
            if isinstance(train_seqs, (str, int)):
                train_seqs = [train_seqs]
            self.train_seqs = [normalise_seq_id("data.train_seqs", s) for s in train_seqs]
        if not self.train_seqs:
            raise ValueError("data.train_seqs is empty: at least one training sequence is needed")
        if self.test_seq in self.train_seqs:
            raise ValueError(f"data.test_seq {self.test_seq} is also in data.train_seqs {self.train_seqs}")
        if self.val_seq is not None and self.val_seq in self.train_seqs:
            raise ValueError(f"data.val_seq {self.val_seq} is also in data.train_seqs {self.train_seqs}")
        self.camera = check_choice("data.camera", o.camera, CAMERAS)
        if self.image_size < 8:
            raise ValueError(f"data.image_size must be at least 8, got {o.image_size}")
        self.val_stride = check_positive_int("data.val_stride", o.val_stride)
        self.check_ood_fit_split(self.val_seq is not None, "set data.val_seq to a sequence held out from training "
                                                           "and test (e.g. \"10\")")
        self.grey = self.camera in ("image_0", "image_1")
        self.preprocess = Preprocess(self.image_size, self.grey, mode="stretch")
        c = self.preprocess.channels
        self.input_shape = (2 * c, self.image_size, self.image_size)
        self.sequences: dict[str, KittiSequence] = {}
        self.stores: dict[str, FrameStore] = {}

    def _sequence_pairs(self, seq: str, reverse: bool) -> tuple[torch.Tensor, torch.Tensor]:
        """(index rows (store, i, j), targets) of one sequence; the store id is filled by the caller."""
        R_21 = relative_rotations(self.sequences[seq].R_w)
        n = len(R_21)
        k = np.arange(n)
        rows = np.stack([np.zeros(n, dtype=np.int64), k, k + 1], 1)
        targets = R_21
        if reverse:
            rows = np.concatenate([rows, np.stack([np.zeros(n, dtype=np.int64), k + 1, k], 1)])
            targets = np.concatenate([targets, R_21.transpose(0, 2, 1)])
        return torch.from_numpy(rows), torch.from_numpy(targets).float()

    def setup(self, stage: str | None = None) -> None:
        if self._train is not None:
            return
        # Read and check every sequence's metadata first, so that a bad file fails before any decoding.
        held_out = [self.test_seq] + ([self.val_seq] if self.val_seq is not None else [])
        for seq in [*held_out, *self.train_seqs]:
            self.sequences[seq] = KittiSequence(self.root, seq, self.camera)
        mode = "grey" if self.grey else "rgb"
        for seq, s in self.sequences.items():
            store = FrameStore(s.frames, self.preprocess, f"kitti_{seq}_{self.camera}_{mode}",
                               self.cache_dir if self.cache else None)
            store.check_files()
            self.stores[seq] = store
        for store in self.stores.values():
            store.prepare()
        stores = [self.stores[s] for s in [*held_out, *self.train_seqs]]
        rows, targets = [], []
        for sid, seq in enumerate(self.train_seqs, start=len(held_out)):
            r, t = self._sequence_pairs(seq, self.reverse_pairs)
            r[:, 0] = sid
            rows.append(r)
            targets.append(t)
        self._train = PairDataset(stores, torch.cat(rows), torch.cat(targets), mean=self.mean, std=self.std)
        r, t = self._sequence_pairs(self.test_seq, reverse=False)
        clean = PairDataset(stores, r, t, mean=self.mean, std=self.std)
        val = clean
        if self.val_seq is not None:
            r, t = self._sequence_pairs(self.val_seq, reverse=False)
            r[:, 0] = held_out.index(self.val_seq)
            val = PairDataset(stores, r, t, mean=self.mean, std=self.std)
        self._val = val.subset(torch.arange(0, len(val), self.val_stride))
        self._test_splits = self.named_test_splits("test", clean, CORRUPT_STREAM)
        self._primary_test = "test"  # test_dataloader(): the clean pairs
        log.info("KITTI: %d training pairs from %s, %d test pairs from %s (%d corrupted), %d validation pairs from %s",
                 len(self._train), ",".join(self.train_seqs), len(clean), self.test_seq,
                 int(round(self.corrupt_fraction * len(clean))), len(self._val), self.val_seq or self.test_seq)


def measure_loading(root: str | Path, seq: str = "00", image_size: int = 224, camera: str = "image_2",
                    n_pairs: int = 200, cache_dir: str | Path | None = None) -> dict[str, float]:
    """Time reading ``n_pairs`` consecutive pairs of ``seq``, decoding PNGs and from the frame cache.

    The cache is built in ``cache_dir`` (default: a temporary folder, removed afterwards), and the
    build time is reported too. Returns: ``{"pairs": n, "pairs_per_s_uncached": ...,
    "pairs_per_s_cached": ..., "cache_build_s": ..., "image_size": ...}``.
    """
    root = Path(root)
    s = KittiSequence(root, normalise_seq_id("seq", seq), camera)
    pre = Preprocess(int(image_size), camera in ("image_0", "image_1"), mode="stretch")
    n = min(int(n_pairs), len(s.frames) - 1)
    k = torch.arange(n)
    rows = torch.stack([torch.zeros(n, dtype=torch.long), k, k + 1], 1)
    targets = torch.eye(3).expand(n, 3, 3)
    tmp = None
    if cache_dir is None:
        tmp = tempfile.mkdtemp(prefix="rotlearn_kitti_bench_")
        cache_dir = tmp
    try:
        def rate(store: FrameStore) -> float:
            ds = PairDataset([store], rows, targets)
            t0 = time.perf_counter()
            for i in range(n):
                ds[i]
            return n / (time.perf_counter() - t0)

        uncached = rate(FrameStore(s.frames[:n + 1], pre, f"bench_{s.seq}", None))
        store = FrameStore(s.frames[:n + 1], pre, f"bench_{s.seq}", Path(cache_dir))
        t0 = time.perf_counter()
        store.prepare()
        build = time.perf_counter() - t0
        rate(store)  # first pass maps the file
        cached = rate(store)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    return {"pairs": n, "image_size": int(image_size), "pairs_per_s_uncached": uncached,
            "pairs_per_s_cached": cached, "cache_build_s": build}


def measure_corruptions(root: str | Path, seq: str = "00", image_size: int = 224, camera: str = "image_2",
                        n_pairs: int = 200, severity: int = 3, repeats: int = 5, mean: float = 0.45,
                        std: float = 0.25, clock=time.perf_counter) -> dict[str, Any]:
    """The cost of each image corruption: microseconds per pair read from the frame cache, clean and
    with every pair corrupted by each type at ``severity``, normalised by ``mean``, ``std``.

    Each repeat reads the ``n_pairs`` consecutive pairs of ``seq`` once per type, in turn (so a change of
    the machine's load touches every type alike); the result is the median over ``repeats``, timed by
    ``clock`` (``time.thread_time``: CPU time, steadier on a loaded machine), on one thread (torch's and
    OpenCV's, as in a DataLoader worker; restored after). The frame cache is built in a temporary folder
    first. Returns: ``{"pairs", "image_size", "severity", "us_per_pair": {"clean":
    ..., "<type>": ...}}``.
    """
    s = KittiSequence(Path(root), normalise_seq_id("seq", seq), camera)
    pre = Preprocess(int(image_size), camera in ("image_0", "image_1"), mode="stretch")
    n = min(int(n_pairs), len(s.frames) - 1)
    k = torch.arange(n)
    rows = torch.stack([torch.zeros(n, dtype=torch.long), k, k + 1], 1)
    targets = torch.eye(3).expand(n, 3, 3)
    tmp = tempfile.mkdtemp(prefix="rotlearn_kitti_bench_")
    threads = torch.get_num_threads(), cv2.getNumThreads()
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    try:
        store = FrameStore(s.frames[:n + 1], pre, f"bench_{s.seq}", Path(tmp))
        store.prepare()
        clean = PairDataset([store], rows, targets, mean, std)
        boxes = erase_boxes(n, int(image_size), severity, torch.Generator().manual_seed(0), shared=False)
        sets = {"clean": clean, **{name: clean.with_corruption(SplitCorruption(
            (name,), severity, torch.zeros(n, dtype=torch.long), boxes, k, (0,))) for name in IMAGE_CORRUPTIONS.names()}}
        times: dict[str, list[float]] = {name: [] for name in sets}
        for ds in sets.values():  # warm up: the memory map, the first calls of each corruption
            for i in range(min(n, 5)):
                ds[i]
        for _ in range(int(repeats)):
            for name, ds in sets.items():
                t0 = clock()
                for i in range(n):
                    ds[i]
                times[name].append((clock() - t0) / n * 1e6)
    finally:
        torch.set_num_threads(threads[0])
        cv2.setNumThreads(threads[1])
        shutil.rmtree(tmp, ignore_errors=True)
    return {"pairs": n, "image_size": int(image_size), "severity": int(severity),
            "us_per_pair": {name: float(np.median(t)) for name, t in times.items()}}
