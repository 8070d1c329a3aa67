"""The paper's OOD tables from a sweep's runs: Table I (KITTI) and the MAV study (Fig. 8).

A row is a representation alone (every sample kept) or a representation with an OOD method
(``6D + AE``, ``A + DT``, ...): the method's numbers come from the metrics that ``ood=all`` (or
``ood=<method>``) wrote into the run's ``metrics.json`` (``<split>/<method>/kept_pct`` ...).
"""
from __future__ import annotations

import json
import math
import statistics
from typing import Any

from rotlearn.artifacts import CALIBRATED, CALIBRATION_SCALE_KEY, CORRUPTED_SUFFIX, parse_key
from rotlearn.results import _flatten, _get, _with_defaults, differing_config_keys

#: Table I of the paper (section VI-C): (seq, row) -> (normal err, normal kept %,
#: corrupted err, corrupted kept %, corrupted precision %); None where the paper has no entry.
PAPER_TABLE1: dict[tuple[str, str], tuple[float, float, float, float, float | None]] = {
    ("00", "quat"): (0.16, 100, 0.74, 100, None), ("00", "6D"): (0.17, 100, 0.68, 100, None),
    ("00", "6D + AE"): (0.16, 32.0, 0.61, 19.1, 57.4), ("00", "A"): (0.17, 100, 0.71, 100, None),
    ("00", "A + DT"): (0.12, 69.5, 0.12, 37.3, 99.00),
    ("02", "quat"): (0.16, 100, 0.64, 100, None), ("02", "6D"): (0.15, 100, 0.69, 100, None),
    ("02", "6D + AE"): (0.19, 15.4, 0.47, 9.9, 77.83), ("02", "A"): (0.16, 100, 0.72, 100, None),
    ("02", "A + DT"): (0.12, 70.1, 0.11, 34.0, 99.50),
    ("05", "quat"): (0.13, 100, 0.72, 100, None), ("05", "6D"): (0.11, 100, 0.76, 100, None),
    ("05", "6D + AE"): (0.10, 41.6, 0.40, 27.7, 76.05), ("05", "A"): (0.12, 100, 0.72, 100, None),
    ("05", "A + DT"): (0.09, 79.1, 0.10, 39.2, 97.41),
}
#: The rows of Table I: (label, representation, OOD method or None).
TABLE1_ROWS = (("quat", "quat", None), ("6D", "6D", None), ("6D + AE", "6D", "ae"), ("A", "A", None),
               ("A + DT", "A", "dt"))


def split_numbers(metrics: dict[str, Any], split: str, method: str | None) -> tuple[float, float, float]:
    """(mean error over kept samples, kept %, precision %) of ``split`` for a run, with or without a method.

    Without a method every sample is kept; precision is then the clean share of the split. Missing
    metrics are NaN (e.g. a run trained without that OOD method).
    """
    def get(key: str) -> float:
        value = metrics.get(key)
        return float("nan") if value is None else float(value)

    if method is None:
        return get(f"{split}/err_mean_deg"), 100.0, 100.0 - get(f"{split}/corrupted_pct")
    return (get(f"{split}/{method}/err_mean_kept_deg"), get(f"{split}/{method}/kept_pct"),
            get(f"{split}/{method}/precision_pct"))


def _fmt(value: float | None, digits: int) -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}f}"


def find_run(runs: list[dict[str, Any]], config: dict[str, Any]) -> dict[str, Any] | None:
    """The last run whose config has every ``{dotted key: value}`` of ``config`` (compared as strings)."""
    found = None
    for run in runs:
        if all(str(_get(run["_cfg"], key)) == str(value) for key, value in config.items()):
            found = run
    return found


