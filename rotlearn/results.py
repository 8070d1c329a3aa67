"""Turn run and sweep directories into tables and the paper's plots (no training code here)."""
from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import yaml

from rotlearn.artifacts import CONFIG_FILE, ERROR_FILE, HISTORY_FILE, TEST_ERRORS_FILE, read_metrics, read_test_errors
from rotlearn.config_schema import SCHEMAS, schema_defaults
from rotlearn.errors import FAILURE_STATUSES


def _get(cfg: dict, dotted: str) -> Any:
    for part in dotted.split("."):
        if not isinstance(cfg, dict) or part not in cfg:
            return None
        cfg = cfg[part]
    return cfg


def collect_runs(root: str | Path) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Find every run below ``root`` (a run directory or a sweep directory).

    Returns ``(runs, failed)``: for each finished run, its metrics.json with ``_dir`` and ``_cfg``
    (config.yaml) added; for each run that did not finish, its directory (``_dir``), ``status`` and the
    error it recorded: metrics.json's for ``failed`` (training failed, or a bug) and ``invalid_config``
    (a mistake in the config, nothing trained), error.txt's last line (if any) for ``missing``, a run
    with a config.yaml but no metrics.json (unfinished or crashed). A finished run whose directory
    also holds ``failed_<time>.json`` (a later attempt there that failed) is a finished run.
    """
    root = Path(root)
    if not root.exists():
        raise FileNotFoundError(f"results directory {root} does not exist")
    runs, failed = [], []
    for cfg_path in sorted(root.rglob(CONFIG_FILE)):
        if cfg_path.parent.name == ".hydra":
            continue
        run_dir = cfg_path.parent
        cfg = yaml.safe_load(cfg_path.read_text()) or {}
        run = read_metrics(run_dir)
        if run is not None and run.get("status") in FAILURE_STATUSES:  # recorded by rotlearn.sweep
            failed.append({"_dir": run_dir, "status": run["status"], "error": run.get("error") or run["status"]})
        elif run is not None:
            run.update(_dir=run_dir, _cfg=cfg)
            runs.append(run)
        else:
            err = run_dir / ERROR_FILE
            failed.append({"_dir": run_dir, "status": "missing", "error": err.read_text().strip().splitlines()[-1] if err.exists() else "no metrics.json (unfinished or crashed)"})
    return runs, failed


def _flatten(cfg: Any, prefix: str = "") -> dict[str, str]:
    if not isinstance(cfg, dict):
        return {prefix: json.dumps(cfg)}
    out: dict[str, str] = {}
    for k, v in cfg.items():
        out.update(_flatten(v, f"{prefix}{k}."if isinstance(v, dict) else f"{prefix}{k}"))
    return out


def _with_defaults(cfg: dict[str, Any]) -> dict[str, Any]:
    """A run's config with the schema defaults of its groups filled in (a run written before an option
    existed compares equal to one that has it at its default)."""
    out = dict(cfg)
    for group, schemas in SCHEMAS.items():
        node = cfg.get(group)
        if isinstance(node, dict) and node.get("name") in schemas:
            out[group] = {**schema_defaults(schemas[node["name"]]), **node}
    return out


#: The keys that name a config group's choice: ``name`` (rep, data, loss, model, ood) or ``_target_``
#: (optim, scheduler: the class the choice builds).
CHOICE_KEYS = ("name", "_target_")


def column_name(key: str) -> str:
    """A table column for a config key: a group's choice by the group's name (``rep.name`` -> ``rep``,
    ``optim._target_`` -> ``optim``), any other key as it is."""
    for choice in CHOICE_KEYS:
        key = key.removesuffix(f".{choice}")
    return key


def differing_config_keys(runs: list[dict[str, Any]]) -> list[str]:
    """Config keys (dotted) whose values differ between runs, leaving out seeds, the run's own paths
    (callbacks, logger, trainer.default_root_dir, the ``ckpt_path`` a resumed run continued from), Hydra's
    keys and the keys that follow from a group's choice (:data:`CHOICE_KEYS`): one value for each choice,
    e.g. ``rep.solver`` beside ``rep.name``, ``scheduler.interval`` beside ``scheduler._target_``."""
    flat = [_flatten(_with_defaults(r["_cfg"])) for r in runs]
    keys = sorted({k for f in flat for k in f})
    skip = ("paths.", "hydra.", "task_name", "callbacks.", "logger.", "trainer.default_root_dir")
    differing = [k for k in keys if not k.startswith(skip) and k not in ("seed", "ckpt_path")
                 and not k.endswith(".seed") and len({f.get(k) for f in flat}) > 1]

    def follows_its_group(key: str) -> bool:  # e.g. rep.solver, set by rep.name alone (A has it, 6D not)
        prefix, leaf = key.rpartition(".")[::2]
        choices = [f"{prefix}.{c}" for c in CHOICE_KEYS if f"{prefix}.{c}" in differing]
        if not prefix or leaf in CHOICE_KEYS or not choices:
            return False
        by_choice: dict[tuple, set] = {}
        for f in flat:
            by_choice.setdefault(tuple(f.get(c) for c in choices), set()).add(f.get(key))
        return all(len(v) == 1 for v in by_choice.values())

    return [k for k in differing if not follows_its_group(k)]


def table_keys(runs: list[dict[str, Any]]) -> list[str]:
    """The keys that define a table's groups: ``rep.name`` first, then every other
    :func:`differing_config_keys` key (trials differing only in their seeds fall into one group)."""
    return ["rep.name", *[k for k in differing_config_keys(runs) if k != "rep.name"]]


def group_runs(runs: list[dict[str, Any]], keys: Iterable[str]) -> dict[tuple, list[dict[str, Any]]]:
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for run in runs:
        values = (_get(run["_cfg"], k) for k in keys)  # lists (e.g. optim.lr_range) as their JSON text
        groups.setdefault(tuple(json.dumps(v) if isinstance(v, (list, dict)) else v for v in values), []).append(run)
    return dict(sorted(groups.items(), key=lambda kv: tuple(str(v) for v in kv[0])))


def test_errors(run: dict[str, Any]) -> np.ndarray:
    """Per-sample errors (degrees) of a run's first, clean test split, from its test_errors_deg.csv
    (empty if absent)."""
    path = Path(run["_dir"]) / TEST_ERRORS_FILE
    if not path.exists():
        return np.empty(0)
    return np.asarray(read_test_errors(path), dtype=np.float64)


def summarize(runs: list[dict[str, Any]], metric: str = "test/err_mean_deg") -> tuple[list[str], list[list[Any]]]:
    """A results table: one row per group with trial statistics of ``metric`` and pooled sample errors.

    Columns: the config keys whose values differ between runs (:func:`table_keys`), trials, then over trials the median / mean / p10 / p90 of the
    per-run ``metric``, then over all test samples of the group the mean / median / p10 / p90 error.
    """
    keys = table_keys(runs)
    header = [column_name(k) for k in keys] + [
        "trials", "median", "mean", "p10", "p90", "samples_mean", "samples_median", "samples_p10", "samples_p90"]
    rows = []
    for values, group in group_runs(runs, keys).items():
        per_run = np.array([r[metric] for r in group if metric in r], dtype=float)
        pooled = np.concatenate([test_errors(r) for r in group]) if group else np.empty(0)

        def stats(a: np.ndarray) -> list[float]:
            if a.size == 0:
                return [float("nan")] * 4
            return [float(np.median(a)), float(a.mean()), float(np.percentile(a, 10)), float(np.percentile(a, 90))]

        s = stats(pooled)
        rows.append([*values, len(group), *stats(per_run), s[1], s[0], s[2], s[3]])
    return header, rows


def to_markdown(header: list[str], rows: list[list[Any]]) -> str:
    def fmt(v: Any) -> str:
        return f"{v:.3f}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def write_csv(path: Path, header: list[str], rows: list[list[Any]]) -> None:
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(rows)


def read_history(run: dict[str, Any]) -> dict[str, np.ndarray]:
    """The run's history.csv as columns (epoch, train/err_mean_deg, val/err_mean_deg, ...)."""
    path = Path(run["_dir"]) / HISTORY_FILE
    if not path.exists():
        return {}
    rows = list(csv.DictReader(path.open()))
    return {k: np.array([float(r[k]) if r[k] not in ("", None) else np.nan for r in rows]) for k in rows[0]} if rows else {}


