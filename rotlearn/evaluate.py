"""Evaluation with OOD rejection: what ``eval.py`` runs, and ``train.py`` after training with ``ood=...``.

For each test split (``test``, ``test_corrupted``, ...) of the data module: the errors of the
model and, for each OOD method, the kept fraction, the error of the kept samples, precision /
recall of clean samples and the AUROC of the score, with thresholds fitted as quantiles of the
scores on the training distribution. Writes risk-coverage curves (CSV) and plots.
"""
from __future__ import annotations

import csv
import logging
from pathlib import Path
from typing import Any, Iterable

import torch
from omegaconf import DictConfig, OmegaConf

from rotlearn.data import build_datamodule
from rotlearn.module import RotationModule, error_summary
from rotlearn.ood import build_ood_method, quantile_threshold, rejection_metrics, risk_coverage
from rotlearn.ood.methods import OOD_METHODS, OODMethod
from rotlearn.so3 import angular_distance_deg, bingham_hdr_mass, bingham_nll, rotmat_to_unitquat

log = logging.getLogger(__name__)

#: Samples per target for the highest-density-region mass (calibration); its error is ~ 0.5 / sqrt(n).
HDR_SAMPLES = 1024


def parse_quantiles(q: Any, key: str = "ood.q") -> list[float]:
    """``q`` (a number or a list) as a list of floats in (0, 1], or ``ValueError`` naming ``key``."""
    values = list(q) if isinstance(q, (list, tuple)) or OmegaConf.is_list(q) else [q]
    if not values:
        raise ValueError(f"{key} is empty; give a quantile in (0, 1] or a list of them")
    out = []
    for v in values:
        try:
            f = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"{key} must be a number in (0, 1] or a list of them, got {q!r}") from None
        if not 0 < f <= 1:
            raise ValueError(f"{key} must be in (0, 1], got {v!r}")
        out.append(f)
    return out


def build_ood_methods(ood_cfg: DictConfig | dict | None, module: RotationModule, datamodule) -> list[tuple[OODMethod, list[float]]]:
    """The configured OOD methods with their quantiles; ``all`` picks every applicable method.

    Raises ``ValueError`` before any work if a named method cannot score this model or data.
    """
    cfg = OmegaConf.to_container(ood_cfg, resolve=True) if OmegaConf.is_config(ood_cfg) else dict(ood_cfg or {})
    name = cfg.pop("name", "none")
    if name == "none":
        return []
    if name == "all":
        chosen = []
        for method_name in OOD_METHODS.names():
            opts = dict(cfg.get(method_name) or {})
            q = parse_quantiles(cfg["q"] if cfg.get("q") is not None else opts.pop("q", 1.0), f"ood.{method_name}.q")
            opts.pop("q", None)
            method = build_ood_method(method_name, **opts)
            try:
                method.check_compatible(module, datamodule)
            except ValueError as err:
                log.info("ood=all: skipping %s (%s)", method_name, err)
                continue
            chosen.append((method, q))
        return chosen
    q = parse_quantiles(cfg.pop("q", 0.75))
    method = build_ood_method(name, **cfg)
    method.check_compatible(module, datamodule)
    return [(method, q)]


CALIBRATION_LEVELS = torch.linspace(0.05, 0.95, 19, dtype=torch.float64)


def belief_scores(rep, params: torch.Tensor, target_R: torch.Tensor, generator: torch.Generator | None) -> dict[str, torch.Tensor]:
    """Per-sample uncertainty of a Bingham belief: dispersion ``tr(Lambda)``, entropy, NLL of the
    target and, given a ``generator``, the target's highest-density-region mass (sampled; calibration)."""
    A = rep.to_symmat(params)
    q_gt = rotmat_to_unitquat(target_R)
    out = {"dispersion": rep.dispersion(params), "entropy": rep.entropy(params), "nll": bingham_nll(A, q_gt)}
    if generator is not None:
        out["hdr_mass"] = bingham_hdr_mass(A, q_gt, n_samples=HDR_SAMPLES, generator=generator)
    return out


