"""OOD methods: per-sample scores (higher = less trusted) from a trained rotation model.

A method implements ``score(module, batch, params) -> (B,)``; ``prepare`` may train or load what
the method needs (the autoencoder, the ensemble's members, the bands of dt_band and sharpness). Thresholds are
fitted the same way for all methods: the ``q``-quantile of the scores on the training distribution
(``rotlearn.ood.metrics``; :meth:`OODMethod.threshold`). The methods: the belief of A (``dt``,
``dt_band``, ``entropy``), the frames' sharpness (``sharpness``), the autoencoder (``ae``) and the
epistemic baselines (``ensemble``, ``mcdropout``), which share one spread measure
(:func:`rotation_spread_deg`), and the combination rule ``any`` (:class:`AnyRule`: reject when any
member rejects). A new method subclasses ``OODMethod`` and registers itself; nothing else changes.
"""
from __future__ import annotations

import logging
import shutil
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch
from torch import nn

from rotlearn.artifacts import CONFIG_FILE, digest, read_config, read_metrics
from rotlearn.config_schema import AUTOENCODER_WIDTHS, SCHEMAS, AeOptions, EnsembleOptions, McDropoutOptions
from rotlearn.errors import FAILURE_STATUSES, UnknownOptionError
from rotlearn.ood.metrics import quantile_threshold
from rotlearn.registry import Registry
from rotlearn.representations import belief_representations
from rotlearn.so3 import angular_distance_deg, special_procrustes

OOD_METHODS: Registry["OODMethod"] = Registry("OOD method")
log = logging.getLogger(__name__)


class OODMethod:
    """Base class of OOD methods."""

    #: Human-readable label for tables and plots.
    label: str = ""

    @property
    def name(self) -> str:
        return type(self).registry_name  # type: ignore[attr-defined]

    def check_compatible(self, module, datamodule) -> None:
        """Raise ``ValueError`` (before any work) if the method cannot score this model or data."""

    def prepare(self, module, datamodule, out_dir, trainer=None) -> None:
        """Get ready to score (load or train auxiliary models) before the test loop of ``trainer``
        (the evaluation's trainer, on every DDP rank). Default: nothing to do."""

    def score(self, module, batch: dict[str, torch.Tensor], params: torch.Tensor) -> torch.Tensor:
        """(B,) scores of a batch, given the rotation model's outputs ``params`` (B, n_params)."""
        raise NotImplementedError

    def threshold(self, fit_scores: torch.Tensor, q: float) -> float:
        """The threshold at quantile ``q`` (samples with ``score <= threshold`` are kept), from the scores
        of the OOD fitting set: their ``q``-quantile (:func:`rotlearn.ood.quantile_threshold`)."""
        return quantile_threshold(fit_scores, q)