#: Published ShapeNet-airplane mean test errors (degrees) by representation, with their sources; each
#: paper trained with its own protocol and budget (the RSS 2020 paper: 10 trials x 150 epochs x 200
#: iterations; it shows Fig. 5b as a plot only, no numbers).
PUBLISHED_SHAPENET = {
    "6D": "2.85 (Zhou 2019), 2.24 (Levinson 2020), 3.01 (Bregier 2021)",
    "svd9": "1.63 (Levinson 2020)",
    "quat": "11.66 (Bregier 2021)",
    "A": "- (not reported in numbers)",
}


def fig5b_table(runs: list[dict[str, Any]]) -> tuple[list[str], list[list[Any]]]:
    """The ShapeNet table: per group of runs (the varying config keys, representation first), the trials,
    training iterations per trial, pooled test samples and their mean / median / p90 error, beside
    the published numbers (:data:`PUBLISHED_SHAPENET`)."""
    keys = table_keys(runs)
    header = [column_name(k) for k in keys] + [
        "trials", "iterations", "test samples", "mean", "median", "p90", "published mean"]
    rows = []
    for values, group in group_runs(runs, keys).items():
        pooled = np.concatenate([test_errors(r) for r in group])
        iters = sorted({int(r.get("epochs", 0)) * int(_get(r["_cfg"], "data.batches_per_epoch") or 0) for r in group})
        stats = [float(pooled.mean()), float(np.median(pooled)), float(np.percentile(pooled, 90))] if pooled.size \
            else [float("nan")] * 3
        rows.append([*values, len(group), "/".join(map(str, iters)), int(pooled.size), *stats,
                     PUBLISHED_SHAPENET.get(str(values[0]), "-")])
    return header, rows