def calibration_curve(hdr_mass: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Reliability: for each level x, the fraction of targets inside the belief's x-HDR.

    A target is inside the x-HDR when the mass of the region denser than it is <= x. Returns
    ``(levels, fractions)``; a calibrated belief has ``fractions == levels``.
    """
    levels = CALIBRATION_LEVELS
    return levels, (hdr_mass.double()[None, :] <= levels[:, None]).double().mean(1)


@torch.no_grad()
def predict(module: RotationModule, loader: Iterable, methods: list[OODMethod], seed: int = 0,
            calibration: bool = True) -> dict[str, torch.Tensor]:
    """Run the model (and each method's scorer) over ``loader``; per-sample results on the CPU.

    Returns ``{"err_deg": (N,), "corrupted": (N,) bool, "score/<method>": (N,)}``, plus for a belief
    (rep A) ``"dispersion"``, ``"entropy"``, ``"nll"`` and, with ``calibration`` (sampled with
    ``seed``), ``"hdr_mass"`` (N,).
    """
    module.eval()
    generator = torch.Generator(device=module.device).manual_seed(seed) if calibration else None
    chunks: dict[str, list[torch.Tensor]] = {}
    for batch in loader:
        batch = {k: v.to(module.device) if torch.is_tensor(v) else v for k, v in batch.items()}
        params = module(batch["input"])
        pred_R = module.rep.to_rotmat(params)
        out = {"err_deg": angular_distance_deg(pred_R, batch["target"]),
               "corrupted": batch.get("corrupted", torch.zeros(len(params), dtype=torch.bool, device=params.device))}
        if module.rep.has_belief:
            out.update(belief_scores(module.rep, params, batch["target"], generator))
        for m in methods:
            out[f"score/{m.name}"] = m.score(module, batch, params)
        for k, v in out.items():
            chunks.setdefault(k, []).append(v.detach().cpu())
    if not chunks:
        raise ValueError("the evaluation set is empty")
    return {k: torch.cat(v) for k, v in chunks.items()}


def split_error_metrics(module: RotationModule, datamodule, skip: tuple[str, ...] = ("test",)) -> dict[str, float]:
    """``<split>/err_*_deg`` of every named test split of a set-up ``datamodule`` other than ``skip``."""
    metrics: dict[str, float] = {}
    for split, loader in datamodule.test_dataloaders().items():
        if split not in skip:
            metrics.update(error_summary(predict(module, loader, [], calibration=False)["err_deg"], split))
    return metrics


def ood_metric_key(split: str, method: str, q: float, primary: bool, metric: str) -> str:
    """``<split>/<method>/<metric>`` for the headline quantile, ``<split>/<method>@q<q>/<metric>`` otherwise."""
    return f"{split}/{method}/{metric}" if primary else f"{split}/{method}@q{q:g}/{metric}"


def evaluate_model(module: RotationModule, datamodule, ood_cfg, out_dir: Path, plots: bool = True) -> dict[str, Any]:
    """Errors and OOD rejection metrics of ``module`` on every test split of ``datamodule``.

    Writes ``risk_coverage.csv`` and, with ``plots``, ``fig6_dispersion.png`` (A only) and
    ``risk_coverage.png`` into ``out_dir``. Returns the flat metrics (INTERFACE.md keys).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    datamodule.setup("test")
    methods = build_ood_methods(ood_cfg, module, datamodule)
    for method, _ in methods:
        method.prepare(module, datamodule, out_dir)
    metrics: dict[str, Any] = {}
    fit = predict(module, datamodule.ood_fit_dataloader(), [m for m, _ in methods], calibration=False) if methods else None
    thresholds = {m.name: [quantile_threshold(fit[f"score/{m.name}"], q) for q in qs] for m, qs in methods}
    for m, qs in methods:
        metrics[f"ood/{m.name}/q"] = qs[0]
        metrics[f"ood/{m.name}/threshold"] = thresholds[m.name][0]
    results = {}
    curves = []
    calibration: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}
    for split, loader in datamodule.test_dataloaders().items():
        res = predict(module, loader, [m for m, _ in methods])
        results[split] = res
        metrics.update(error_summary(res["err_deg"], split))
        if "nll" in res:
            levels, fractions = calibration_curve(res["hdr_mass"])
            metrics[f"{split}/nll"] = float(res["nll"].double().mean())
            metrics[f"{split}/calibration_error"] = float((fractions - levels).abs().mean())
            metrics[f"{split}/entropy_mean"] = float(res["entropy"].double().mean())
            calibration[split] = (levels, fractions)
        corrupted = res["corrupted"]
        metrics[f"{split}/corrupted_pct"] = 100.0 * float(corrupted.float().mean())
        for m, qs in methods:
            scores = res[f"score/{m.name}"]
            for i, (q, thr) in enumerate(zip(qs, thresholds[m.name])):
                for key, value in rejection_metrics(scores, thr, res["err_deg"], corrupted).items():
                    if key != "threshold":
                        metrics[ood_metric_key(split, m.name, q, i == 0, key)] = value
            coverage, err = risk_coverage(scores, res["err_deg"])
            curves += [(m.name, split, float(c), float(e)) for c, e in zip(coverage, err)]
    if curves:
        with (out_dir / "risk_coverage.csv").open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["method", "split", "coverage", "err_mean_kept_deg"])
            writer.writerows(curves)
    if plots and methods:
        from rotlearn.plots import plot_dispersion_scatter, plot_risk_coverage

        plot_risk_coverage(curves, out_dir / "risk_coverage.png")
        if "dt" in thresholds:
            plot_dispersion_scatter(fit, results, thresholds["dt"][0], out_dir / "fig6_dispersion.png")
    if plots and calibration:
        from rotlearn.plots import plot_reliability

        plot_reliability(calibration, out_dir / "reliability.png")
    return metrics


