"""ShapeNet point clouds rotated by random rotations (Peretroukhin et al., RSS 2020, section VI-B; Zhou et al. 2019).

``data.root`` alone decides what is read; the layout is detected in this order:

1. The point-cloud benchmark of Zhou et al. as published: ``<root>/points/*.pts`` (training) and
   ``<root>/points_test/*.pts`` (held out), text, one ``x y z`` per line (``.xyz`` files too).
2. ShapeNetCore meshes: ``<root>/<synset>/<model_id>/models/model_normalized.obj`` (or ``root`` a
   synset folder: ``<root>/<model_id>/models/model_normalized.obj``).
3. A folder of single mesh files ``<root>/*.obj|*.off|*.ply``.

Meshes are sampled uniformly on their surface (trimesh, ``mesh_points`` points, seeded) and the
samples are cached in ``<cache_dir>/shapenet_meshes_<hash>.npy``, so a second run does not resample;
with ``normalize_meshes`` single mesh files are centred and scaled to a unit bounding-box diagonal
(as ShapeNetCore's ``model_normalized``). Meshes have no published split: the models are ordered by a
hash of their relative path and the last ``test_fraction`` of that order is held out. Parsed text
clouds are cached too (``shapenet_points_<hash>.npy``: parsing 2.7k files takes seconds).
``cache_dir`` default: ``<root>/.rotlearn_cache``, or ``~/.cache/rotlearn/...`` if root is read-only.

Points per cloud (``n_points``): ``null`` (default) keeps the first half of each cloud's points, as
the authors do (clouds keep their own sizes, 800-1450 points in the airplane benchmark); an integer
keeps the first ``n_points`` of every cloud (a cloud with fewer points fails, naming its file).

Protocol: one training iteration (batch) is one random training cloud rotated by
``rotations_per_batch`` (10) rotations ``Exp(a)``, ``a ~ N(0, I)``; ``batches_per_epoch`` (200) per
epoch, drawn afresh every epoch from ``(seed, epoch, rank)``. Test: ``test_rotations`` (100)
rotations of every held-out cloud, fixed by the seed, in batches of at most ``eval_batch_size``
rotations of one cloud. Validation (``val_source``): ``val_rotations`` rotations of each of the last
``n_val_clouds`` training clouds (at most a tenth of them), which are then not trained on (``train``, the
default: the split to
choose settings on), or of the first ``n_val_clouds`` held-out clouds (``test``: the paper's per-epoch
test curve, with every training cloud trained on; never choose settings on it). Input: the original and the rotated
cloud side by side, ``(N, 6) = [p_i, R p_i]``; target ``R``.

Shift study: with ``corrupt_fraction > 0``, ``test_corrupted`` is the test set with the last
``round(corrupt_fraction * test_rotations)`` rotations of every cloud corrupted by ``corruption`` at
``severity`` (:mod:`rotlearn.data.corruptions`), when read; batches carry ``corrupted`` flags.

Options and defaults: :class:`rotlearn.config_schema.ShapeNetConfig`.
"""
from __future__ import annotations

import io
import logging
import time
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from rotlearn.artifacts import atomic_path, digest, stat_digest
from rotlearn.config_schema import ShapeNetConfig, take_options
from rotlearn.data.base import (
    DATAMODULES,
    EpochStream,
    RotationDataModule,
    check_positive_int,
    check_range,
    first_epoch_batches,
    stream_generator,
    takes_options,
)
from rotlearn.data.corruptions import (
    POINT_CORRUPTIONS,
    check_severity,
    corrupt_points,
    cycled_kinds,
    sample_rng,
)
from rotlearn.data.images import DataFormatError, default_cache_dir
from rotlearn.so3 import rotvec_to_rotmat

log = logging.getLogger(__name__)

