"""The one road from a trained model to metrics: what ``train.py`` runs after training and ``eval.py`` runs
on a checkpoint.

1. :func:`build_ood_methods`: the configured OOD methods, checked against the model and data
   before any work (train.py calls it before training, so an incompatible method fails early).
2. :func:`evaluate_model`: one ``trainer.test`` in which every evaluated set goes through the model
   once: the OOD fitting set (the training distribution; read from the checkpoint's cache instead
   when an earlier evaluation scored the same samples with the same checkpoint and methods:
   :func:`fit_cache_path`), the calibration set (``calibrate=temperature``) and every named test split
   of the data module. The module yields per-sample outputs (:meth:`RotationModule.sample_outputs`),
   gathered over DDP ranks; the OOD methods' own networks (autoencoder, ensemble members, MC-dropout
   and frame-swap passes) run in the same loop, once per sample. The methods then fit on the fitting
   set's outputs (:meth:`OODMethod.fit`) and score every set's (:meth:`OODMethod.scores`): ``score/<name>``.
3. :func:`split_metrics`: per split, the error statistics and accuracies, the belief's
   log-likelihood of the targets (Haar-normalised: the uniform belief scores 0), calibration error
   and entropy (belief representations; with ``calibrate=temperature`` also those of the belief
   whose concentration scale was fitted on the validation split), and for each OOD method the kept fraction, the error of the
   kept samples, precision / recall of clean samples and the AUROC, with thresholds fitted as
   quantiles of the scores on the fitting set (:meth:`OODMethod.threshold`; the combination rule
   ``any``: ``q`` itself, each member at its own quantile). Risk-coverage curves go to ``risk_coverage.csv``,
   figures to PNG files.

Metric names follow :mod:`rotlearn.artifacts`; ``test`` is always the clean test split.

The per-sample outputs are one dict per split, ``{key: (N, ...) tensor}``, open to new keys: any tensor
with one row per sample is gathered over ranks, de-duplicated and cached like the others. To add one:
compute it in :meth:`RotationModule.sample_outputs` (from the network's ``params``, from the
representation's :meth:`~rotlearn.representations.BeliefRepresentation.belief_summary`, or a batch key
the data module provides, listed in :data:`rotlearn.module.PASSTHROUGH_KEYS`), then add its metric in
:func:`split_metrics` under a key of :mod:`rotlearn.artifacts` (and in
:func:`rotlearn.module.point_metrics` if validation reports it too). An output that changes what the
fitting set's outputs hold bumps :data:`FIT_CACHE_VERSION`. An OOD method computes its own outputs
in :meth:`OODMethod.batch_outputs` (``<method>/<quantity>``) and names the model's it reads in ``needs``.
"""
from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import logging
from pathlib import Path
from typing import Any

import lightning as L
import torch
from omegaconf import DictConfig, OmegaConf

from rotlearn.artifacts import (
    CALIBRATION_SCALE_KEY,
    CLEAN,
    ERROR_STATS,
    RISK_COVERAGE_FILE,
    TEST_ERRORS_FILE,
    TEST_SPLIT,
    UNNAMED_CORRUPTION,
    atomic_path,
    atomic_write_text,
    calibrated_key,
    checkpoint_file,
    digest,
    error_key,
    eval_cache_dir,
    ood_fit_key,
    ood_key,
    stat_digest,
    training_run_config,
    write_config,
    write_metrics,
    write_test_errors,
)
from rotlearn.calibration import check_calibration, fit_temperature
from rotlearn.config_schema import SCHEMAS
from rotlearn.errors import ConfigError, UnknownNameError
from rotlearn.metrics import calibration_curve, calibration_error
from rotlearn.module import HDR_SAMPLES, RotationModule, load_rotation_module, point_metrics
from rotlearn.ood import (
    OOD_METHODS,
    AnyRule,
    OODMethod,
    build_ood_method,
    default_q,
    oracle_risk_coverage,
    reference_selective_metrics,
    rejection_metrics,
    risk_coverage,
    selective_metrics,
)
from rotlearn.sweep import config_errors
from rotlearn.symmetry_metrics import symmetry_summary

log = logging.getLogger(__name__)

