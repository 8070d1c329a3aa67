"""MAV flights in the EuRoC / ASL layout: relative camera rotation of consecutive frames (Peretroukhin et al.,
RSS 2020, section VI, Fig. 8).

Layout (``data.root`` holds one folder per sequence, or is itself a sequence folder)::

    <root>/<sequence>/mav0/cam0/data.csv       "#timestamp [ns],filename", one row per frame
    <root>/<sequence>/mav0/cam0/data/*.png     grey frames
    <root>/<sequence>/mav0/cam0/sensor.yaml    T_BS: the camera-to-body extrinsic (4x4, "data: [16 numbers]")
    <root>/<sequence>/mav0/state_groundtruth_estimate0/data.csv
                                               timestamp [ns], p_x, p_y, p_z, q_w, q_x, q_y, q_z, ...
                                               (body-to-world pose; EuRoC quaternions are w first)

Frames are matched to poses by the nearest pose timestamp within ``match_tolerance_ms``; frames
without a pose that close are counted (``dm.unmatched_frames``, and a log message) and the pairs
that would use them are left out (counted in ``dm.dropped_pairs``). The camera orientation is
``R_wc = R_wb R_bs``; the target of the pair ``(k, k+1)`` is the relative camera rotation
``R_21 = R_wc2^T R_wc1``, the same convention as KITTI (it maps camera-1 vectors to camera-2
coordinates). The authors' code writes the target as ``R1 R2^T`` with their ``R_k`` world-to-camera,
which is ``R_wc1^T R_wc2 = R_21^T``: transpose our targets to compare with their numbers.

Splits: ``splits`` maps a split name to a list of parts ``{seq: NAME}`` (a whole sequence) or
``{seq: NAME, frames: [start, end]}`` (frame indices, rows of cam0/data.csv, half-open
``[start, end)``, ``end: null`` for the end of the sequence). ``train_split`` names the training
split, ``test_splits`` the test splits (each reported under its name), ``val_split`` the
validation split (default: the first test split). With ``splits: null`` every sequence's first
``1 - test_fraction`` of frames are ``train`` and the rest ``test``. A split without pairs fails.

Input: the two grey frames stacked (2 channels), the shorter side resized to ``resize`` (default
``round(image_size * 256 / 224)``), the centre ``image_size`` x ``image_size`` cropped, normalised
``(x / 255 - mean) / std`` (0.45, 0.25). Cache and corruption as in :mod:`rotlearn.data.kitti`:
``dm.test_dataloaders()`` returns each test split under its name (in ``test_splits`` order, the first
first) and, with ``corrupt_fraction > 0``, ``<name>_corrupted`` right after it; ``dm.test_dataloader()``
is the first test split, clean (whatever ``corrupt_fraction``).

Options and defaults: :class:`rotlearn.config_schema.MavConfig` (the options shared with KITTI in
:class:`~rotlearn.config_schema.ImageDataConfig`).
"""
from __future__ import annotations

import logging
import re
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rotlearn.config_schema import MavConfig, take_options
from rotlearn.data.base import DATAMODULES, check_positive_int, check_range, takes_options
from rotlearn.data.images import (
    DataFormatError,
    FrameStore,
    ImagePairDataModule,
    PairDataset,
    Preprocess,
)
from rotlearn.so3 import unitquat_to_rotmat

log = logging.getLogger(__name__)

CORRUPT_STREAM = 3
CAM_CSV = Path("mav0") / "cam0" / "data.csv"


def read_cam_csv(path: Path) -> tuple[np.ndarray, list[Path]]:
    """cam0/data.csv -> ((n,) int64 timestamps in ns, (n,) image paths under cam0/data)."""
    if not path.is_file():
        raise DataFormatError(f"camera list {path} not found")
    times, files = [], []
    with open(path) as f:
        for line_no, line in enumerate(f, 1):
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            fields = [v.strip() for v in s.split(",")]
            if len(fields) != 2:
                raise DataFormatError(f"{path} line {line_no}: expected 'timestamp [ns],filename', found {s!r}")
            try:
                times.append(int(fields[0]))
            except ValueError:
                raise DataFormatError(f"{path} line {line_no}: timestamp {fields[0]!r} is not an integer (ns)") from None
            files.append(path.parent / "data" / fields[1])
    if not times:
        raise DataFormatError(f"camera list {path} has no frames")
    t = np.asarray(times, dtype=np.int64)
    if np.any(np.diff(t) <= 0):
        bad = int(np.argmax(np.diff(t) <= 0))
        raise DataFormatError(f"{path}: timestamps are not increasing (frame {bad + 1})")
    return t, files