#: The per-sample SYMSOL statistics of a run's metrics.json (``<split>[/<shape>]/sym/<stat>``,
#: rotlearn.symmetry_metrics) and their table columns, in table order.
SYM_STATS = {"log_likelihood": "LL", "spread_deg": "spread", "err_median_deg": "median", "acc15_pct": "acc15"}


def symsol_shapes(runs: list[dict[str, Any]], split: str = "test") -> list[str]:
    """The shapes with per-shape symmetry metrics in any run's ``split``, in the order of the runs'
    ``data.shapes`` (then any others, sorted)."""
    found = {k.split("/")[1] for r in runs for k in r
             if k.startswith(f"{split}/") and k.endswith("/sym/err_median_deg") and k.count("/") == 3}
    ordered = [s for r in runs for s in (_get(r["_cfg"], "data.shapes") or []) if s in found]
    return list(dict.fromkeys(ordered + sorted(found)))


def symsol_table(runs: list[dict[str, Any]], split: str = "test") -> tuple[list[str], list[list[Any]]]:
    """The SYMSOL table: per group of runs (:func:`table_keys`, representation first), the trials, then for
    each shape and for the whole split the mean over trials of each :data:`SYM_STATS` (a point
    representation has no log-likelihood or spread: NaN), the whole split's log-likelihood's standard
    deviation over trials (0 for one trial) and in IPDF's convention (minus log pi^2), and the mean training
    time (s) per trial."""
    from rotlearn.symmetry_metrics import LOG_PI2  # here: the other tables need no torch

    keys, shapes = table_keys(runs), symsol_shapes(runs, split)
    scopes = [(f"{split}/{shape}/sym", f"{shape} ") for shape in shapes] + [(f"{split}/sym", "")]
    header = [column_name(k) for k in keys] + ["trials"]
    header += [f"{label}{column}" for _, label in scopes for column in SYM_STATS.values()]
    header += ["LL sd", "LL (IPDF)", "train s"]
    rows = []
    for values, group in group_runs(runs, keys).items():
        def per_run(key: str) -> np.ndarray:
            return np.array([r.get(key, np.nan) for r in group], dtype=float)

        stats = [float(per_run(f"{scope}/{stat}").mean()) for scope, _ in scopes for stat in SYM_STATS]
        ll = per_run(f"{split}/sym/log_likelihood")
        rows.append([*values, len(group), *stats, float(ll.std()), float(ll.mean() - LOG_PI2),
                     float(per_run("train_time_s").mean())])
    return header, rows