def training_run_config(ckpt_path: str | Path) -> DictConfig | None:
    """The config.yaml of the run a checkpoint belongs to (``<run>/checkpoints/x.ckpt``), if any."""
    path = Path(ckpt_path).resolve().parent.parent / "config.yaml"
    return OmegaConf.load(path) if path.exists() else None


def resolve_data_config(cfg: DictConfig, user_overrides: list[str] | None) -> DictConfig:
    """The data config of an evaluation: the training run's, with the user's ``data.*`` overrides on top.

    If the user chose another data module than the training run's (``data=...``), or the training
    config is unknown, ``cfg.data`` as composed. ``user_overrides`` are Hydra's task overrides (``key=value`` strings).
    """
    train_cfg = training_run_config(cfg.ckpt_path)
    overrides = user_overrides or []
    if train_cfg is None or "data" not in train_cfg or cfg.data.name != train_cfg.data.name:
        return cfg.data
    data = OmegaConf.create(OmegaConf.to_container(train_cfg.data, resolve=True))
    for o in overrides:
        key = o.split("=", 1)[0].lstrip("+~")
        if key.startswith("data."):
            sub = key[len("data."):]
            OmegaConf.update(data, sub, OmegaConf.select(cfg.data, sub), force_add=True)
    return data


def evaluate(cfg: DictConfig, user_overrides: list[str] | None = None) -> dict[str, Any]:
    """Load ``cfg.ckpt_path`` and evaluate it (``eval.py``); writes metrics.json into ``cfg.paths.output_dir``."""
    from rotlearn.train import write_json

    ckpt = Path(str(cfg.ckpt_path))
    if not ckpt.is_file():
        raise FileNotFoundError(f"ckpt_path={str(cfg.ckpt_path)!r} does not exist (give a .ckpt file of a training run)")
    device = cfg.get("device", "auto")
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    if device not in ("cpu", "cuda"):
        raise ValueError(f"device must be auto, cpu or cuda, got {device!r}")
    ood_cfg = cfg.get("ood")
    if ood_cfg is not None and ood_cfg.get("q") is not None:
        parse_quantiles(ood_cfg.q)  # fail before loading anything
    module = RotationModule.load_from_checkpoint(str(ckpt), map_location=device)
    data_cfg = resolve_data_config(cfg, user_overrides)
    kwargs = OmegaConf.to_container(data_cfg, resolve=True)
    data_name = kwargs.pop("name")
    datamodule = build_datamodule(data_name, **kwargs)
    if tuple(datamodule.input_shape) != tuple(module.hparams.input_shape):
        raise ValueError(f"the checkpoint was trained on inputs of shape {tuple(module.hparams.input_shape)}, "
                         f"data={data_name!r} gives {tuple(datamodule.input_shape)}")
    out_dir = Path(cfg.paths.output_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.merge(cfg, {"data": data_cfg}), resolve=True))
    metrics = {"rep": module.hparams.rep, "data": data_name, "ood": (ood_cfg or {}).get("name", "none"),
               "ckpt_path": str(ckpt), "seed": int(cfg.get("seed", 0))}
    metrics.update(evaluate_model(module, datamodule, ood_cfg, out_dir, plots=bool(cfg.get("plots", True))))
    write_json(out_dir / "metrics.json", metrics)
    return metrics