def read_t_bs(path: Path) -> np.ndarray:
    """The ``T_BS`` 4x4 matrix of a EuRoC sensor.yaml (which starts with ``%YAML:1.0``, so it is
    parsed here rather than with a YAML library)."""
    if not path.is_file():
        raise DataFormatError(f"camera extrinsic {path} not found (set data.use_extrinsic=false to assume identity)")
    text = path.read_text()
    m = re.search(r"^T_BS:\s*\n((?:[ \t]+.*\n?)+)", text, flags=re.M)
    if m is None:
        raise DataFormatError(f"{path}: no 'T_BS:' block")
    block = m.group(1)
    d = re.search(r"data:\s*\[([^\]]*)\]", block, flags=re.S)
    if d is None:
        raise DataFormatError(f"{path}: the T_BS block has no 'data: [...]' list")
    try:
        values = [float(v) for v in d.group(1).replace("\n", " ").split(",") if v.strip()]
    except ValueError:
        raise DataFormatError(f"{path}: T_BS data has a value that is not a number") from None
    if len(values) != 16:
        raise DataFormatError(f"{path}: T_BS data has {len(values)} values, expected 16 (4x4 row-major)")
    T = np.asarray(values).reshape(4, 4)
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-3 or np.linalg.det(R) < 0:
        raise DataFormatError(f"{path}: the rotation part of T_BS is not a rotation")
    return T