def fit_set_batches(module, datamodule, with_params: bool = True):
    """Yield ``(batch, params)`` over the OOD fitting set (``datamodule.ood_fit_dataloader()``): each batch's
    tensors on the module's device, ``params`` the model's outputs (None unless ``with_params``), computed
    in eval mode under ``torch.inference_mode``; the module's train / eval mode is restored afterwards."""
    was_training = module.training
    module.eval()
    try:
        with torch.inference_mode():
            for batch in datamodule.ood_fit_dataloader():
                batch = {k: v.to(module.device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}
                yield batch, (module(batch["input"]) if with_params else None)
    finally:
        module.train(was_training)


class BeliefScore(OODMethod):
    """Base of methods that score the belief of a belief representation (rep=A, fisher)."""

    def check_compatible(self, module, datamodule) -> None:
        if not module.rep.has_belief:
            raise ValueError(f"ood={self.name} scores a belief, and rep={module.rep.name!r} has none; representations "
                             f"with a belief: {', '.join(belief_representations())}")


@OOD_METHODS.register("dt")
class DispersionThresholding(BeliefScore):
    """Dispersion thresholding (the paper): the score is ``tr(Lambda) = 3 l1 - l2 - l3 - l4`` of the belief's A."""

    label = "DT"

    def score(self, module, batch, params):
        return module.rep.dispersion(params)


@OOD_METHODS.register("entropy")
class BeliefEntropy(BeliefScore):
    """The differential entropy of the belief (higher = more spread = less trusted)."""

    label = "entropy"

    def score(self, module, batch, params):
        return module.rep.entropy(params)


class TwoSidedBand(OODMethod):
    """Base of two-sided methods: keep samples whose :meth:`statistic` lies in the central band of the
    fitting set's.

    ``prepare`` collects the statistic on the OOD fitting set (one extra pass over it; the rotation
    model runs only if ``needs_params``); the score is :func:`two_sided_level` of a sample's statistic:
    ``|2 F(s) - 1|`` with ``F`` the fitting set's empirical CDF, so ``score <= t`` exactly when ``s`` is
    in the band of the ``(1 - t) / 2`` and ``(1 + t) / 2`` quantiles of the fitting statistics. The
    evaluation's threshold, the ``q``-quantile of the fitting scores, is then ``t ~ q``: ``ood.q`` keeps
    the central fraction ``q`` of the training distribution, rejecting samples on both sides of it.
    """

    #: Whether :meth:`statistic` reads the rotation model's outputs (``params``).
    needs_params: bool = True

    def __init__(self):
        self.fit_statistic: torch.Tensor | None = None

    def statistic(self, module, batch: dict[str, torch.Tensor], params: torch.Tensor | None) -> torch.Tensor:
        """(B,) the statistic whose band is kept (``params`` is None when ``needs_params`` is False)."""
        raise NotImplementedError

    def prepare(self, module, datamodule, out_dir, trainer=None) -> None:
        values = [self.statistic(module, batch, params).double().cpu()
                  for batch, params in fit_set_batches(module, datamodule, self.needs_params)]
        self.fit_statistic = torch.sort(torch.cat(values)).values
        if len(self.fit_statistic) < 2:
            raise ValueError(f"ood={self.name} needs at least 2 samples in the OOD fitting set")

    def score(self, module, batch, params):
        return two_sided_level(self.statistic(module, batch, params), self.fit_statistic).to(params.dtype)


@OOD_METHODS.register("dt_band")
class DispersionBand(BeliefScore, TwoSidedBand):
    """Two-sided DT: keep samples whose ``tr(Lambda)`` lies in the central band of the fitting set's
    (:class:`TwoSidedBand`): too certain samples are rejected as well as too uncertain ones."""

    label = "DT band"

    def statistic(self, module, batch, params):
        return module.rep.dispersion(params)


#: The 3 x 3 Laplacian kernel (OpenCV's ``cv2.Laplacian`` with ``ksize=1``).
LAPLACIAN_KERNEL = ((0.0, 1.0, 0.0), (1.0, -4.0, 1.0), (0.0, 1.0, 0.0))


def log_laplacian_variance(grey: torch.Tensor) -> torch.Tensor:
    """(N, 1, H, W) grey images (H, W >= 3) -> (N,) ``log var(L)`` of their Laplacian ``L`` on the interior
    (``H - 2`` x ``W - 2`` pixels), float64; a flat image (variance 0) counts as the smallest positive float64."""
    kernel = torch.tensor(LAPLACIAN_KERNEL, dtype=torch.float64, device=grey.device).view(1, 1, 3, 3)
    variance = torch.nn.functional.conv2d(grey.double(), kernel).flatten(1).var(1)
    return variance.clamp_min(torch.finfo(torch.float64).tiny).log()


def relative_sharpness(pair: torch.Tensor) -> torch.Tensor:
    """(B, 2c, H, W) two stacked frames -> (B,) the mean over the two frames of
    ``log var(L(g)) - log var(L(g_2))``, float64.

    ``g`` is a frame's grey image (the mean of its ``c`` channels), ``g_2`` the same at half resolution
    (2 x 2 means; an odd last row or column dropped), ``L`` the Laplacian (:func:`log_laplacian_variance`).
    The variance of the Laplacian is the usual focus measure (Pech-Pacheco et al., ICPR 2000); its ratio
    across two scales compares the finest detail with the next coarser one, so that it depends little on
    how much texture a scene has (natural images have nearly the same spectrum slope) and not at all on
    the frame's contrast (a gain cancels), but falls with blur and compression and rises with noise.
    H and W at least 6.
    """
    b, channels, h, w = pair.shape
    if channels % 2 or h < 6 or w < 6:
        raise ValueError(f"ood=sharpness needs image pairs (B, 2c, H, W) with H, W >= 6, got {tuple(pair.shape)}")
    grey = pair.double().reshape(b * 2, channels // 2, h, w).mean(1, keepdim=True)
    half = torch.nn.functional.avg_pool2d(grey, 2)
    return (log_laplacian_variance(grey) - log_laplacian_variance(half)).view(b, 2).mean(1)


@OOD_METHODS.register("sharpness")
class SharpnessBand(TwoSidedBand):
    """Image sharpness band: keep pairs whose :func:`relative_sharpness` lies in the central band of the
    training pairs' (:class:`TwoSidedBand`). It reads the frames, not the rotation model: it flags what
    changes the frames' finest detail against the next coarser scale (blur and compression: too smooth;
    noise: too sharp), whether or not the network's belief notices, and is blind to what keeps it (a
    change of brightness or contrast, erased or foreign regions). Image data only.
    """

    label = "sharpness"
    needs_params = False

    def check_compatible(self, module, datamodule) -> None:
        shape = tuple(datamodule.input_shape)
        if len(shape) != 3 or shape[0] % 2 or min(shape[1:]) < 6:
            raise ValueError(f"ood=sharpness needs image pairs (input (2c, H, W), H and W at least 6); "
                             f"data={datamodule.name!r} gives input_shape {shape}")

    def statistic(self, module, batch, params):
        return relative_sharpness(batch["input"])


def two_sided_level(values: torch.Tensor, fit_sorted: torch.Tensor) -> torch.Tensor:
    """(N,) values, (M,) ascending fitting values (M >= 2) -> (N,) two-sided quantile levels.

    Inside ``[fit[0], fit[-1]]``: ``|2 F(x) - 1|`` in [0, 1] (0 at the median), ``F`` the inverse of
    ``torch.quantile``'s linear interpolation (``F(fit[i]) = i / (M - 1)``; a value repeated in the
    fitting set takes the level of its positions closest to the median), so that ``level <= t`` iff
    ``quantile(fit, (1 - t) / 2) <= x <= quantile(fit, (1 + t) / 2)``. Outside: ``1 + distance to the
    range / its width``, increasing with the distance on both sides. Computed in float64.
    """
    fit = fit_sorted.to(values.device, torch.float64)
    x = values.double()
    m = len(fit)
    left = torch.searchsorted(fit, x)  # first fit >= x
    right = torch.searchsorted(fit, x, right=True)  # first fit > x
    k = (left - 1).clamp(0, m - 2)
    gap = fit[k + 1] - fit[k]
    interp = (k + ((x - fit[k]) / torch.where(gap > 0, gap, 1.0)).clamp(0, 1)) / (m - 1)
    exact = right > left  # x equals fit[left:right]
    lo = torch.where(exact, left.double() / (m - 1), interp)
    hi = torch.where(exact, (right - 1).double() / (m - 1), interp)
    level = (2 * torch.clamp(torch.full_like(x, 0.5), lo, hi) - 1).abs()
    outside = (x - fit[-1]).clamp_min(0) + (fit[0] - x).clamp_min(0)
    width = (fit[-1] - fit[0]).clamp_min(torch.finfo(torch.float64).tiny)
    return torch.where(outside > 0, 1 + outside / width, level)


def build_ood_method(name: str, **kwargs) -> OODMethod:
    """Build the OOD method registered as ``name`` (dt, ae, ...)."""
    return OOD_METHODS.build(name, **kwargs)


@OOD_METHODS.register("ae")
class AutoencoderRejection(OODMethod):
    """The autoencoder baseline: the score is the L1 reconstruction error of the first image.

    Defaults: :class:`rotlearn.config_schema.AeOptions` (the ``ood=ae`` config). Args:
        ckpt_path: a checkpoint of ``python train.py task=autoencoder ...``; if null, an autoencoder
            is trained on demand on the training pairs (``epochs``, ``lr``, ``widths``) and saved as
            ``<eval dir>/autoencoder.ckpt``.
        epochs, lr, widths: the on-demand training.
        share_dir: where on-demand autoencoders are kept and reused, as
            ``autoencoder_<key>.ckpt`` with ``key`` a hash of the training stream (frames, pairs,
            batch size, seed) and of ``epochs``, ``lr`` and ``widths``: a sweep's runs over
            representations then train one autoencoder per training set instead of one each.
            ``None``: every evaluation trains its own.
    """

    label = "AE"

    def __init__(self, ckpt_path: str | None = AeOptions.ckpt_path, epochs: int = AeOptions.epochs,
                 lr: float = AeOptions.lr, widths: tuple[int, ...] = AUTOENCODER_WIDTHS,
                 share_dir: str | None = AeOptions.share_dir):
        self.ckpt_path, self.epochs, self.lr, self.widths = ckpt_path, int(epochs), float(lr), tuple(widths)
        if self.epochs <= 0:
            raise ValueError(f"ood.epochs must be a positive integer, got {epochs!r}")
        self.share_dir = Path(share_dir).expanduser() if share_dir else None
        self.autoencoder = None

    def check_compatible(self, module, datamodule) -> None:
        if len(datamodule.input_shape) != 3:
            raise ValueError(f"ood=ae needs image data (input (C, H, W)); data={datamodule.name!r} gives "
                             f"input_shape {tuple(datamodule.input_shape)}")
        if self.ckpt_path is not None:
            if not Path(self.ckpt_path).exists():
                raise FileNotFoundError(f"ood.ckpt_path={self.ckpt_path!r} does not exist")

    def prepare(self, module, datamodule, out_dir, trainer=None) -> None:
        from rotlearn.models.autoencoder import AutoencoderModule

        path = self.ckpt_path
        shared = self.shared_path(datamodule)
        if path is None and shared is not None and shared.is_file():
            log.info("ood=ae: reusing the autoencoder trained on the same training set: %s", shared)
            path = shared
        if path is None:
            path = Path(out_dir) / "autoencoder.ckpt"
            distributed = trainer is not None and trainer.world_size > 1
            if not distributed or trainer.is_global_zero:  # one rank trains, the others load its checkpoint
                self.train_autoencoder(datamodule, path, module.device.type, shared)
            if distributed:
                trainer.strategy.barrier("ood_ae_trained")
        self.autoencoder = AutoencoderModule.load_from_checkpoint(path, map_location=module.device)
        self.autoencoder.eval()

    def train_autoencoder(self, datamodule, path: Path, accelerator: str, shared: Path | None) -> None:
        """Train an autoencoder of ``epochs`` on the training pairs; save it to ``path`` (and ``shared``)."""
        from rotlearn.artifacts import atomic_path
        from rotlearn.models.autoencoder import fit_autoencoder
        from rotlearn.trainer import make_trainer

        trainer = make_trainer({"max_epochs": self.epochs, "accelerator": accelerator, "devices": 1,
                                "default_root_dir": str(path.parent), "enable_checkpointing": False,
                                "enable_model_summary": False, "enable_progress_bar": False,
                                "limit_val_batches": 0})
        fit_autoencoder(trainer, datamodule, self.widths, self.lr)
        trainer.save_checkpoint(path)
        if shared is not None:  # a parallel run never reads half a file
            with atomic_path(shared) as tmp:
                shutil.copyfile(path, tmp)

    def shared_path(self, datamodule) -> Path | None:
        """``<share_dir>/autoencoder_<key>.ckpt`` for this training set and these options, or None."""
        if self.share_dir is None or not hasattr(datamodule, "train_fingerprint"):
            return None
        spec = f"{datamodule.train_fingerprint()}|{tuple(datamodule.input_shape)}|{self.epochs}|{self.lr}|{self.widths}"
        return self.share_dir / f"autoencoder_{digest(spec)}.ckpt"

    def score(self, module, batch, params):
        if self.autoencoder.device != batch["input"].device:
            self.autoencoder.to(batch["input"].device)
        return self.autoencoder(batch["input"])


def rotation_spread_deg(rotations: torch.Tensor) -> torch.Tensor:
    """(K, B, 3, 3) K rotations of each of B samples -> (B,) their spread, degrees.

    The mean geodesic angle of the K rotations to their chordal L2 mean, the projection of their
    average matrix onto SO(3) (:func:`rotlearn.so3.special_procrustes`); 0 when they agree.
    Computed in float64.
    """
    R = rotations.double()
    mean = special_procrustes(R.mean(0))
    return angular_distance_deg(R, mean.expand_as(R)).mean(0)


#: The checkpoint of each run of a sweep that ``ood.sweep_dir`` takes (every run writes it; best-*.ckpt
#: needs validation).
LAST_CHECKPOINT = Path("checkpoints") / "last.ckpt"


def sweep_checkpoints(sweep_dir: Path) -> list[Path]:
    """``<run>/checkpoints/last.ckpt`` of each finished run of a multirun directory, in name order.

    A run is a folder with ``config.yaml``; it is finished when it has that checkpoint and a
    ``metrics.json`` that is not a failure record (``status`` failed or invalid_config). Others are skipped with a warning.
    """
    if not sweep_dir.is_dir():
        raise FileNotFoundError(f"ood.sweep_dir={str(sweep_dir)!r} is not a directory")
    found = []
    for run in sorted(p for p in sweep_dir.iterdir() if (p / CONFIG_FILE).is_file()):
        metrics = read_metrics(run)
        if not (run / LAST_CHECKPOINT).is_file() or metrics is None or metrics.get("status") in FAILURE_STATUSES:
            log.warning("ood.sweep_dir: skipping %s (not a finished run with %s)", run, LAST_CHECKPOINT)
            continue
        found.append(run / LAST_CHECKPOINT)
    if not found:
        raise ValueError(f"ood.sweep_dir={str(sweep_dir)!r} has no finished run with {LAST_CHECKPOINT}")
    return found


def evaluated_run(out_dir: Path) -> tuple[Path | None, Path | None]:
    """``(checkpoint, run directory)`` of the model an evaluation writing to ``out_dir`` scores.

    eval.py: ``ckpt_path`` of ``<out_dir>/config.yaml`` and the run it belongs to; train.py: no
    checkpoint (the model in memory) and ``out_dir`` itself. The run is None without a config.yaml.
    """
    cfg = read_config(out_dir)
    ckpt = cfg.get("ckpt_path") if cfg is not None else None
    if ckpt and Path(ckpt).is_file():
        ckpt = Path(ckpt).resolve()
        run = ckpt.parent.parent
    else:
        ckpt, run = None, out_dir.resolve()
    return ckpt, run if (run / CONFIG_FILE).is_file() else None


def first_difference(theirs: Mapping[str, Any], ours: Mapping[str, Any], skip: tuple[str, ...] = ()) -> str | None:
    """The first key (sorted) set in both mappings, not in ``skip``, whose values differ; None if none."""
    return next((k for k in sorted(set(theirs) & set(ours) - set(skip)) if theirs[k] != ours[k]), None)


def _plain(node: Any) -> dict[str, Any]:
    from omegaconf import OmegaConf

    return OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else dict(node or {})


@OOD_METHODS.register("ensemble")
class EnsembleDisagreement(OODMethod):
    """Deep ensemble: the score is the members' disagreement, :func:`rotation_spread_deg` (degrees).

    The evaluated model is always a member; the others are the checkpoints of ``members`` and
    ``last.ckpt`` of each finished run of ``sweep_dir`` (:func:`sweep_checkpoints`), each once, without
    the evaluated model itself: its checkpoint (eval.py) and any other checkpoint of its run (eval.py:
    the run of ``ckpt_path``; train.py: the run being trained). K = 1 + the others, at least 2.
    Members must share the evaluated model's representation (``rep``, its options), input shape and
    data config (``data.*`` but ``seed``: a sweep's members differ by their seed); their networks
    may differ. A member's data config is its run's config.yaml, compared with the evaluated model's
    run (or, without one, with the first member's); a member without a run config is loaded with a
    warning. Members are loaded once, in ``prepare``, onto the module's device, in eval mode; the
    score costs one forward pass per other member.

    Defaults: :class:`rotlearn.config_schema.EnsembleOptions`.
    """

    label = "ensemble"

    def __init__(self, members: list[str] | None = EnsembleOptions.members,
                 sweep_dir: str | None = EnsembleOptions.sweep_dir):
        self.member_paths = [Path(p).expanduser() for p in members or []]
        self.sweep_dir = Path(sweep_dir).expanduser() if sweep_dir else None
        self.members: list[Any] = []

    def candidates(self) -> list[Path]:
        """The resolved checkpoints of ``members`` and ``sweep_dir``, each once, in that order."""
        for p in self.member_paths:
            if not p.is_file():
                raise FileNotFoundError(f"ood.members: {str(p)!r} does not exist")
        paths = self.member_paths + (sweep_checkpoints(self.sweep_dir) if self.sweep_dir else [])
        return list(dict.fromkeys(p.resolve() for p in paths))

    def check_rep(self, member: Path, rep: str, rep_kwargs: Mapping[str, Any], hparams: Mapping[str, Any]) -> None:
        """``ValueError`` naming ``member`` and the key if its representation is not the evaluated model's."""
        ours = _plain(hparams.get("rep_kwargs"))
        if rep != hparams["rep"]:
            key, theirs, mine = "rep", rep, hparams["rep"]
        else:
            key = first_difference(rep_kwargs, ours)
            if key is None:
                return
            key, theirs, mine = f"rep.{key}", rep_kwargs[key], ours[key]
        raise ValueError(f"ood=ensemble: member {member} was trained with {key}={theirs!r}, "
                         f"the evaluated model with {key}={mine!r}")

    def check_compatible(self, module, datamodule) -> None:
        paths = self.candidates()
        if not paths:
            raise ValueError("ood=ensemble needs members: ood.members=[a.ckpt,...] or ood.sweep_dir=<multirun dir>")
        for p in paths:  # what each run's config.yaml tells before anything is loaded
            cfg = read_config(p.parent.parent)
            if cfg is None or "rep" not in cfg or "data" not in cfg:
                continue
            rep = _plain(cfg.rep)
            self.check_rep(p, rep.pop("name"), rep, module.hparams)
            if cfg.data.name != datamodule.name:
                raise ValueError(f"ood=ensemble: member {p} was trained with data={cfg.data.name!r}, "
                                 f"the evaluation runs data={datamodule.name!r}")

    def prepare(self, module, datamodule, out_dir, trainer=None) -> None:
        from rotlearn.module import load_rotation_module

        ckpt, run = evaluated_run(Path(out_dir))
        paths = [p for p in self.candidates() if p != ckpt and p.parent.parent != run]
        if not paths:
            raise ValueError("ood=ensemble: no member besides the evaluated model (its own checkpoints do not count)")
        run_cfg = read_config(run) if run is not None else None
        reference = _plain(run_cfg.data) if run_cfg is not None and "data" in run_cfg else None
        reference_name = "the evaluated model"
        self.members = []
        for p in paths:
            cfg = read_config(p.parent.parent)
            if cfg is None or "data" not in cfg:
                log.warning("ood=ensemble: member %s has no run config.yaml; its data config is not checked", p)
            else:
                data = _plain(cfg.data)
                if reference is None:
                    reference, reference_name = data, f"member {p}"
                key = first_difference(data, reference, skip=("seed",))
                if key is not None:
                    raise ValueError(f"ood=ensemble: member {p} was trained with data.{key}={data[key]!r}, "
                                     f"{reference_name} with data.{key}={reference[key]!r}")
            member = load_rotation_module(p, map_location=module.device)
            self.check_rep(p, member.hparams.rep, _plain(member.hparams.get("rep_kwargs")), module.hparams)
            if tuple(member.hparams.input_shape) != tuple(module.hparams.input_shape):
                raise ValueError(f"ood=ensemble: member {p} takes inputs of shape {tuple(member.hparams.input_shape)}, "
                                 f"the evaluated model {tuple(module.hparams.input_shape)}")
            self.members.append(member.eval().requires_grad_(False))
        log.info("ood=ensemble: K = %d members (the evaluated model and %s)", 1 + len(paths), ", ".join(map(str, paths)))

    def score(self, module, batch, params):
        x = batch["input"]
        rotations = [module.rep.to_rotmat(params)]
        for member in self.members:
            if member.device != x.device:
                member.to(x.device)
            rotations.append(member.rep.to_rotmat(member(x)))
        return rotation_spread_deg(torch.stack(rotations)).to(params.dtype)


#: The modules that MC dropout switches to train mode during its passes.
DROPOUT_TYPES = (nn.Dropout, nn.Dropout1d, nn.Dropout2d, nn.Dropout3d, nn.AlphaDropout, nn.FeatureAlphaDropout)


def dropout_modules(module: nn.Module) -> list[nn.Module]:
    """The dropout modules of ``module`` with a probability > 0."""
    return [m for m in module.modules() if isinstance(m, DROPOUT_TYPES) and m.p > 0]


@OOD_METHODS.register("mcdropout")
class McDropout(OODMethod):
    """MC dropout: the score is the spread (:func:`rotation_spread_deg`, degrees, as the ensemble's)
    of ``passes`` forward passes with dropout on.

    Only the dropout modules are switched to train mode during the passes (BatchNorm and the rest
    stay in eval mode). The masks are drawn from the global RNG seeded per batch from ``seed`` and
    the batch's first sample index, inside ``torch.random.fork_rng`` (the RNG state outside is
    untouched): the scores are deterministic. Needs a network with dropout (``model.dropout > 0``).
    Costs ``passes`` forward passes per batch. Defaults: :class:`rotlearn.config_schema.McDropoutOptions`.
    """

    label = "MC dropout"

    def __init__(self, passes: int = McDropoutOptions.passes, seed: int = McDropoutOptions.seed):
        if isinstance(passes, bool) or not isinstance(passes, (int, np.integer)) or passes < 2:
            raise ValueError(f"ood.passes must be an integer >= 2, got {passes!r}")
        self.passes, self.seed = int(passes), int(seed)

    def check_compatible(self, module, datamodule) -> None:
        if not dropout_modules(module):
            raise ValueError("ood=mcdropout needs a network with dropout and this one has none: train it with "
                             "model.dropout=0.1 (or another value in (0, 1))")

    def batch_seed(self, batch: dict[str, torch.Tensor]) -> int:
        """The seed of a batch's masks: from ``seed`` and the batch's first sample index."""
        first = int(batch["index"][0]) if "index" in batch else 0
        return int(np.random.SeedSequence([self.seed, first]).generate_state(1, dtype=np.uint64)[0])

    def score(self, module, batch, params):
        x = batch["input"]
        drops = dropout_modules(module)
        modes = [m.training for m in drops]
        accelerator = x.device.type != "cpu"
        rotations = []
        with torch.random.fork_rng(devices=[x.device] if accelerator else [],
                                   device_type=x.device.type if accelerator else None):
            torch.manual_seed(self.batch_seed(batch))
            try:
                for m in drops:
                    m.train()
                for _ in range(self.passes):
                    rotations.append(module.rep.to_rotmat(module(x)))
            finally:
                for m, mode in zip(drops, modes):
                    m.train(mode)
        return rotation_spread_deg(torch.stack(rotations)).to(params.dtype)


# --------------------------------------------------------------------------------------------------
# The combination rule
# --------------------------------------------------------------------------------------------------

def quantile_level(values: torch.Tensor, fit_sorted: torch.Tensor) -> torch.Tensor:
    """(N,) values, (M,) ascending fitting values (M >= 2) -> (N,) their one-sided quantile levels.

    Inside ``[fit[0], fit[-1]]``: the empirical CDF level ``F(x)`` in [0, 1] as the inverse of
    ``torch.quantile``'s linear interpolation: the smallest ``t`` with ``quantile(fit, t) >= x``
    (``F(fit[i]) = i / (M - 1)``, a repeated value taking its first position), so that ``F(x) <= t``
    iff ``x <= quantile(fit, t)`` for every ``t`` in [0, 1]. Beyond the range it keeps growing with
    ``x``: ``1 + (x - fit[-1]) / width`` above, ``(x - fit[0]) / width`` (negative) below, ``width``
    the range's: the order of the values is kept (for AUROC and AURC). Computed in float64.
    """
    fit = fit_sorted.to(values.device, torch.float64)
    x = values.double()
    m = len(fit)
    left = torch.searchsorted(fit, x)  # first fit >= x
    exact = (left < m) & (fit[left.clamp(max=m - 1)] == x)
    k = (left - 1).clamp(0, m - 2)
    gap = fit[k + 1] - fit[k]
    interp = (k + ((x - fit[k]) / torch.where(gap > 0, gap, 1.0)).clamp(0, 1)) / (m - 1)
    level = torch.where(exact, left.double() / (m - 1), interp)
    width = (fit[-1] - fit[0]).clamp_min(torch.finfo(torch.float64).tiny)
    level = torch.where(x > fit[-1], 1 + (x - fit[-1]) / width, level)
    return torch.where(x < fit[0], (x - fit[0]) / width, level)


@OOD_METHODS.register("any")
class AnyRule(OODMethod):
    """The combination rule: a sample is rejected when any member method rejects it at its own threshold.

    At quantile ``q`` (``ood.q``, the same for every member) member ``m`` rejects a sample whose score
    is above its own threshold, the ``q``-quantile of its scores on the OOD fitting set; the rule keeps
    a sample only if every member keeps it. Its score, for AUROC and AURC, is consistent with that:
    the largest of the members' quantile levels (:func:`quantile_level`: where a sample's score lies in
    the member's fitting scores, 0 at their minimum, 1 at their maximum), and its threshold at ``q``
    is ``q`` itself (:meth:`threshold`, not a quantile of its own fitting scores), so that ``score <= q``
    iff every member's score is at most its ``q``-quantile. On the fitting set the rule keeps at most
    the fraction ``q`` (exactly ``q`` for a single member), less where the members reject different samples.

    Members are built from their own options (``ood.<method>``: the ensemble's ``members`` or
    ``sweep_dir``, the autoencoder's training, ...; their ``q`` is not used) and checked as on their
    own: a member that does not apply fails :meth:`check_compatible`, naming it. ``prepare`` prepares
    every member and collects its scores on the fitting set (one extra pass over it); each batch
    then costs what its members cost.

    Args:
        methods: the member methods' names, at least two, each once (not ``any`` or ``all``).
        **options: ``<method>=<its options>`` (a mapping), for members and others alike (those of
            methods not in ``methods`` are ignored: the config holds a node for every method).
    """

    def __init__(self, methods: list[str] | None = None, **options: Any):
        unknown = sorted(set(options) - set(OOD_METHODS.names()))
        if unknown:
            raise UnknownOptionError(f"OOD method 'any' has no option {', '.join(map(repr, unknown))}; its options: q, "
                            f"methods, and one per method ({', '.join(OOD_METHODS.names())})")
        self.members: list[OODMethod] = []
        if methods is not None:
            if isinstance(methods, str) or not isinstance(methods, (list, tuple)):
                raise ValueError(f"ood.methods must be a list of OOD methods, e.g. [dt,ensemble], got {methods!r}")
            valid = [n for n in OOD_METHODS.names() if n != self.registry_name]
            for name in methods:
                if name not in valid:
                    raise ValueError(f"ood.methods: {name!r} is not a method ood=any can combine; valid: "
                                     f"{', '.join(valid)}")
            if len(set(methods)) != len(methods) or len(methods) < 2:
                raise ValueError(f"ood.methods must name at least two different methods, got {list(methods)!r}")
            for name in methods:
                opts = dict(_plain(options.get(name)))
                q, default = opts.pop("q", None), _default_q(name)
                if q is not None and q != default:
                    log.warning("ood=any: ood.%s.q=%r is not used: ood.q applies to every member", name, q)
                self.members.append(build_ood_method(name, **opts))
        self.fit_scores: dict[str, torch.Tensor] = {}

    @classmethod
    def of(cls, members: list[OODMethod]) -> "AnyRule":
        """The rule over already built methods (from Python: any ``OODMethod`` instances with distinct names)."""
        if len({m.name for m in members}) != len(members) or len(members) < 2:
            raise ValueError("AnyRule.of needs at least two methods with different names")
        rule = cls()
        rule.members = list(members)
        return rule

    @property
    def label(self) -> str:  # type: ignore[override]
        return "any(" + ", ".join(m.label or m.name for m in self.members) + ")"

    def check_compatible(self, module, datamodule) -> None:
        if not self.members:
            raise ValueError("ood=any needs the methods to combine: ood.methods=[dt,ensemble] (ood=all: "
                             "ood.any.methods=[...]), their options in ood.<method>")
        failed = []
        for member in self.members:
            try:
                member.check_compatible(module, datamodule)
            except ValueError as err:
                failed.append(f"{member.name} ({err})")
        if failed:
            raise ValueError(f"ood=any: {'a member does' if len(failed) == 1 else 'members do'} not apply: "
                             + "; ".join(failed))

    def prepare(self, module, datamodule, out_dir, trainer=None) -> None:
        for member in self.members:
            member.prepare(module, datamodule, out_dir, trainer)
        scores: dict[str, list[torch.Tensor]] = {m.name: [] for m in self.members}
        for batch, params in fit_set_batches(module, datamodule):
            for member in self.members:
                scores[member.name].append(member.score(module, batch, params).double().cpu())
        self.fit_scores = {name: torch.sort(torch.cat(v)).values for name, v in scores.items()}
        if any(len(v) < 2 for v in self.fit_scores.values()):
            raise ValueError("ood=any needs at least 2 samples in the OOD fitting set")

    def member_levels(self, module, batch, params) -> torch.Tensor:
        """(K, B) float64: each member's :func:`quantile_level` of the batch's scores, in ``members`` order."""
        return torch.stack([quantile_level(m.score(module, batch, params), self.fit_scores[m.name])
                            for m in self.members])

    def score(self, module, batch, params):
        return self.member_levels(module, batch, params).amax(0)  # float64: compared with q exactly

    def threshold(self, fit_scores: torch.Tensor, q: float) -> float:
        """``q``: a sample is kept iff every member's level is at most ``q`` (see the class docstring)."""
        quantile_threshold(fit_scores, q)  # the same checks as every method's (q in (0, 1], a fitting set)
        return float(q)


def _default_q(name: str) -> Any:
    """The default ``q`` of OOD method ``name``'s config (its schema in :mod:`rotlearn.config_schema`)."""
    schema = SCHEMAS["ood"].get(name)
    return getattr(schema, "q", None) if schema is not None else None