def table1(runs: list[dict[str, Any]], seqs: tuple[str, ...] = ("00", "02", "05")) -> tuple[str, list[list[Any]]]:
    """Table I in the paper's layout, each cell ``ours (paper)``. Returns (markdown, rows as numbers).

    Columns: normal test mean error (deg) / kept %, corrupted test mean error / kept % / precision %.
    """
    lines = ["| seq | model | normal err (deg) | normal kept % | corrupted err (deg) | corrupted kept % | precision % |",
             "|---|---|---|---|---|---|---|"]
    rows = []
    for seq in seqs:
        for label, rep, method in TABLE1_ROWS:
            run = find_run(runs, {"data.test_seq": seq, "rep.name": rep})
            if run is None:
                continue
            normal = split_numbers(run, "test", method)
            corrupted = split_numbers(run, "test_corrupted", method)
            paper = PAPER_TABLE1.get((seq, label))
            ours = (normal[0], normal[1], *corrupted)
            digits = (2, 1, 2, 1, 1)
            cells = []
            for i, (value, d) in enumerate(zip(ours, digits)):
                show_precision = i < 4 or method is not None
                theirs = paper[i] if paper else None
                cells.append(f"{_fmt(value if show_precision else None, d)} ({_fmt(theirs, d)})")
            lines.append(f"| {seq} | {label} | " + " | ".join(cells) + " |")
            rows.append([seq, label, *ours])
    return "\n".join(lines), rows


def split_table(runs: list[dict[str, Any]], splits: list[str]) -> tuple[str, list[list[Any]]]:
    """The MAV study (Fig. 8): per representation (and OOD method), mean error / kept % on each test split."""
    header = "| model | " + " | ".join(f"{s} err (deg) | {s} kept %" for s in splits) + " |"
    lines = [header, "|---|" + "---|---|" * len(splits)]
    rows = []
    for run in runs:
        rep = _get(run["_cfg"], "rep.name")
        keys = [parse_key(k) for k in run]
        methods = sorted({k.method for k in keys if k is not None and k.method is not None and k.q is None
                          and k.split in splits and k.metric == "kept_pct"})
        for method in [None, *methods]:
            label = rep if method is None else f"{rep} + {method.upper()}"
            numbers = [split_numbers(run, s, method)[:2] for s in splits]
            lines.append(f"| {label} | " + " | ".join(f"{_fmt(e, 2)} | {_fmt(k, 1)}" for e, k in numbers) + " |")
            rows.append([label, *[v for pair in numbers for v in pair]])
    return "\n".join(lines), rows


#: Columns of the belief table: (header, metrics key); ``{belief}`` is ``test`` for the raw belief and
#: ``test/calibrated`` for the temperature-calibrated one (its point metrics are the raw ones).
BELIEF_COLUMNS = (("err mean (deg)", "test/err_mean_deg"), ("err median (deg)", "test/err_median_deg"),
                  ("Acc@15 %", "test/acc15_pct"), ("log-likelihood", "{belief}/log_likelihood"),
                  ("calibration error", "{belief}/calibration_error"), ("entropy", "{belief}/entropy_mean"),
                  ("DT AUROC", "test_corrupted/dt/auroc"), ("train s", "train_time_s"))
#: The label columns of the belief table.
BELIEF_LABELS = ("data", "rep", "loss", "seed", "calibration")


def belief_table(runs: list[dict[str, Any]]) -> tuple[str, list[list[Any]]]:
    """Point error, accuracy, the belief's log-likelihood (Haar-normalised), calibration error and entropy,
    DT's AUROC and the training time per run (labelled by data, rep, loss and seed); a run evaluated
    with ``calibrate=temperature`` gets a second row for its calibrated belief."""
    lines = ["| " + " | ".join(BELIEF_LABELS) + " | " + " | ".join(h for h, _ in BELIEF_COLUMNS) + " |",
             "|---" * (len(BELIEF_LABELS) + len(BELIEF_COLUMNS)) + "|"]
    rows = []
    order = sorted(runs, key=lambda r: (str(r.get("data")), str(r.get("rep")), str(_get(r["_cfg"], "loss.name")),
                                        str(r.get("seed"))))
    for run in order:
        variants = [("none", "test")]
        if CALIBRATION_SCALE_KEY in run:
            variants.append((f"temperature (x{run[CALIBRATION_SCALE_KEY]:.3g})", f"test/{CALIBRATED}"))
        for calibration, belief in variants:
            label = [str(run.get("data")), str(run.get("rep")), str(_get(run["_cfg"], "loss.name")),
                     str(run.get("seed")), calibration]
            values = [run.get(key.format(belief=belief)) for _, key in BELIEF_COLUMNS]
            lines.append("| " + " | ".join(label) + " | " + " | ".join(_fmt(v, 3) for v in values) + " |")
            rows.append([*label, *values])
    return "\n".join(lines), rows