def read_pose_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A EuRoC ground-truth csv -> ((m,) int64 ns timestamps, (m, 3, 3) body-to-world rotations R_wb).

    Columns: timestamp, p_x, p_y, p_z, q_w, q_x, q_y, q_z, then anything.
    """
    if not path.is_file():
        raise DataFormatError(f"pose file {path} not found")
    times, quats = [], []
    with open(path) as f:
        for line_no, line in enumerate(f, 1):
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            fields = s.split(",")
            if len(fields) < 8:
                raise DataFormatError(f"{path} line {line_no}: expected at least 8 values "
                                      f"(timestamp, p_x, p_y, p_z, q_w, q_x, q_y, q_z), found {len(fields)}")
            try:
                times.append(int(fields[0]))
                q = [float(v) for v in fields[4:8]]
            except ValueError:
                raise DataFormatError(f"{path} line {line_no}: not a number in {s[:80]!r}") from None
            norm = float(np.linalg.norm(q))
            if not np.isfinite(norm) or abs(norm - 1.0) > 1e-2:
                raise DataFormatError(f"{path} line {line_no}: quaternion norm {norm:.4g} is not 1")
            quats.append([q[1], q[2], q[3], q[0]])  # w-first -> xyzw
    if not times:
        raise DataFormatError(f"pose file {path} has no poses")
    t = np.asarray(times, dtype=np.int64)
    order = np.argsort(t, kind="stable")
    q = torch.tensor(quats, dtype=torch.float64)[torch.from_numpy(order)]
    R = unitquat_to_rotmat(q / q.norm(dim=-1, keepdim=True)).numpy()
    return t[order], R


def match_nearest(query: np.ndarray, ref: np.ndarray, tolerance: int) -> np.ndarray:
    """For each query timestamp the index of the nearest ``ref`` timestamp (sorted), or -1 if it is
    further than ``tolerance``. Returns: (n,) int64."""
    pos = np.searchsorted(ref, query)
    lo = np.clip(pos - 1, 0, len(ref) - 1)
    hi = np.clip(pos, 0, len(ref) - 1)
    best = np.where(np.abs(ref[lo] - query) <= np.abs(ref[hi] - query), lo, hi)
    return np.where(np.abs(ref[best] - query) <= tolerance, best, -1)


class MavSequence:
    """One EuRoC sequence: frame paths and timestamps, and the camera rotation of each matched frame."""

    def __init__(self, seq_dir: Path, name: str, pose_file: str, tolerance_ns: int, use_extrinsic: bool):
        self.name = name
        mav0 = seq_dir / "mav0"
        self.times, self.frames = read_cam_csv(mav0 / "cam0" / "data.csv")
        R_bs = read_t_bs(mav0 / "cam0" / "sensor.yaml")[:3, :3] if use_extrinsic else np.eye(3)
        pose_t, R_wb = read_pose_csv(mav0 / pose_file)
        self.match = match_nearest(self.times, pose_t, tolerance_ns)
        self.matched = self.match >= 0
        self.R_wc = np.full((len(self.frames), 3, 3), np.nan)
        self.R_wc[self.matched] = R_wb[self.match[self.matched]] @ R_bs
        self.n_unmatched = int((~self.matched).sum())


@DATAMODULES.register("mav")
@takes_options(MavConfig)
class MavDataModule(ImagePairDataModule):
    """MAV image pairs in the EuRoC layout (see the module docstring).

    Options (keywords; those not given take their defaults): :class:`rotlearn.config_schema.MavConfig`.
    ``splits``: ``{name: [{seq: ..., frames: [start, end]}, ...]}``, or ``None`` (per-sequence
    ``train``/``test`` by ``test_fraction``); ``test_splits`` may be one name or a list.
    """

    dataset_name = "MAV"
    root_help = "a folder of EuRoC-layout sequences (<seq>/mav0/cam0/data.csv)"

    def __init__(self, **options: Any):
        o = take_options(MavConfig, options, "data module 'mav'")
        super().__init__(o)
        splits, test_splits = o.splits, o.test_splits
        self.splits_cfg = None if splits is None else {str(k): [dict(p) for p in v] for k, v in dict(splits).items()}
        self.train_split = str(o.train_split)
        self.test_split_list = [test_splits] if isinstance(test_splits, str) else [str(s) for s in test_splits]
        if not self.test_split_list:
            raise ValueError("data.test_splits is empty")
        self.val_split = str(o.val_split) if o.val_split is not None else self.test_split_list[0]
        self.check_ood_fit_split(self.val_split not in (self.train_split, *self.test_split_list),
                                 "set data.val_split to a split that is neither data.train_split nor a test split")
        self.test_fraction = check_range("data.test_fraction", o.test_fraction, 0.0, 1.0, low_open=True, high_open=True)
        self.pose_file = str(o.pose_file)
        self.tolerance_ns = int(round(check_range("data.match_tolerance_ms", o.match_tolerance_ms, 0.0, float("inf")) * 1e6))
        self.use_extrinsic = bool(o.use_extrinsic)
        resize = o.resize
        self.resize = round(self.image_size * 256 / 224) if resize is None else check_positive_int("data.resize", resize)
        if self.resize < self.image_size:
            raise ValueError(f"data.resize ({self.resize}) must be >= data.image_size ({self.image_size})")
        self.preprocess = Preprocess(self.image_size, grey=True, mode="resize_crop", resize=self.resize)
        self.input_shape = (2, self.image_size, self.image_size)
        self.sequences: dict[str, MavSequence] = {}
        self.unmatched_frames: dict[str, int] = {}
        self.dropped_pairs: dict[str, int] = {}
        self.split_sizes: dict[str, int] = {}
        self.seq_dirs = self._find_sequences()
        if self.splits_cfg is not None:
            for name in [self.train_split, *self.test_split_list, self.val_split]:
                if name not in self.splits_cfg:
                    raise ValueError(f"split {name!r} is not defined in data.splits (defined: {', '.join(self.splits_cfg)})")

    def _find_sequences(self) -> dict[str, Path]:
        if (self.root / CAM_CSV).is_file():
            return {self.root.name: self.root}
        found = {p.name: p for p in sorted(self.root.iterdir()) if (p / CAM_CSV).is_file()}
        if not found:
            raise DataFormatError(f"no EuRoC-layout sequences under {self.root} (looked for {self.root}/<sequence>/{CAM_CSV} "
                                  f"and {self.root}/{CAM_CSV})")
        return found

    def _sequence(self, name: str) -> MavSequence:
        if name not in self.sequences:
            if name not in self.seq_dirs:
                raise DataFormatError(f"MAV sequence {name} not found under {self.root} (found: {', '.join(self.seq_dirs)})")
            s = MavSequence(self.seq_dirs[name], name, self.pose_file, self.tolerance_ns, self.use_extrinsic)
            self.sequences[name] = s
            self.unmatched_frames[name] = s.n_unmatched
            if s.n_unmatched:
                log.warning("MAV sequence %s: %d of %d frames have no pose within %.0f ms (%s); pairs using them are "
                            "left out", name, s.n_unmatched, len(s.frames), self.tolerance_ns / 1e6,
                            self.seq_dirs[name] / "mav0" / self.pose_file)
        return self.sequences[name]

    def _split_parts(self) -> dict[str, list[tuple[str, int, int]]]:
        """Every split as parts ``(sequence, start, end)`` with checked frame ranges."""
        if self.splits_cfg is None:
            out: dict[str, list[tuple[str, int, int]]] = {self.train_split: [], "test": []}
            for name in self.seq_dirs:
                n = len(self._sequence(name).frames)
                cut = int(round(n * (1 - self.test_fraction)))
                out[self.train_split].append((name, 0, cut))
                out["test"].append((name, cut, n))
            for name in [*self.test_split_list, self.val_split]:
                if name not in out:
                    raise ValueError(f"split {name!r} is not defined: with data.splits=null the splits are "
                                     f"{self.train_split!r} and 'test'")
            return out
        out = {}
        for split, parts in self.splits_cfg.items():
            out[split] = []
            for i, part in enumerate(parts):
                where = f"data.splits.{split}[{i}]"
                unknown = set(part) - {"seq", "frames"}
                if "seq" not in part or unknown:
                    raise ValueError(f"{where} must be {{seq: NAME}} or {{seq: NAME, frames: [start, end]}}, got {part}")
                seq = str(part["seq"])
                n = len(self._sequence(seq).frames)
                frames = part.get("frames")
                if frames is None:
                    start, end = 0, n
                else:
                    if len(frames) != 2:
                        raise ValueError(f"{where}.frames must be [start, end], got {frames}")
                    start = int(frames[0])
                    end = n if frames[1] is None else int(frames[1])
                    if not 0 <= start < end <= n:
                        raise ValueError(f"{where}.frames {list(frames)}: need 0 <= start < end <= {n} "
                                         f"(frames of sequence {seq})")
                out[split].append((seq, start, end))
        return out

    def _pairs(self, split: str, parts: list[tuple[str, int, int]], store_ids: dict[str, int],
               reverse: bool) -> tuple[torch.Tensor, torch.Tensor]:
        rows, targets, dropped = [], [], 0
        for seq, start, end in parts:
            s = self.sequences[seq]
            k = np.arange(start, end - 1)
            ok = s.matched[k] & s.matched[k + 1]
            dropped += int((~ok).sum())
            k = k[ok]
            R1, R2 = s.R_wc[k], s.R_wc[k + 1]
            R_21 = R2.transpose(0, 2, 1) @ R1
            sid = np.full(len(k), store_ids[seq], dtype=np.int64)
            rows.append(np.stack([sid, k, k + 1], 1))
            targets.append(R_21)
            if reverse:
                rows.append(np.stack([sid, k + 1, k], 1))
                targets.append(R_21.transpose(0, 2, 1))
        self.dropped_pairs[split] = dropped
        r = np.concatenate(rows) if rows else np.zeros((0, 3), dtype=np.int64)
        t = np.concatenate(targets) if targets else np.zeros((0, 3, 3))
        if len(r) == 0:
            where = ", ".join(f"{seq}[{a}:{b}]" for seq, a, b in parts) or "no parts"
            raise ValueError(f"MAV split {split!r} has no pairs ({where}; {dropped} pairs left out for frames "
                             f"without a pose within {self.tolerance_ns / 1e6:.0f} ms)")
        if dropped:
            log.warning("MAV split %s: %d pairs left out (a frame without a matched pose)", split, dropped)
        return torch.from_numpy(r), torch.from_numpy(t).float()

    def setup(self, stage: str | None = None) -> None:
        if self._train is not None:
            return
        parts = self._split_parts()
        used = [self.train_split, *self.test_split_list, self.val_split]
        seqs = list(dict.fromkeys(seq for name in used for seq, _, _ in parts[name]))
        stores = []
        for seq in seqs:
            store = FrameStore(self.sequences[seq].frames, self.preprocess, f"mav_{seq}_grey",
                               self.cache_dir if self.cache else None)
            store.check_files()
            stores.append(store)
        ids = {seq: i for i, seq in enumerate(seqs)}
        datasets = {}
        for name in dict.fromkeys(used):
            r, t = self._pairs(name, parts[name], ids, reverse=self.reverse_pairs and name == self.train_split)
            datasets[name] = PairDataset(stores, r, t, mean=self.mean, std=self.std)
            self.split_sizes[name] = len(r)
        for store in stores:
            store.prepare()
        self._train = datasets[self.train_split]
        self._val = datasets[self.val_split]
        self._test_splits = {}
        for i, name in enumerate(self.test_split_list):
            self._test_splits.update(self.named_test_splits(name, datasets[name], CORRUPT_STREAM, i))
        self._primary_test = self.test_split_list[0]  # test_dataloader(): the first test split, clean
        log.info("MAV: %s", ", ".join(f"{k}: {v} pairs" for k, v in self.split_sizes.items()))