TRAIN_STREAM, VAL_STREAM, TEST_STREAM, CORRUPT_STREAM, MESH_STREAM = 0, 1, 2, 3, 4
#: data.val_source options: training clouds held out from training, or held-out test clouds (the paper's curve).
VAL_SOURCES = ("train", "test")
POINT_SUFFIXES = (".pts", ".xyz")
MESH_SUFFIXES = (".obj", ".off", ".ply")
SHAPENET_MESH = Path("models") / "model_normalized.obj"


def parse_point_file(path: Path) -> np.ndarray:
    """A text cloud, one ``x y z`` per line (blank lines allowed). Returns: (n, 3) float32."""
    try:
        text = path.read_text(errors="replace")
    except OSError as e:
        raise DataFormatError(f"point cloud {path} cannot be read: {e.strerror}") from None
    if not text.strip():
        raise DataFormatError(f"point cloud {path} is empty")
    try:
        values = np.loadtxt(io.StringIO(text), dtype=np.float32, ndmin=2, comments=None)
    except ValueError:
        values = None
    if values is not None and values.shape[1] == 3 and np.all(np.isfinite(values)):
        return values
    for line_no, line in enumerate(text.splitlines(), 1):  # slow path: name the bad line
        fields = line.split()
        if not fields:
            continue
        if len(fields) != 3:
            raise DataFormatError(f"{path} line {line_no}: expected 3 values 'x y z', found {len(fields)}")
        try:
            if not all(np.isfinite(float(v)) for v in fields):
                raise ValueError
        except ValueError:
            raise DataFormatError(f"{path} line {line_no}: not a finite number in {line.strip()!r}") from None
    raise DataFormatError(f"{path}: malformed point cloud")