def reported_splits(runs: list[dict[str, Any]]) -> list[str]:
    """The test splits the runs report, in order: the splits evaluated with ``<split>/corrupted_pct``
    (every named split of the data module), else any ``<split>/err_mean_deg`` other than val/train.

    The first rule leaves out the ``test/err_*`` alias of a data module whose splits have other
    names (MAV: ``test`` repeats the first split, e.g. ``outdoor``).
    """
    names: list[str] = []
    for metric in ("corrupted_pct", "err_mean_deg"):
        for run in runs:
            for key in map(parse_key, run):
                if key is not None and key.method is None and key.metric == metric \
                        and key.split not in ("val", "train") and key.split not in names:
                    names.append(key.split)
        if names:
            break
    return names


#: The columns of :func:`shift_table`'s rows (shift.csv).
SHIFT_COLUMNS = ["method", "corruption", "severity", "auroc", "aurc_deg", "clean_kept_pct"]


def shift_label(cfg: Any) -> tuple[str, int]:
    """``(corruption, severity)`` of a run's ``data`` config; several corruption types (one split cycling
    through them) as ``a+b+c``."""
    corruption = _get(cfg, "data.corruption")
    label = "+".join(map(str, corruption)) if isinstance(corruption, (list, tuple)) else str(corruption)
    return label, int(_get(cfg, "data.severity") or 0)


def shift_header(label: str) -> str:
    """A shift label for a table header: ``mix of N`` for more than three types together."""
    n = label.count("+") + 1
    return f"mix of {n}" if n > 3 else label


def corrupted_split(runs: list[dict[str, Any]]) -> str:
    """The corrupted test split of a shift sweep: the one split named ``<clean>_corrupted`` with AUROCs
    (``test_corrupted`` for KITTI, ShapeNet and synthetic; ``<name>_corrupted`` for a named MAV split)."""
    names = sorted({k.split for r in runs for k in map(parse_key, r) if k is not None and k.metric == "auroc"
                    and k.split.endswith(CORRUPTED_SUFFIX)})
    if len(names) != 1:
        raise ValueError(f"the runs have {len(names)} corrupted test splits with AUROCs ({', '.join(names) or 'none'}): "
                         "name the one to tabulate (scripts/ood_tables.py --shift --split NAME)")
    return names[0]


def shift_table(runs: list[dict[str, Any]], split: str | None = None) -> tuple[str, list[list[Any]]]:
    """The shift benchmark: per OOD method and run (``data.corruption`` x ``data.severity``), the AUROC of
    corrupted against clean samples and the AURC (deg) on ``split`` (default :func:`corrupted_split`), and
    the clean kept % at the method's threshold on its clean copy (``split`` without ``_corrupted``). An
    AUROC below 0.5 (the score ranks corrupted samples as *more* trusted) is marked ``<chance``. The
    text holds the AUROCs as a method x shift matrix first, then one line per method and shift."""
    split = split or corrupted_split(runs)
    clean = split.removesuffix(CORRUPTED_SUFFIX)
    methods = sorted({k.method for r in runs for k in map(parse_key, r) if k is not None and k.method
                      and k.split == split and k.metric == "auroc" and k.q is None})
    shifts = sorted({shift_label(r["_cfg"]) for r in runs}, key=lambda s: (s[0].count("+"), s))  # mixes last
    lines = ["| method | corruption | severity | AUROC | AURC (deg) | clean kept % |", "|---|---|---:|---:|---:|---:|"]
    rows, auroc = [], {}
    for method in methods:
        for shift in shifts:
            run = next((r for r in runs if shift_label(r["_cfg"]) == shift), None)
            if run is None or f"{split}/{method}/auroc" not in run:
                continue
            a, c, k = (run.get(f"{split}/{method}/auroc"), run.get(f"{split}/{method}/aurc"),
                       run.get(f"{clean}/{method}/kept_pct"))
            mark = " <chance" if isinstance(a, float) and a < 0.5 else ""
            auroc[method, shift] = f"{_fmt(a, 2)}{'*' if mark else ''}"
            lines.append(f"| {method} | {shift[0]} | {shift[1]} | {_fmt(a, 3)}{mark} | {_fmt(c, 3)} | {_fmt(k, 1)} |")
            rows.append([method, *shift, a, c, k])
    matrix = ["AUROC per method (rows) and corruption / severity (columns); * below 0.5 (chance); "
              "`mix of N`: one split cycling through N types:", "",
              "| method | " + " | ".join(f"{shift_header(c)} {s}" for c, s in shifts) + " |", "|---" + "|---:" * len(shifts) + "|"]
    matrix += [f"| {m} | " + " | ".join(auroc.get((m, sh), "-") for sh in shifts) + " |" for m in methods]
    return "\n".join(matrix) + "\n\n" + "\n".join(lines), rows