#: The name under which the OOD fitting set (the training distribution) runs through the test loop.
FIT_SPLIT = "ood_fit"
#: The name under which the validation split runs through the test loop to fit ``calibrate=temperature``.
CALIBRATION_SPLIT = "calibration_fit"
#: The fitted OOD thresholds of an evaluation, in its output directory: what ``predict.py`` applies.
THRESHOLDS_FILE = "ood_thresholds.json"
#: The pictures of a few test samples' beliefs that eval.py draws (``belief_plots``).
BELIEFS_FILE = "beliefs.png"
#: The version of what a cached fitting set holds (:func:`fit_cache_path`): bumped when the per-sample outputs
#: change, so that no evaluation reads a cache written before.
FIT_CACHE_VERSION = 1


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


def build_ood_methods(ood_cfg: DictConfig | dict | None, module: RotationModule,
                      datamodule) -> list[tuple[OODMethod, list[float]]]:
    """The configured OOD methods with their quantiles; ``all`` picks every applicable method (or those
    of ``ood.methods``, each of which must apply).

    Raises ``ValueError`` before any work if a named method cannot score this model or data. Under
    ``all``, the combination rule ``any`` (skipped unless ``ood.any.methods`` names its members) builds
    its members from the other methods' nodes (``ood.dt``, ``ood.ensemble``, ...), as they run alone, and
    a member that also runs alone is that same object (prepared and run once). Each method's ``q``
    defaults to its schema's (:func:`rotlearn.ood.default_q`), as ``ood=<method>`` has it.
    """
    cfg = OmegaConf.to_container(ood_cfg, resolve=True) if OmegaConf.is_config(ood_cfg) else dict(ood_cfg or {})
    name = cfg.pop("name", "none")
    if name == "none":
        return []
    if name == "all":
        only = cfg.pop("methods", None)
        unknown = sorted(set(only or ()) - set(OOD_METHODS.names()))
        if unknown:
            raise UnknownNameError(f"ood.methods: unknown OOD method {', '.join(map(repr, unknown))}; "
                                   f"known: {', '.join(OOD_METHODS.names())}")
        chosen = []
        for method_name in (OOD_METHODS.names() if only is None else sorted(set(only))):
            opts = dict(cfg.get(method_name) or {})
            own_q = opts.pop("q", None)
            q = parse_quantiles(cfg["q"] if cfg.get("q") is not None else
                                (default_q(method_name) if own_q is None else own_q), f"ood.{method_name}.q")
            opts.pop("q", None)
            if method_name == "any":  # its members' options: the other methods' nodes, their own q left out
                opts.update({m: {k: v for k, v in (cfg.get(m) or {}).items() if k != "q"}
                             for m in OOD_METHODS.names() if m != "any"})
            method = build_ood_method(method_name, **opts)
            try:
                method.check_compatible(module, datamodule)
            except ValueError as err:
                if only is not None:  # named by the user: it must apply
                    raise
                log.info("ood=all: skipping %s (%s)", method_name, err)
                continue
            chosen.append((method, q))
        alone = {m.name: m for m, _ in chosen}
        for method, _ in chosen:  # the rule's members are the methods that run alone, with the same options
            if isinstance(method, AnyRule):
                method.members = [alone.get(m.name, m) for m in method.members]
        return chosen
    q = cfg.pop("q", None)
    method = build_ood_method(name, **cfg)
    q = parse_quantiles(default_q(name) if q is None else q)
    method.check_compatible(module, datamodule)
    return [(method, q)]


