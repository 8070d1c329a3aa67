"""Plots of the paper's figures (matplotlib, Agg backend; PNG files)."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rotlearn.paper_tables import shift_header  # noqa: E402
from rotlearn.results import _get, group_runs, read_history, test_errors  # noqa: E402


def learning_curve_bands(runs: list[dict[str, Any]], key: str, by: Sequence[str] = ("rep.name",)
                         ) -> dict[str, np.ndarray]:
    """Per group of runs with the same values of the config keys ``by`` (label ``value`` for one key,
    ``k=v, ...`` for several): the 10/50/90th percentiles over its runs of history column ``key`` per
    epoch, (3, n epochs), over the epochs every run has."""
    bands = {}
    for values, group in group_runs(runs, by).items():
        name = str(values[0]) if len(by) == 1 else ", ".join(f"{k}={v}" for k, v in zip(by, values))
        curves = [h[key] for h in map(read_history, group) if key in h]
        if curves:
            n = min(len(c) for c in curves)
            bands[f"{name} ({len(curves)} trials)"] = np.nanpercentile(np.stack([c[:n] for c in curves]),
                                                                       [10, 50, 90], axis=0)
    return bands


def plot_learning_curves(runs: list[dict[str, Any]], path: Path, by: Sequence[str] = ("rep.name",)) -> None:
    """Fig. 3: 10/50/90th percentiles over trials of the mean train and held-out error per epoch (log scale),
    one curve per group of runs with the same values of the config keys ``by``."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, key, title in ((axes[0], "train/err_mean_deg", "train"), (axes[1], "val/err_mean_deg", "held-out (val)")):
        for label, (p10, p50, p90) in learning_curve_bands(runs, key, by).items():
            epochs = np.arange(1, len(p50) + 1)
            (line,) = ax.plot(epochs, p50, label=label)
            ax.fill_between(epochs, p10, p90, alpha=0.25, color=line.get_color())
        ax.set_title(f"{title} error")
    for ax in axes:
        ax.set_yscale("log")
        ax.set_xlabel("epoch")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("mean angular error (deg)")
    axes[1].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_error_boxes(runs: list[dict[str, Any]], path: Path, by: str = "data.phi_max") -> None:
    """Fig. 4: box plots of per-sample test errors per representation for each value of ``by``."""
    values = sorted({_get(r["_cfg"], by) for r in runs}, key=lambda v: (v is None, v))
    reps = sorted({r["rep"] for r in runs})
    fig, ax = plt.subplots(figsize=(max(6, 2.2 * len(values)), 4))
    width = 0.8 / max(len(reps), 1)
    for i, rep in enumerate(reps):
        data, positions = [], []
        for j, value in enumerate(values):
            errs = [test_errors(r) for r in runs if r["rep"] == rep and _get(r["_cfg"], by) == value]
            errs = np.concatenate(errs) if errs else np.empty(0)
            if errs.size:
                data.append(errs)
                positions.append(j + (i - (len(reps) - 1) / 2) * width)
        if data:
            bp = ax.boxplot(data, positions=positions, widths=width * 0.9, patch_artist=True, showfliers=False)
            color = f"C{i}"
            for box in bp["boxes"]:
                box.set_facecolor(color)
                box.set_alpha(0.6)
            ax.plot([], [], color=color, linewidth=6, alpha=0.6, label=rep)
    ax.set_xticks(range(len(values)), [str(v) for v in values])
    ax.set_xlabel(by.split(".")[-1] + (" (deg)" if by == "data.phi_max" else ""))
    ax.set_ylabel("test angular error (deg)")
    ax.set_yscale("log")
    ax.legend()
    ax.grid(True, axis="y", which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_fig5b(runs: list[dict[str, Any]], path: Path, key: str = "val/err_mean_deg") -> None:
    """Fig. 5b (ShapeNet): per representation, left the 10/50/90th percentiles over trials of the
    held-out error per epoch (``key`` in history.csv), right box plots of the final per-sample test
    errors of all trials pooled (test_errors_deg.csv); log scales."""
    fig, (ax_c, ax_b) = plt.subplots(1, 2, figsize=(11, 4), gridspec_kw={"width_ratios": [2, 1]})
    reps, boxes, n_curves = [], [], 0
    for i, ((rep,), group) in enumerate(group_runs(runs, ["rep.name"]).items()):
        color = f"C{i}"
        curves = [h[key] for h in map(read_history, group) if key in h]
        if curves:
            n = min(len(c) for c in curves)
            p10, p50, p90 = np.nanpercentile(np.stack([c[:n] for c in curves]), [10, 50, 90], axis=0)
            epochs = np.arange(1, n + 1)
            ax_c.plot(epochs, p50, color=color, label=f"{rep} ({len(curves)} trials)")
            ax_c.fill_between(epochs, p10, p90, alpha=0.25, color=color)
            n_curves += 1
        errs = [e for e in map(test_errors, group) if e.size]
        if errs:
            reps.append(rep)
            boxes.append(np.concatenate(errs))
    if boxes:
        bp = ax_b.boxplot(boxes, patch_artist=True, showfliers=False, whis=(10, 90))
        for i, box in enumerate(bp["boxes"]):
            box.set_facecolor(f"C{i}")
            box.set_alpha(0.6)
        ax_b.set_xticks(range(1, len(reps) + 1), reps)
    ax_c.set(xlabel="epoch", ylabel="mean held-out error (deg)", yscale="log", title="held-out error per epoch")
    ax_b.set(ylabel="test error (deg)", yscale="log", title="final test errors (whiskers 10/90 %)")
    for ax in (ax_c, ax_b):
        ax.grid(True, which="both", alpha=0.3)
    if n_curves:
        ax_c.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_risk_coverage(curves: list[tuple[str, str, float, float]], path: Path) -> None:
    """Mean error of the kept samples against the kept fraction, every (score, split) on one axis; the
    oracle's curves (score ``oracle``: the smallest errors first) dashed in their split's colour."""
    fig, ax = plt.subplots(figsize=(6, 4))
    keys = sorted({(m, s) for m, s, _, _ in curves}, key=lambda k: (k[1], k[0] == "oracle", k[0]))
    split_colour: dict[str, Any] = {}
    for method, split in keys:
        pts = np.array([(c, e) for m, s, c, e in curves if (m, s) == (method, split)])
        if method == "oracle":
            ax.plot(pts[:, 0], pts[:, 1], "--", color=split_colour.get(split, "k"), label=f"oracle / {split}")
        else:
            line, = ax.plot(pts[:, 0], pts[:, 1], label=f"{method} / {split}")
            split_colour.setdefault(split, line.get_color())
    ax.set_xlabel("kept fraction (coverage)")
    ax.set_ylabel("mean error of kept samples (deg)")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_dispersion_scatter(fit: dict[str, Any], splits: dict[str, dict[str, Any]], threshold: float, path: Path) -> None:
    """Fig. 6: error against tr(Lambda) for the training set and every test split, with the DT threshold.

    The x axis is linear, as the paper's, over the 0.5-100th percentile of all plotted scores (tr(Lambda)
    <= 0; its scale grows with training, so fixed limits would not fit every model).
    """
    fig, ax = plt.subplots(figsize=(6, 4))
    sets = [("train", fit)] + list(splits.items())
    plotted = []
    for i, (name, res) in enumerate(sets):
        if "dispersion" not in res:
            continue
        d, e = res["dispersion"].numpy(), res["err_deg"].numpy()
        plotted.append(d)
        corrupted = res["corrupted"].numpy().astype(bool)
        if corrupted.any():
            ax.scatter(d[~corrupted], e[~corrupted], s=6, alpha=0.5, color=f"C{i}", label=f"{name} (clean)")
            ax.scatter(d[corrupted], e[corrupted], s=6, alpha=0.5, marker="x", color=f"C{i + 3}", label=f"{name} (corrupted)")
        else:
            ax.scatter(d, e, s=6, alpha=0.5, color=f"C{i}", label=name)
    ax.axvline(threshold, color="k", linestyle="--", label="DT threshold")
    if plotted:
        scores = np.concatenate(plotted + [np.array([threshold])])
        lo, hi = np.percentile(scores, 0.5), scores.max()
        pad = 0.03 * max(hi - lo, 1e-12)
        ax.set_xlim(lo - pad, hi + pad)
    ax.set_yscale("log")
    ax.set_xlabel("tr(Lambda)")
    ax.set_ylabel("angular error (deg)")
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_reliability(calibration: dict[str, tuple[Any, Any]], path: Path) -> None:
    """Reliability diagram: fraction of targets inside the belief's x % HDR against x, per split."""
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    ax.plot([0, 1], [0, 1], "k--", linewidth=1, label="calibrated")
    for split, (levels, fractions) in calibration.items():
        ax.plot(np.asarray(levels), np.asarray(fractions), marker="o", markersize=3, label=split)
    ax.set_xlabel("HDR level x")
    ax.set_ylabel("fraction of targets inside the x-HDR")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_split_errors(rows: list[list[Any]], path: Path, title: str = "") -> None:
    """Fig. 7: mean error per test sequence (x) and method (bars), normal and corrupted test sets.

    ``rows``: ``[seq, method, normal err, normal kept %, corrupted err, corrupted kept %, precision %]``.
    """
    seqs = list(dict.fromkeys(r[0] for r in rows))
    methods = list(dict.fromkeys(r[1] for r in rows))
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    width = 0.8 / max(len(methods), 1)
    for ax, col, name in ((axes[0], 2, "normal test"), (axes[1], 4, "corrupted test")):
        for j, method in enumerate(methods):
            values = [next((r[col] for r in rows if r[0] == s and r[1] == method), float("nan")) for s in seqs]
            ax.bar([i + (j - (len(methods) - 1) / 2) * width for i in range(len(seqs))], values, width,
                   label=method, color=f"C{j}")
        ax.set_xticks(range(len(seqs)), [f"seq {s}" for s in seqs])
        ax.set_title(name)
        ax.grid(True, axis="y", alpha=0.3)
    axes[0].set_ylabel("mean error of kept samples (deg)")
    axes[1].legend(fontsize=7)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_fig8(rows: list[list[Any]], splits: list[str], path: Path, title: str = "") -> None:
    """Fig. 8: mean error of the kept samples per test split (x) and model (bars).

    ``rows``: ``[model label, split 1 err, split 1 kept %, split 2 err, ...]`` as from ``split_table``.
    """
    fig, ax = plt.subplots(figsize=(2.2 + 1.6 * len(splits), 3.8))
    width = 0.8 / max(len(rows), 1)
    for j, row in enumerate(rows):
        x = [i + (j - (len(rows) - 1) / 2) * width for i in range(len(splits))]
        ax.bar(x, [row[1 + 2 * i] for i in range(len(splits))], width, label=row[0], color=f"C{j}")
    ax.set_xticks(range(len(splits)), [s.replace("_", " ") for s in splits], fontsize=8)
    ax.set_ylabel("mean error of kept samples (deg)")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=7)
    if title:
        ax.set_title(title, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_shift_auroc(rows: list[list[Any]], path: Path, title: str = "") -> None:
    """The shift benchmark as a heatmap: AUROC per OOD method (rows) and corruption x severity (columns),
    from the rows of :func:`rotlearn.paper_tables.shift_table` (``[method, corruption, severity, auroc,
    ...]``); 0.5 (chance) white, above blue, below (the score trusts corrupted samples more) red."""
    methods = sorted({r[0] for r in rows})
    shifts = sorted({(r[1], r[2]) for r in rows}, key=lambda s: (s[0].count("+"), s[0], s[1]))
    grid = np.full((len(methods), len(shifts)), np.nan)
    for method, corruption, severity, auroc, *_ in rows:
        if isinstance(auroc, float):
            grid[methods.index(method), shifts.index((corruption, severity))] = auroc
    fig, ax = plt.subplots(figsize=(1.0 + 0.42 * len(shifts), 1.2 + 0.4 * len(methods)))
    image = ax.imshow(grid, cmap="RdBu", vmin=0.0, vmax=1.0, aspect="auto")
    for (i, j), v in np.ndenumerate(grid):
        if np.isfinite(v):
            ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=6, color="white" if abs(v - 0.5) > 0.35 else "black")
    ax.set_yticks(range(len(methods)), methods, fontsize=7)
    labels = [f"{shift_header(c)} {s}" for c, s in shifts]
    ax.set_xticks(range(len(shifts)), labels, rotation=90, fontsize=7)
    fig.colorbar(image, ax=ax, label="AUROC (corrupted vs clean)", fraction=0.03)
    ax.set_title(title or "AUROC per method and corruption x severity", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _row_label(header: list[str], row: list[Any], n_keys: int) -> str:
    """The first of the ``n_keys`` key columns' value, then the others as ``(key=value, ...)``."""
    rest = ", ".join(f"{k}={v}" for k, v in zip(header[1:n_keys], row[1:n_keys]))
    return f"{row[0]} ({rest})" if rest else str(row[0])


#: Characters of legend labels that fit side by side under plot_symsol's 12-inch figure (small font).
LEGEND_CHARS = 150


def draw_symsol(ax_ll, ax_err, header: list[str], rows: list[list[Any]]) -> None:
    """The SYMSOL study's figure from :func:`rotlearn.results.symsol_table`'s ``header`` / ``rows`` (the
    columns before ``trials`` name a row, e.g. ``A (trainer.max_epochs=20)``): per shape and for the whole split ("all") one bar per row, on
    ``ax_ll`` the mean log-likelihood over the equivalents (Haar-normalised: uniform 0), on ``ax_err`` the
    median error (deg) to the nearest equivalent; the legend below the figure. Each bar's gid is
    ``"<stat>:<row label>:<shape>"``."""
    shapes = [h.removesuffix(" LL") for h in header if h.endswith(" LL")] + ["all"]
    width, n_keys = 0.8 / max(len(rows), 1), header.index("trials")
    for i, row in enumerate(rows):
        label = _row_label(header, row, n_keys)
        for ax, stat in ((ax_ll, "LL"), (ax_err, "median")):
            heights = [row[header.index(stat if s == "all" else f"{s} {stat}")] for s in shapes]
            bars = ax.bar(np.arange(len(shapes)) + (i - (len(rows) - 1) / 2) * width, heights, width,
                          color=f"C{i}", label=label)
            for bar, shape in zip(bars, shapes):
                bar.set_gid(f"{stat}:{label}:{shape}")
    ax_ll.axhline(0.0, color="k", lw=0.8)
    ax_ll.set(ylabel="log-likelihood of the equivalents (uniform = 0)", title="belief on the equivalent set")
    ax_err.set(ylabel="median error to the nearest equivalent (deg)", title="mode")
    for ax in (ax_ll, ax_err):
        ax.set_xticks(range(len(shapes)), shapes)
        ax.grid(True, axis="y", alpha=0.3)
    handles, labels = ax_ll.get_legend_handles_labels()
    widest = max((len(label) for label in labels), default=1)  # columns that fit the figure's width
    ax_ll.figure.legend(handles, labels, fontsize="small", loc="outside lower center",
                        ncol=max(1, min(len(rows), 3, LEGEND_CHARS // widest)))


def plot_symsol(header: list[str], rows: list[list[Any]], path: Path) -> None:
    """:func:`draw_symsol` on a new two-panel figure, saved to ``path``."""
    fig, (ax_ll, ax_err) = plt.subplots(1, 2, figsize=(12, 4.5), layout="constrained")
    draw_symsol(ax_ll, ax_err, header, rows)
    fig.savefig(path, dpi=120)
    plt.close(fig)