#: The columns of :func:`selective_table`'s rows (selective.csv).
SELECTIVE_COLUMNS = ["run", "split", "score", "aurc_deg", "eaurc_deg", "spearman", "auroc"]
#: The references every split of :func:`selective_table` lists beside the scores.
SELECTIVE_REFERENCES = ("oracle", "random")


def run_label(run: dict[str, Any], keys: list[str]) -> str:
    """A run's label in a table: ``key=value`` of the config keys that differ between the runs, else its folder."""
    flat = _flatten(_with_defaults(run["_cfg"]))
    return ", ".join(f"{k}={json.loads(flat.get(k, 'null'))}" for k in keys) or str(run["_dir"].name)


def selective_table(runs: list[dict[str, Any]]) -> tuple[str, list[list[Any]]]:
    """Selective prediction: per run, split and uncertainty score (every ``<split>/<score>/eaurc`` a run
    reports: the belief's own scores and the OOD methods'), the AURC and E-AURC (deg), Spearman's rank
    correlation with the error and, on splits with corrupted samples, the AUROC; each split's oracle
    (E-AURC 0) and random score (AURC = the mean error) beside the scores."""
    keys = differing_config_keys(runs)
    by_seed = len({run.get("seed") for run in runs}) > 1
    lines = ["| run | split | score | AURC (deg) | E-AURC (deg) | Spearman | AUROC |", "|---|---|---|---:|---:|---:|---:|"]
    rows = []
    for run in runs:
        label = run_label(run, keys) + (f" (seed {run.get('seed')})" if by_seed else "")
        found = [k for k in map(parse_key, run) if k is not None and k.method and k.metric == "eaurc" and k.q is None]
        for split in dict.fromkeys(k.split for k in found):
            scores = sorted({k.method for k in found if k.split == split} - set(SELECTIVE_REFERENCES))
            for score in (*scores, *SELECTIVE_REFERENCES):
                values = [run.get(f"{split}/{score}/{m}") for m in ("aurc", "eaurc", "spearman", "auroc")]
                name = f"_{score}_" if score in SELECTIVE_REFERENCES else score
                lines.append(f"| {label} | {split} | {name} | " + " | ".join(_fmt(v, 3) for v in values) + " |")
                rows.append([label, split, score, *values])
    return "\n".join(lines), rows


def belief_summary(runs: list[dict[str, Any]]) -> str:
    """The belief table averaged over seeds: one row per setting (the config keys that differ between
    the runs, seeds aside) and calibration, each cell ``mean (sd)`` over the setting's runs."""
    keys = differing_config_keys(runs)
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for run in runs:
        flat = _flatten(_with_defaults(run["_cfg"]))
        groups.setdefault(tuple(flat.get(k, "null") for k in keys), []).append(run)
    lines = ["| setting | calibration | seeds | " + " | ".join(h for h, _ in BELIEF_COLUMNS) + " |",
             "|---" * (3 + len(BELIEF_COLUMNS)) + "|"]
    for values, group in sorted(groups.items()):
        label = ", ".join(f"{k}={json.loads(v)}" for k, v in zip(keys, values)) or "-"
        variants = [("none", "test")]
        if all(CALIBRATION_SCALE_KEY in r for r in group):
            variants.append(("temperature", f"test/{CALIBRATED}"))
        for calibration, belief in variants:
            cells = []
            for _, key in BELIEF_COLUMNS:
                v = [r[key.format(belief=belief)] for r in group if isinstance(r.get(key.format(belief=belief)), float)]
                cells.append("-" if not v else f"{statistics.fmean(v):.3f}" if len(v) == 1
                             else f"{statistics.fmean(v):.3f} ({statistics.stdev(v):.3f})")
            lines.append(f"| {label} | {calibration} | {len(group)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