def with_corrupted_flags(outputs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Per-sample outputs with ``corrupted`` (N,) bool, all False where the split has no flags."""
    if "corrupted" in outputs:
        return {**outputs, "corrupted": outputs["corrupted"].bool()}
    return {**outputs, "corrupted": torch.zeros(len(outputs["err_deg"]), dtype=torch.bool)}


def corruption_kinds(datamodule) -> list[tuple[str, int]]:
    """``(name, severity)`` of the data module's corruption types, which the per-sample ``corruption``
    output indexes (:meth:`rotlearn.data.RotationDataModule.corruption_kinds`); none if it has no such method."""
    kinds = getattr(datamodule, "corruption_kinds", None)
    return list(kinds()) if callable(kinds) else []


def test_error_rows(outputs: dict[str, dict[str, torch.Tensor]],
                    kinds: list[tuple[str, int]]) -> list[tuple[float, str, int, str, int]]:
    """The rows of ``test_errors_deg.csv``: per split (in order) and sample, ``(err_deg, split, index,
    corruption, severity)``: ``clean`` and 0 for a clean sample, else ``kinds[corruption]`` (the sample's
    type and the severity it was applied at), or ``corrupted`` and 0 where the data module does not
    name the type."""
    rows = []
    for split, res in outputs.items():
        err = res["err_deg"].tolist()
        index = res["index"].tolist() if "index" in res else list(range(len(err)))
        flags = res["corrupted"].tolist()
        codes = res["corruption"].tolist() if "corruption" in res else [-1] * len(err)
        for e, i, corrupted, code in zip(err, index, flags, codes):
            if not corrupted:
                label = (CLEAN, 0)
            else:
                label = kinds[code] if 0 <= code < len(kinds) else (UNNAMED_CORRUPTION, 0)
            rows.append((e, split, int(i), *label))
    return rows


def belief_metrics(res: dict[str, torch.Tensor], key) -> dict[str, float]:
    """Mean log-likelihood of the targets, calibration error and mean entropy of per-sample belief outputs."""
    metrics = {key("log_likelihood"): float(res["log_likelihood"].double().mean())}
    if "hdr_mass" in res:
        metrics[key("calibration_error")] = calibration_error(res["hdr_mass"])
    metrics[key("entropy_mean")] = float(res["entropy"].double().mean())
    return metrics


#: Samples per chunk of :func:`calibrated_outputs`: a Monte Carlo HDR mass draws HDR_SAMPLES rotations per sample,
#: so a whole split at once (40,000 ShapeNet samples: 40,000 x 1,024 float64 rotations per intermediate) ran a
#: Laplace belief's evaluation out of 24 GiB; 1,024 rows keep each intermediate near 75 MB.
CALIBRATED_ROWS = 1024


def calibrated_outputs(rep, res: dict[str, torch.Tensor], scale: float, seed: int) -> dict[str, torch.Tensor]:
    """The belief outputs of one split under the concentration ``scale`` (``calibrate=temperature``), computed
    :data:`CALIBRATED_ROWS` samples at a time (the HDR masses' draws from one generator seeded with ``seed``)."""
    params, target = res["params"].double(), res["target"].double()
    generator = torch.Generator().manual_seed(seed)
    chunks = []
    for i in range(0, max(len(params), 1), CALIBRATED_ROWS):  # one (empty) chunk for an empty split
        p, t = params[i:i + CALIBRATED_ROWS], target[i:i + CALIBRATED_ROWS]
        out = {"log_likelihood": rep.log_prob(p, t, scale=scale), "entropy": rep.entropy(p, scale=scale)}
        if "hdr_mass" in res:
            out["hdr_mass"] = rep.hdr_mass(p, t, n_samples=HDR_SAMPLES, scale=scale, generator=generator)
        chunks.append(out)
    return {key: torch.cat([c[key] for c in chunks]) for key in chunks[0]}


#: The belief's own uncertainty scores, reported in every belief run under the names of the OOD methods
#: that threshold them (higher = less trusted): its dispersion tr(Lambda) (``dt``) and entropy (``entropy``).
BELIEF_SCORES = {"dt": "dispersion", "entropy": "entropy"}


def uncertainty_scores(res: dict[str, torch.Tensor], methods: list[tuple[OODMethod, list[float]]]) -> dict[str, torch.Tensor]:
    """Every uncertainty score of a split's per-sample outputs, by name: the belief's own quantities
    (:data:`BELIEF_SCORES`, where ``res`` has them) and each OOD method's score."""
    scores = {name: res[key] for name, key in BELIEF_SCORES.items() if key in res}
    scores.update({m.name: res[f"score/{m.name}"] for m, _ in methods})
    return scores


def selective_curves(res: dict[str, torch.Tensor],
                     methods: list[tuple[OODMethod, list[float]]]) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
    """The risk-coverage curves ``(coverage, mean error)`` of a split's uncertainty scores
    (:func:`uncertainty_scores`) and, where there is one, the oracle's (``oracle``)."""
    curves = {name: risk_coverage(s, res["err_deg"]) for name, s in uncertainty_scores(res, methods).items()}
    if curves:
        curves["oracle"] = oracle_risk_coverage(res["err_deg"])
    return curves


def split_metrics(split: str, res: dict[str, torch.Tensor], methods: list[tuple[OODMethod, list[float]]],
                  thresholds: dict[str, list[float]], calibrated: dict[str, torch.Tensor] | None = None,
                  curves: dict[str, tuple[torch.Tensor, torch.Tensor]] | None = None) -> dict[str, float]:
    """The metrics of one split from its per-sample outputs ``res`` (see the module docstring) and, with
    ``calibrated``, those of the calibrated belief (:func:`calibrated_outputs`); ``curves``: the split's
    :func:`selective_curves`, computed here if not given."""
    metrics = point_metrics(split, res)
    if "log_likelihood" in res:
        metrics.update(belief_metrics(res, lambda stat: error_key(split, stat)))
    if calibrated is not None:
        metrics.update(belief_metrics(calibrated, lambda stat: calibrated_key(split, stat)))
    corrupted = res["corrupted"]
    metrics[error_key(split, "corrupted_pct")] = 100.0 * float(corrupted.float().mean())
    curves = selective_curves(res, methods) if curves is None else curves
    oracle = float(curves["oracle"][1].mean()) if "oracle" in curves else None
    selective = {name: selective_metrics(scores, res["err_deg"], oracle, curves[name][1])
                 for name, scores in uncertainty_scores(res, methods).items()}
    selective.update(reference_selective_metrics(res["err_deg"], oracle))
    for name, stats in selective.items():
        metrics.update({ood_key(split, name, stat): value for stat, value in stats.items()})
    for method, qs in methods:
        scores = res[f"score/{method.name}"]
        for i, (q, thr) in enumerate(zip(qs, thresholds[method.name])):
            for key, value in rejection_metrics(scores, thr, res["err_deg"], corrupted).items():
                if key != "threshold":
                    metrics[ood_key(split, method.name, key, None if i == 0 else q)] = value
    return metrics


#: The most points per curve in risk_coverage.csv (a 40,000-sample split is drawn by 1,000 coverages).
CURVE_POINTS = 1000


def risk_coverage_rows(curves: dict[str, dict[str, tuple[torch.Tensor, torch.Tensor]]]) -> list[tuple[str, str, float, float]]:
    """The rows of ``risk_coverage.csv``: ``(score, split, coverage, err_mean_kept_deg)`` of every split's
    :func:`selective_curves` (``{split: curves}``), at most :data:`CURVE_POINTS` evenly spaced coverages per
    curve (the last, coverage 1, always)."""
    rows = []
    for split, split_curves in curves.items():
        for name, (cov, err) in split_curves.items():
            keep = torch.linspace(0, len(cov) - 1, min(len(cov), CURVE_POINTS)).round().long()
            rows += [(name, split, float(c), float(e)) for c, e in zip(cov[keep], err[keep])]
    return rows


def json_ready(value: Any) -> tuple[bool, Any]:
    """``(True, value as JSON)`` for numbers, strings, bools, None, paths and lists / tuples of them, else ``(False, None)``."""
    if isinstance(value, (list, tuple)):
        items = [json_ready(v) for v in value]
        return all(ok for ok, _ in items), [v for _, v in items]
    if isinstance(value, Path):
        return True, str(value)
    plain = isinstance(value, (bool, int, float, str, type(None)))
    return plain, value if plain else None


def method_options(method: OODMethod) -> dict[str, Any]:
    """An OOD method's config options: the fields of its schema (``q`` aside) that it keeps as plain attributes
    (state that replaced an option, e.g. the ensemble's loaded members, is left out); ``any``: its members' names."""
    schema = SCHEMAS["ood"].get(method.name)
    keys = [f.name for f in dataclasses.fields(schema) if f.name not in ("name", "q")] if schema else []
    options = {}
    for key in keys:
        ok, value = json_ready(getattr(method, key, object()))
        if ok:
            options[key] = value
    if method.name == "any":
        options["methods"] = [m.name for m in method.members]
    return options


def write_thresholds(out_dir: Path, methods: list[tuple[OODMethod, list[float]]], thresholds: dict[str, list[float]],
                     ckpt_path: str | Path | None = None) -> Path:
    """Write :data:`THRESHOLDS_FILE` atomically: ``{"ckpt_path"?, "methods": {name: {"q", "threshold",
    "options"}}}``, each method at its first quantile (the one its ``ood/<method>/threshold`` metric reports);
    ``any`` also keeps ``fit_scores``, its members' sorted scores on the fitting set, which its score needs."""
    doc: dict[str, Any] = {} if ckpt_path is None else {"ckpt_path": str(ckpt_path)}
    doc["methods"] = {}
    for m, qs in methods:
        entry = {"q": qs[0], "threshold": thresholds[m.name][0], "options": method_options(m)}
        if m.name == "any":
            entry["fit_scores"] = {name: scores.tolist() for name, scores in m.fit_scores.items()}
        doc["methods"][m.name] = entry
    path = Path(out_dir) / THRESHOLDS_FILE
    atomic_write_text(path, json.dumps(doc, indent=2) + "\n")
    return path


def loader_digest(loader) -> str:
    """A digest of every batch's tensors in order (key, dtype, shape and bytes): equal exactly when the loader
    yields the same samples in the same batches."""
    h = hashlib.sha1()
    for batch in loader:
        for key in sorted(batch):
            value = batch[key]
            if isinstance(value, torch.Tensor):
                t = value.detach().cpu().contiguous()
                h.update(f"{key}|{t.dtype}|{tuple(t.shape)}\n".encode())
                h.update(t.numpy().tobytes())
    return h.hexdigest()[:16]


def method_producers(methods: list[tuple[OODMethod, list[float]]]) -> list[OODMethod]:
    """The distinct methods whose own per-sample outputs the ``methods`` read (:meth:`OODMethod.producers`)."""
    return list({id(p): p for m, _ in methods for p in m.producers()}.values())


def fit_cache_path(ckpt_path: str | Path, module: RotationModule, datamodule,
                   methods: list[tuple[OODMethod, list[float]]]) -> Path:
    """Where the OOD fitting set's per-sample outputs of checkpoint ``ckpt_path`` are cached
    (:func:`rotlearn.artifacts.eval_cache_dir`), ``ood_fit_<key>.pt``.

    ``key`` digests :data:`FIT_CACHE_VERSION`, the checkpoint file (path, size, modification time), the
    device type, the representation's options as evaluated (its ``repr``: e.g. ipdf's ``eval_grid``), the
    fitting set's batches (:func:`loader_digest`: reads the data, runs no model) and what each method computes
    itself (:meth:`OODMethod.cache_key`, after :meth:`OODMethod.prepare`): a changed checkpoint, grid, fitting
    set, autoencoder or ensemble member names another file.
    """
    key = digest(str(FIT_CACHE_VERSION), stat_digest([ckpt_path]), module.device.type, repr(module.rep),
                 datamodule.name, loader_digest(datamodule.ood_fit_dataloader()),
                 *sorted(p.cache_key() for p in method_producers(methods)))
    return eval_cache_dir(ckpt_path) / f"ood_fit_{key}.pt"


def read_fit_cache(path: Path | None) -> dict[str, torch.Tensor] | None:
    """The cached fitting set's outputs at ``path``, or None (no path, no file, or a file that cannot be read)."""
    if path is None or not path.is_file():
        return None
    try:
        outputs = torch.load(path, map_location="cpu", weights_only=True)
    except (OSError, RuntimeError, EOFError, ValueError) as err:
        log.warning("ignoring the unreadable OOD fitting cache %s (%s)", path, err)
        return None
    log.info("OOD fitting set: the per-sample outputs of %d samples read from %s (not run through the model)",
             len(outputs["err_deg"]), path)
    return outputs


def write_fit_cache(path: Path, outputs: dict[str, torch.Tensor]) -> None:
    """Cache the fitting set's outputs at ``path`` atomically; a folder that cannot be written only warns."""
    try:
        with atomic_path(path) as tmp:
            torch.save(outputs, tmp)
    except OSError as err:
        log.warning("could not cache the OOD fitting set's outputs in %s (%s)", path, err)
        return
    log.info("OOD fitting set: the per-sample outputs of %d samples cached in %s", len(outputs["err_deg"]), path)


def check_needs(methods: list[tuple[OODMethod, list[float]]], outputs: dict[str, torch.Tensor]) -> None:
    """``ValueError`` naming a method and the per-sample output it reads (``needs``) that ``outputs`` lack."""
    for method, _ in methods:
        missing = [k for k in method.needs if k not in outputs]
        if missing:
            raise ValueError(f"ood={method.name} reads the per-sample output {missing[0]!r}, which this model's "
                             f"evaluation does not give (it gives: {', '.join(sorted(outputs))})")


def with_scores(outputs: dict[str, torch.Tensor], methods: list[tuple[OODMethod, list[float]]]) -> dict[str, torch.Tensor]:
    """A set's per-sample outputs with ``score/<name>`` (N,) of each (fitted) method."""
    return {**outputs, **{f"score/{m.name}": m.scores(outputs) for m, _ in methods}}


def evaluate_model(module: RotationModule, datamodule, trainer: L.Trainer,
                   methods: list[tuple[OODMethod, list[float]]], out_dir: Path, plots: bool = True,
                   seed: int = 0, calibrate: str = "none", ckpt_path: str | Path | None = None,
                   belief_plots: int = 0) -> dict[str, Any]:
    """Errors, belief and OOD metrics of ``module`` on every named test split of ``datamodule``.

    Runs ``trainer.test`` once on every rank, every set through the model once (the module docstring);
    rank 0 returns the flat metrics (the other ranks ``{}``)
    and writes ``test_errors_deg.csv`` (every test split's samples, :func:`test_error_rows`),
    ``risk_coverage.csv``, with OOD methods :data:`THRESHOLDS_FILE` (naming ``ckpt_path`` if given) and, with ``plots``,
    ``risk_coverage.png``, ``fig6_dispersion.png`` (DT), ``reliability.png`` (beliefs) and, with
    ``belief_plots`` > 0, :data:`BELIEFS_FILE` (that many test samples' beliefs, :mod:`rotlearn.belief_plots`) into
    ``out_dir``. The belief's calibration is sampled with ``seed``. ``calibrate="temperature"``
    fits the belief's concentration scale on the validation split (:mod:`rotlearn.calibration`)
    and adds the calibrated belief's metrics. With ``ckpt_path`` (eval.py; on one process) the fitting
    set's outputs are cached for the checkpoint's later evaluations (:func:`fit_cache_path`).
    """
    check_calibration(calibrate, module.rep)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    datamodule.setup("test")
    for method, _ in methods:
        method.prepare(module, datamodule, out_dir, trainer)
    loaders = datamodule.test_dataloaders()
    if calibrate != "none":
        datamodule.setup("validate")
        loaders = {CALIBRATION_SPLIT: datamodule.val_dataloader(), **loaders}
    cache = None
    if methods and ckpt_path is not None and trainer.world_size == 1:
        cache = fit_cache_path(ckpt_path, module, datamodule, methods)
    cached_fit = read_fit_cache(cache)
    if methods and cached_fit is None:
        loaders = {FIT_SPLIT: datamodule.ood_fit_dataloader(), **loaders}
    module.configure_evaluation(list(loaders), [m for m, _ in methods], seed=seed,
                                calibrated_splits=[s for s in loaders if s not in (FIT_SPLIT, CALIBRATION_SPLIT)])
    trainer.test(module, dataloaders=list(loaders.values()), verbose=False)
    if not trainer.is_global_zero:
        return {}
    outputs = {split: with_corrupted_flags(res) for split, res in module.test_outputs.items()}
    missing = [split for split in loaders if split not in outputs]
    if missing:
        raise ValueError(f"the evaluation set {missing[0]!r} is empty")
    fit = outputs.pop(FIT_SPLIT, cached_fit)
    if cache is not None and cached_fit is None:
        write_fit_cache(cache, fit)
    calibration_set = outputs.pop(CALIBRATION_SPLIT, None)
    if methods:
        check_needs(methods, fit)
        for method, _ in methods:
            method.fit(fit)
        fit = with_scores(fit, methods)
        outputs = {split: with_scores(res, methods) for split, res in outputs.items()}
        module.test_outputs.update({FIT_SPLIT: fit, **outputs})  # what the metrics read, scores included
    thresholds = {m.name: [m.threshold(fit[f"score/{m.name}"], q) for q in qs] for m, qs in methods}
    metrics: dict[str, Any] = {}
    for method, qs in methods:
        metrics[ood_fit_key(method.name, "q")] = qs[0]
        metrics[ood_fit_key(method.name, "threshold")] = thresholds[method.name][0]
    if methods:
        write_thresholds(out_dir, methods, thresholds, ckpt_path)
    calibrated: dict[str, dict[str, torch.Tensor]] = {}
    if calibration_set is not None:
        scale = fit_temperature(module.rep, calibration_set["params"], calibration_set["target"])
        metrics[CALIBRATION_SCALE_KEY] = scale
        calibrated = {split: calibrated_outputs(module.rep, res, scale, seed) for split, res in outputs.items()}
    curves = {split: selective_curves(res, methods) for split, res in outputs.items()}
    for split, res in outputs.items():
        metrics.update(split_metrics(split, res, methods, thresholds, calibrated.get(split), curves[split]))
        metrics.update(symmetry_summary(split, res, getattr(datamodule, "shape_names", None)))  # data with equivalents
    primary = next(iter(outputs))
    if primary != TEST_SPLIT:  # the first (clean) split of a data module with named splits is also `test`
        for stat in ("loss", *ERROR_STATS):
            metrics[error_key(TEST_SPLIT, stat)] = metrics[error_key(primary, stat)]
    write_test_errors(out_dir / TEST_ERRORS_FILE, test_error_rows(outputs, corruption_kinds(datamodule)))
    rows = risk_coverage_rows(curves)
    if rows:
        with (out_dir / RISK_COVERAGE_FILE).open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["method", "split", "coverage", "err_mean_kept_deg"])
            writer.writerows(rows)
    if plots:
        write_plots(out_dir, fit, outputs, rows, thresholds, calibrated)
    if plots and belief_plots > 0 and module.rep.has_belief:
        from rotlearn.belief_plots import write_test_beliefs

        write_test_beliefs(module, datamodule, out_dir / BELIEFS_FILE, n=belief_plots, seed=seed)
    if trainer.logger is not None:
        trainer.logger.log_metrics({k: v for k, v in metrics.items() if isinstance(v, float)}, step=trainer.global_step)
    return metrics


def write_plots(out_dir: Path, fit: dict[str, torch.Tensor] | None, outputs: dict[str, dict[str, torch.Tensor]],
                curves: list[tuple[str, str, float, float]], thresholds: dict[str, list[float]],
                calibrated: dict[str, dict[str, torch.Tensor]] | None = None) -> None:
    """The risk-coverage plot (OOD methods), Fig. 6 (DT) and the reliability diagram (beliefs, raw and
    temperature-calibrated)."""
    from rotlearn.plots import plot_dispersion_scatter, plot_reliability, plot_risk_coverage

    if curves:
        plot_risk_coverage(curves, out_dir / "risk_coverage.png")
    if "dt" in thresholds and fit is not None:
        plot_dispersion_scatter(fit, outputs, thresholds["dt"][0], out_dir / "fig6_dispersion.png")
    calibration = {split: calibration_curve(res["hdr_mass"]) for split, res in outputs.items() if "hdr_mass" in res}
    calibration.update({f"{split} (calibrated)": calibration_curve(res["hdr_mass"])
                        for split, res in (calibrated or {}).items() if "hdr_mass" in res})
    if calibration:
        plot_reliability(calibration, out_dir / "reliability.png")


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


#: Hyperparameters that every RotationModule checkpoint holds (``save_hyperparameters``).
CHECKPOINT_HPARAMS = ("rep", "model", "input_shape")


def load_checkpoint(ckpt: Path, device: str) -> RotationModule:
    """The :class:`RotationModule` of the checkpoint file ``ckpt`` on ``device``; a file that is not one (not a
    torch file, or not a rotation model's checkpoint of rotlearn) raises a :class:`ConfigError` naming it."""
    try:
        content = torch.load(str(ckpt), map_location="cpu", mmap=True, weights_only=False)
    except Exception as error:  # whatever torch.load makes of a foreign file (pickle, zip, mmap errors)
        raise ConfigError(f"ckpt_path={str(ckpt)!r} cannot be read as a checkpoint ({type(error).__name__}: {error})") from error
    hparams = content.get("hyper_parameters") if isinstance(content, dict) else None
    if "state_dict" not in (content if isinstance(content, dict) else {}) or not isinstance(hparams, dict) \
            or not set(CHECKPOINT_HPARAMS) <= set(hparams):
        raise ConfigError(f"ckpt_path={str(ckpt)!r} is not a rotlearn rotation model's checkpoint (its hyperparameters "
                          f"lack {', '.join(CHECKPOINT_HPARAMS)}): give <run>/checkpoints/*.ckpt of a train.py run "
                          "with task=rotation")
    return load_rotation_module(ckpt, map_location=device)


def set_eval_grid(rep, level) -> None:
    """eval.py's ``eval_grid``: the level of rep ipdf's evaluation grid (None: the checkpoint's); a level for
    another representation, or one below the minimum, is a ConfigError naming it."""
    if level is None:
        return
    if not hasattr(rep, "eval_grid"):
        raise ConfigError(f"eval_grid={level!r} sets the evaluation grid of rep=ipdf; the checkpoint's "
                          f"rep={rep.name!r} has no grid (leave eval_grid unset)")
    from rotlearn.representations.ipdf import MIN_EVAL_GRID

    if not isinstance(level, int) or isinstance(level, bool) or level < MIN_EVAL_GRID:
        raise ConfigError(f"eval_grid must be a grid level >= {MIN_EVAL_GRID} (72 * 8^level points), got {level!r}")
    rep.eval_grid = level


def evaluate(cfg: DictConfig, user_overrides: list[str] | None = None) -> dict[str, Any]:
    """Load ``cfg.ckpt_path`` and evaluate it (``eval.py``); writes metrics.json into ``cfg.paths.output_dir``."""
    from rotlearn.data import build_datamodule
    from rotlearn.trainer import evaluation_trainer

    with config_errors():  # a user's mistake in the set-up is a ConfigError (status invalid_config), as in train.py
        ckpt = checkpoint_file(cfg.ckpt_path)
        device = cfg.get("device", "auto")
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        if device not in ("cpu", "cuda"):
            raise ValueError(f"device must be auto, cpu or cuda, got {device!r}")
        seed = cfg.get("seed", 0)
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
        ood_cfg = cfg.get("ood")
        if ood_cfg is not None and ood_cfg.get("q") is not None:
            parse_quantiles(ood_cfg.q)  # fail before loading anything
        module = load_checkpoint(ckpt, device)
        set_eval_grid(module.rep, cfg.get("eval_grid"))
        data_cfg = resolve_data_config(cfg, user_overrides)
        kwargs = OmegaConf.to_container(data_cfg, resolve=True)
        data_name = kwargs.pop("name")
        datamodule = build_datamodule(data_name, **kwargs)
        if tuple(datamodule.input_shape) != tuple(module.hparams.input_shape):
            raise ValueError(f"the checkpoint was trained on inputs of shape {tuple(module.hparams.input_shape)}, "
                             f"data={data_name!r} gives {tuple(datamodule.input_shape)}")
        calibrate = check_calibration(str(cfg.get("calibrate", "none")), module.rep)
        methods = build_ood_methods(ood_cfg, module, datamodule)
    out_dir = Path(cfg.paths.output_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_config(out_dir, OmegaConf.merge(cfg, {"data": data_cfg}))
    metrics = {"rep": module.hparams.rep, "data": data_name, "ood": (ood_cfg or {}).get("name", "none"),
               "ckpt_path": str(ckpt), "seed": seed}
    if hasattr(module.rep, "eval_grid"):
        metrics["eval_grid"] = module.rep.eval_grid
    trainer = evaluation_trainer(device, str(out_dir))
    metrics.update(evaluate_model(module, datamodule, trainer, methods, out_dir, plots=bool(cfg.get("plots", True)),
                                  seed=seed, calibrate=calibrate, ckpt_path=ckpt,
                                  belief_plots=int(cfg.get("belief_plots", 0))))
    write_metrics(out_dir, metrics)
    return metrics