def _save_atomic(path: Path, **arrays: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        np.savez(tmp, **arrays)


class Clouds:
    """Ragged clouds in one tensor: cloud ``i`` is ``points[offsets[i]:offsets[i + 1]]``."""

    def __init__(self, points: torch.Tensor, sizes: torch.Tensor, files: list[Path]):
        self.points = points
        self.sizes = sizes.long()
        self.offsets = torch.cat([torch.zeros(1, dtype=torch.long), self.sizes.cumsum(0)])
        self.files = files

    def __len__(self) -> int:
        return len(self.sizes)

    def __getitem__(self, i: int) -> torch.Tensor:
        return self.points[self.offsets[i]:self.offsets[i + 1]]

    def subset(self, indices) -> "Clouds":
        """The clouds at ``indices`` (in that order)."""
        idx = list(indices)
        parts = [self[i] for i in idx]
        return Clouds(torch.cat(parts) if parts else self.points[:0], self.sizes[idx], [self.files[i] for i in idx])

    def truncated(self, n_points: int | None) -> "Clouds":
        """The first ``n_points`` of every cloud, or (``None``) the first half of each."""
        keep = self.sizes // 2 if n_points is None else torch.full_like(self.sizes, n_points)
        short = torch.nonzero(self.sizes < keep).flatten()
        if len(short):
            i = int(short[0])
            raise DataFormatError(f"data.n_points={n_points} but {self.files[i]} has {int(self.sizes[i])} points "
                                  f"({len(short)} clouds have fewer)")
        if torch.any(keep < 1):
            i = int(torch.nonzero(keep < 1).flatten()[0])
            raise DataFormatError(f"{self.files[i]} has too few points ({int(self.sizes[i])})")
        parts = [self[i][:int(keep[i])] for i in range(len(self))]
        return Clouds(torch.cat(parts), keep, self.files)


def load_point_files(files: list[Path], cache_dir: Path | None) -> Clouds:
    """Parse text clouds (from the cache when it is current)."""
    cache = cache_dir / f"shapenet_points_{stat_digest(files, 'points-v2')}.npz" if cache_dir else None
    if cache is not None and cache.is_file():
        with np.load(cache) as z:
            return Clouds(torch.from_numpy(z["points"]), torch.from_numpy(z["sizes"]), files)
    t0 = time.perf_counter()
    arrays = [parse_point_file(f) for f in files]
    points = np.concatenate(arrays)
    sizes = np.array([len(a) for a in arrays], dtype=np.int64)
    log.info("parsed %d point clouds (%d points) in %.1fs", len(files), len(points), time.perf_counter() - t0)
    if cache is not None:
        _save_atomic(cache, points=points, sizes=sizes)
    return Clouds(torch.from_numpy(points), torch.from_numpy(sizes), files)


def sample_meshes(files: list[Path], n: int, seed: int, normalize: bool, cache_dir: Path | None) -> Clouds:
    """``n`` surface samples of each mesh (trimesh), cached."""
    key = stat_digest(files, f"mesh-v1|{n}|{seed}|{normalize}")
    cache = cache_dir / f"shapenet_meshes_{key}.npz" if cache_dir else None
    if cache is not None and cache.is_file():
        with np.load(cache) as z:
            return Clouds(torch.from_numpy(z["points"]), torch.from_numpy(z["sizes"]), files)
    import trimesh

    t0 = time.perf_counter()
    out = np.empty((len(files), n, 3), dtype=np.float32)
    for i, f in enumerate(files):
        try:
            mesh = trimesh.load(f, force="mesh", process=False)
        except Exception as e:  # trimesh raises many types for bad files
            raise DataFormatError(f"mesh {f} cannot be read: {type(e).__name__}: {e}") from None
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0 or not mesh.area > 0:
            raise DataFormatError(f"mesh {f} has no surface to sample (no faces or zero area)")
        rng_seed = int(np.random.SeedSequence([seed, MESH_STREAM, i]).generate_state(1)[0])
        pts, _ = trimesh.sample.sample_surface(mesh, n, seed=rng_seed)
        pts = np.asarray(pts, dtype=np.float64)
        if normalize:
            lo, hi = mesh.bounds
            pts = (pts - (lo + hi) / 2) / max(float(np.linalg.norm(hi - lo)), 1e-12)
        out[i] = pts
    log.info("sampled %d points on each of %d meshes in %.1fs", n, len(files), time.perf_counter() - t0)
    sizes = np.full(len(files), n, dtype=np.int64)
    points = out.reshape(-1, 3)
    if cache is not None:
        _save_atomic(cache, points=points, sizes=sizes)
    return Clouds(torch.from_numpy(points), torch.from_numpy(sizes), files)


def detect_layout(root: Path) -> tuple[str, list[Path], list[Path]]:
    """``(layout, train files, test files)``; layout is ``benchmark``, ``shapenetcore`` or ``meshes``
    (for the mesh layouts the test files are empty: the split is made by the caller)."""
    def listed(folder: Path, suffixes) -> list[Path]:
        return sorted(p for p in folder.iterdir() if p.suffix.lower() in suffixes and p.is_file())

    if (root / "points").is_dir() or (root / "points_test").is_dir():
        for sub in ("points", "points_test"):
            if not (root / sub).is_dir():
                raise DataFormatError(f"ShapeNet benchmark layout: {root / sub} not found (both points/ and "
                                      f"points_test/ are needed)")
        train, test = listed(root / "points", POINT_SUFFIXES), listed(root / "points_test", POINT_SUFFIXES)
        for sub, files in (("points", train), ("points_test", test)):
            if not files:
                raise DataFormatError(f"ShapeNet benchmark layout: no .pts or .xyz files in {root / sub}")
        return "benchmark", train, test
    core = sorted(root.glob(f"*/*/{SHAPENET_MESH.as_posix()}")) or sorted(root.glob(f"*/{SHAPENET_MESH.as_posix()}"))
    if core:
        return "shapenetcore", core, []
    meshes = listed(root, MESH_SUFFIXES)
    if meshes:
        return "meshes", meshes, []
    raise DataFormatError(
        f"data.root {root}: no point clouds or meshes found. Looked for {root}/points/*.pts|*.xyz with "
        f"{root}/points_test/ (the Zhou et al. benchmark), {root}/<synset>/<model_id>/{SHAPENET_MESH} "
        f"(ShapeNetCore), and {root}/*.obj|*.off|*.ply (single meshes)")


def split_by_hash(files: list[Path], root: Path, test_fraction: float) -> tuple[list[Path], list[Path]]:
    """A deterministic split independent of the file system's order: sort by a hash of the path."""
    keyed = sorted(files, key=lambda p: digest(p.relative_to(root).as_posix(), length=40))
    n_test = max(1, int(round(test_fraction * len(keyed))))
    if n_test >= len(keyed):
        raise DataFormatError(f"{root}: {len(keyed)} meshes are too few for a train/test split "
                              f"(data.test_fraction={test_fraction})")
    return sorted(keyed[:-n_test]), sorted(keyed[-n_test:])


def rotated_pairs(cloud: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    """(N, 3) cloud, (B, 3, 3) rotations -> (B, N, 6) ``[p_i, R p_i]``."""
    p = cloud.expand(len(R), *cloud.shape)
    return torch.cat([p, p @ R.mT], -1)


class _TrainEpoch(EpochStream):
    """One epoch of training batches: a random cloud per batch, rotated ``rotations_per_batch`` times."""

    def batches(self, g: torch.Generator):
        m = self.module
        nb, nr = m.batches_per_epoch, m.rotations_per_batch
        clouds = torch.randint(len(m.train_clouds), (nb,), generator=g)
        R = rotvec_to_rotmat(torch.randn(nb, nr, 3, generator=g))
        for b in range(nb):
            yield {"input": rotated_pairs(m.train_clouds[int(clouds[b])], R[b]), "target": R[b]}


class CloudCorruption(NamedTuple):
    """How a test set's samples are corrupted: ``kinds`` (n_clouds, n_rot) int64, an index into
    ``names`` (-1: clean); sample ``i`` (cloud-major) draws from ``sample_rng(key, i)``."""

    names: tuple[str, ...]
    severity: int
    kinds: torch.Tensor
    key: tuple[int, ...]


class _FixedRotations(Dataset):
    """Item ``k``: up to ``chunk`` of the fixed rotations of one cloud, as one batch (with
    ``corruption``, its corrupted samples corrupted when read, ``corrupted`` flags and the
    ``corruption`` type of each sample, -1 clean)."""

    def __init__(self, clouds: Clouds, R: torch.Tensor, chunk: int, corruption: CloudCorruption | None = None):
        self.clouds, self.R, self.corruption = clouds, R, corruption  # R: (n_clouds, n_rot, 3, 3)
        per = -(-R.shape[1] // chunk)
        self.items = [(c, j * chunk, min((j + 1) * chunk, R.shape[1])) for c in range(R.shape[0]) for j in range(per)]

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, k: int) -> dict[str, torch.Tensor]:
        """A batch: ``input`` (b, N, 6), ``target`` (b, 3, 3), ``cloud`` (b,) and ``index`` (b,), the
        sample's position in the whole set (cloud-major)."""
        c, a, b = self.items[k]
        R = self.R[c, a:b]
        first = c * self.R.shape[1] + a
        batch = {"input": rotated_pairs(self.clouds[c], R), "target": R, "cloud": torch.full((b - a,), c),
                 "index": torch.arange(first, first + b - a)}
        if self.corruption is not None:
            names, severity, kinds, key = self.corruption
            kinds = kinds[c, a:b]
            x = batch["input"]
            for r in torch.nonzero(kinds >= 0).flatten().tolist():
                rng = sample_rng(key, first + r)
                x[r] = torch.from_numpy(corrupt_points(x[r].numpy(), names[int(kinds[r])], severity, rng))
            batch["corrupted"] = kinds >= 0
            batch["corruption"] = kinds.clone()
        return batch


@DATAMODULES.register("shapenet")
@takes_options(ShapeNetConfig)
class ShapeNetDataModule(RotationDataModule):
    """Rotated ShapeNet point clouds (see the module docstring).

    Options (keywords; those not given take their defaults): :class:`rotlearn.config_schema.ShapeNetConfig`.
    """

    corruption_registry = POINT_CORRUPTIONS

    def __init__(self, **options: Any):
        o = take_options(ShapeNetConfig, options, "data module 'shapenet'")
        super().__init__()
        if o.root is None or str(o.root).strip() in ("", "???"):
            raise ValueError("data.root must be set to a ShapeNet folder (points/ + points_test/, or meshes)")
        self.root = Path(o.root).expanduser()
        if not self.root.is_dir():
            raise DataFormatError(f"data.root: ShapeNet folder {self.root} not found")
        self.n_points = None if o.n_points is None else check_positive_int("data.n_points", o.n_points)
        self.rotations_per_batch = check_positive_int("data.rotations_per_batch", o.rotations_per_batch)
        self.batches_per_epoch = check_positive_int("data.batches_per_epoch", o.batches_per_epoch)
        self.test_rotations = check_positive_int("data.test_rotations", o.test_rotations)
        self.val_rotations = check_positive_int("data.val_rotations", o.val_rotations)
        self.n_val_clouds = None if o.n_val_clouds is None else check_positive_int("data.n_val_clouds", o.n_val_clouds)
        self.eval_batch_size = check_positive_int("data.eval_batch_size", o.eval_batch_size)
        if o.val_source not in VAL_SOURCES:
            raise ValueError(f"data.val_source={o.val_source!r} is not valid; allowed: {', '.join(VAL_SOURCES)}")
        self.val_source = o.val_source
        self.mesh_points = check_positive_int("data.mesh_points", o.mesh_points)
        self.normalize_meshes = bool(o.normalize_meshes)
        self.test_fraction = check_range("data.test_fraction", o.test_fraction, 0.0, 1.0, low_open=True, high_open=True)
        self.cache_dir = (Path(o.cache_dir).expanduser() if o.cache_dir else default_cache_dir(self.root)) if o.cache else None
        self.seed = int(o.seed)
        self.corrupt_fraction = check_range("data.corrupt_fraction", o.corrupt_fraction, 0.0, 1.0)
        self.corruption = self.check_corruption(o.corruption)
        self.severity = check_severity(o.severity)
        self.layout, self.train_files, self.test_files = detect_layout(self.root)
        if self.layout != "benchmark":
            self.train_files, self.test_files = split_by_hash(self.train_files, self.root, self.test_fraction)
        self.train_clouds: Clouds | None = None
        self.test_clouds: Clouds | None = None

    @property
    def input_shape(self) -> tuple[int, int]:
        """``(N, 6)``; with ``n_points`` null, N is the smallest cloud's size (loads the clouds)."""
        if self.n_points is not None:
            return (self.n_points, 6)
        self.setup()
        return (int(min(self.train_clouds.sizes.min(), self.test_clouds.sizes.min())), 6)

    def _load(self, files: list[Path]) -> Clouds:
        if self.layout == "benchmark":
            return load_point_files(files, self.cache_dir)
        return sample_meshes(files, self.mesh_points, self.seed, self.normalize_meshes and self.layout == "meshes",
                             self.cache_dir)

    def prepare_data(self) -> None:
        self.setup()

    def setup(self, stage: str | None = None) -> None:
        if self.train_clouds is not None:
            return
        if self.layout == "benchmark":
            everything = self._load(self.train_files + self.test_files)
            n = len(self.train_files)
            full_train = Clouds(everything.points[:int(everything.offsets[n])], everything.sizes[:n], self.train_files)
            full_test = Clouds(everything.points[int(everything.offsets[n]):], everything.sizes[n:], self.test_files)
        else:
            everything = self._load(self.train_files + self.test_files)
            n = len(self.train_files)
            full_train = Clouds(everything.points[:n * self.mesh_points], everything.sizes[:n], self.train_files)
            full_test = Clouds(everything.points[n * self.mesh_points:], everything.sizes[n:], self.test_files)
        train_clouds = full_train.truncated(self.n_points)
        self.test_clouds = full_test.truncated(self.n_points)
        g = stream_generator(self.seed, TEST_STREAM)
        self._test_R = rotvec_to_rotmat(torch.randn(len(self.test_clouds), self.test_rotations, 3, generator=g))
        if self.val_source == "train":  # the last n_val_clouds training clouds, never trained on
            cap = max(1, len(train_clouds) // 10)  # at most a tenth of the training clouds
            n_val = cap if self.n_val_clouds is None else min(self.n_val_clouds, cap)
            if len(train_clouds) < 2:
                raise DataFormatError(f"data.val_source=train needs at least 2 training clouds, {self.root} has "
                                      f"{len(train_clouds)}")
            self.train_clouds = train_clouds.subset(range(len(train_clouds) - n_val))
            self.val_clouds = train_clouds.subset(range(len(train_clouds) - n_val, len(train_clouds)))
        else:  # the first n_val_clouds held-out test clouds, other rotations than the test's
            self.train_clouds = train_clouds
            n_val = len(self.test_clouds) if self.n_val_clouds is None else min(self.n_val_clouds, len(self.test_clouds))
            self.val_clouds = self.test_clouds.subset(range(n_val))
        g = stream_generator(self.seed, VAL_STREAM)
        self._val_R = rotvec_to_rotmat(torch.randn(n_val, self.val_rotations, 3, generator=g))
        log.info("ShapeNet (%s layout): %d training and %d held-out clouds, %d-%d points each", self.layout,
                 len(self.train_clouds), len(self.test_clouds), int(self.train_clouds.sizes.min()),
                 int(self.train_clouds.sizes.max()))

    def train_dataloader(self) -> DataLoader:
        self.setup()
        return DataLoader(_TrainEpoch(self, TRAIN_STREAM), batch_size=None)

    def ood_fit_dataloader(self) -> DataLoader:
        """The first epoch's training batches (epoch 0, rank 0) as drawn, whatever the trainer's state: one
        cloud's rotations per batch, as clouds differ in size (``data.n_points=null``)."""
        self.setup()
        return DataLoader(first_epoch_batches(_TrainEpoch(self, TRAIN_STREAM)), batch_size=None)

    def train_fingerprint(self) -> str:
        """Identifies the training stream: the training clouds, the protocol and the seed."""
        self.setup()
        return digest(stat_digest(self.train_files), self.layout, str(self.n_points), str(self.rotations_per_batch),
                      str(self.batches_per_epoch), str(self.mesh_points), str(self.normalize_meshes), str(self.seed),
                      self.val_source, str(self.n_val_clouds))

    def val_dataloader(self) -> DataLoader:
        self.setup()
        return DataLoader(_FixedRotations(self.val_clouds, self._val_R, self.eval_batch_size), batch_size=None)

    def test_dataloader(self) -> DataLoader:
        self.setup()
        return DataLoader(_FixedRotations(self.test_clouds, self._test_R, self.eval_batch_size), batch_size=None)

    @property
    def test_split_names(self) -> list[str]:
        return ["test", "test_corrupted"] if self.corrupt_fraction > 0 else ["test"]

    def test_dataloaders(self) -> dict[str, DataLoader]:
        """``{"test": ...}``, plus, when ``corrupt_fraction > 0``, ``"test_corrupted"``: the same samples,
        the last ``round(corrupt_fraction * test_rotations)`` rotations of every cloud corrupted
        (``corruption``'s types cycled over them, cloud-major) at ``severity``."""
        loaders = {"test": self.test_dataloader()}
        if self.corrupt_fraction > 0:
            n_rot = self.test_rotations
            last = torch.arange(n_rot) >= n_rot - round(self.corrupt_fraction * n_rot)
            corrupted = last.expand(len(self._test_R), n_rot)
            corruption = CloudCorruption(self.corruption, self.severity, cycled_kinds(corrupted, len(self.corruption)),
                                         (self.seed, CORRUPT_STREAM))
            loaders["test_corrupted"] = DataLoader(_FixedRotations(self.test_clouds, self._test_R, self.eval_batch_size,
                                                                   corruption), batch_size=None)
        return loaders
