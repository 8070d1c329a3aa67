"""rotlearn.results on sweep folders written by hand: which config keys a table shows, the SYMSOL table and figure."""
import functools
import json
import math
import subprocess
import sys
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
from omegaconf import OmegaConf

from conftest import compose_config, shrink
from rotlearn.artifacts import write_config
from rotlearn.plots import draw_symsol
from rotlearn.results import (
    collect_runs,
    differing_config_keys,
    fig5b_table,
    summarize,
    symsol_shapes,
    symsol_table,
)


@functools.lru_cache(maxsize=None)
def composed(overrides: tuple[str, ...]) -> dict:
    """The resolved config ``train.py <overrides>`` runs (its output folder a fixed one)."""
    cfg = shrink(compose_config(list(overrides)), Path("outputs/run"))
    return OmegaConf.to_container(cfg, resolve=True)


def write_sweep(root, trials: list[list[str]]) -> list[dict]:
    """A multirun folder ``root/<i>/`` per trial: the config.yaml ``train.py <overrides>`` would write and a
    metrics.json; returns the collected runs."""
    for i, overrides in enumerate(trials):
        run = root / str(i)
        run.mkdir(parents=True)
        cfg = composed(tuple(overrides))
        write_config(run, cfg)
        (run / "metrics.json").write_text(json.dumps({"rep": cfg["rep"]["name"], "seed": 0, "epochs": 1,
                                                      "test/err_mean_deg": 1.0 + i}))
    runs, failed = collect_runs(root)
    assert not failed and len(runs) == len(trials)
    return runs


@pytest.mark.parametrize("group, choices, shown", [
    # scheduler=none has _target_ null and interval epoch; cosine its own class, interval step, warm-up keys
    ("scheduler", ("none", "cosine"), ["scheduler._target_"]),
    ("optim", ("adam", "sgd"), ["optim._target_"]),  # sgd alone has momentum
])
def test_a_target_group_choice_hides_the_keys_that_follow_from_it(tmp_path, group, choices, shown):
    """Planted bug caught: the filter keyed on ``<group>.name`` only (the optim / scheduler nodes have none)."""
    runs = write_sweep(tmp_path, [[f"{group}={c}"] for c in choices])
    assert differing_config_keys(runs) == shown
    header, rows = fig5b_table(runs)
    targets = [OmegaConf.load(r["_dir"] / "config.yaml")[group]._target_ for r in runs]  # one trial each
    assert header[:2] == ["rep", group] and len(header) == 9
    assert sorted((row[:3] for row in rows), key=str) == sorted((["A", t, 1] for t in targets), key=str)


def test_an_option_set_beside_the_group_choice_stays_shown(tmp_path):
    """A key that differs within one choice is not the choice's: shown (planted bug caught: hiding every
    key of a group whose choice differs)."""
    runs = write_sweep(tmp_path, [["scheduler=none"], ["scheduler=cosine"],
                                  ["scheduler=cosine", "scheduler.min_lr_ratio=0.1"]])
    assert differing_config_keys(runs) == ["scheduler._target_", "scheduler.min_lr_ratio"]


def test_a_name_group_choice_still_hides_its_options(tmp_path):
    """rep=A against rep=6D: rep.solver (A's alone) follows rep.name."""
    runs = write_sweep(tmp_path, [["rep=A"], ["rep=6D"]])
    assert differing_config_keys(runs) == ["rep.name"]


def test_a_resumed_run_is_not_a_setting(tmp_path):
    """A run resumed with ckpt_path=last groups with its fresh twin (ckpt_path is where it continued from)."""
    runs = write_sweep(tmp_path, [["optim.lr=1e-3"], ["optim.lr=1e-3", "ckpt_path=last"], ["optim.lr=2e-3"]])
    assert differing_config_keys(runs) == ["optim.lr"]


@pytest.mark.parametrize("keys, ncol", [(0, 3), (3, 2)])
def test_the_symsol_legend_takes_as_many_columns_as_fit(keys, ncol):
    """Three rows named by the representation alone sit side by side; named by three more keys each (67
    characters) two to a line (planted bug caught: three columns of such labels ran past the figure's edges)."""
    names = ["data.n_train", "rep.k", "trainer.max_epochs"][:keys]
    header = ["rep", *names, "trials", "tet LL", "tet median", "LL", "median"]
    rows = [["A_mix", *[10000 + i] * keys, 1, 1.0, 2.0, 1.0, 2.0] for i in range(3)]
    fig, (ax_ll, ax_err) = plt.subplots(1, 2)
    draw_symsol(ax_ll, ax_err, header, rows)
    assert fig.legends[0]._ncols == ncol
    plt.close(fig)


def test_the_results_table_groups_by_every_differing_key_and_pools_only_seeds(tmp_path):
    """An lr sweep over two seeds: one row per learning rate, its trials the seeds (planted bug caught: the
    table grouped by a fixed key list without optim.lr and pooled the three trials into one row)."""
    runs = write_sweep(tmp_path, [["optim.lr=1e-3", "seed=0"], ["optim.lr=1e-3", "seed=1"], ["optim.lr=1e-2", "seed=0"]])
    header, rows = summarize(runs)
    assert header[:3] == ["rep", "optim.lr", "trials"]
    # metrics.json of trial i holds test/err_mean_deg = 1 + i: lr 1e-3 -> trials 0, 1; lr 1e-2 -> trial 2
    assert sorted((row[1], row[2], row[4]) for row in rows) == [(0.001, 2, 1.5), (0.01, 1, 3.0)]


def write_symsol_run(run, overrides: tuple[str, ...], metrics: dict) -> None:
    run.mkdir(parents=True)
    write_config(run, composed(("experiment=symsol_points", "data.shapes=[tet,cone]", *overrides)))
    (run / "metrics.json").write_text(json.dumps({"epochs": 1, "test/err_mean_deg": 1.0, **metrics}))


def sym_metrics(ll_tet: float, ll_cone: float, err: float) -> dict:
    """Per-shape and overall sym metrics of a belief run (overall LL the mean of the shapes')."""
    out = {"train_time_s": 10.0}
    for scope, ll in (("test/tet/sym", ll_tet), ("test/cone/sym", ll_cone), ("test/sym", (ll_tet + ll_cone) / 2)):
        out.update({f"{scope}/log_likelihood": ll, f"{scope}/spread_deg": 20.0, f"{scope}/err_median_deg": err,
                    f"{scope}/acc15_pct": 50.0})
    return out


def test_symsol_table_and_figure_average_seeds_and_keep_point_rows(tmp_path):
    """Two seeds of A averaged per shape, a point representation (6D: errors only) with NaN likelihoods;
    the IPDF column is the mean minus log(pi^2); the figure's bars are the table's numbers; the command
    writes the three files."""
    write_symsol_run(tmp_path / "a0", ("rep=A", "loss=nll", "seed=0"), sym_metrics(1.0, 4.0, 10.0))
    write_symsol_run(tmp_path / "a1", ("rep=A", "loss=nll", "seed=1"), sym_metrics(2.0, 5.0, 20.0))
    six_d = {f"{s}/err_median_deg": 30.0 for s in ("test/tet/sym", "test/cone/sym", "test/sym")}
    write_symsol_run(tmp_path / "d0", ("rep=6D", "loss=chordal"), {**six_d, "train_time_s": 4.0})
    runs, failed = collect_runs(tmp_path)
    assert not failed and symsol_shapes(runs) == ["tet", "cone"]
    header, rows = symsol_table(runs)
    by_rep = {row[0]: dict(zip(header, row)) for row in rows}
    a, d = by_rep["A"], by_rep["6D"]
    assert a["trials"] == 2 and a["tet LL"] == 1.5 and a["cone LL"] == 4.5 and a["LL"] == 3.0
    assert a["tet median"] == 15.0 and a["LL sd"] == pytest.approx(0.5) and a["train s"] == 10.0
    assert a["LL (IPDF)"] == pytest.approx(3.0 - 2 * math.log(math.pi))
    assert math.isnan(d["tet LL"]) and math.isnan(d["LL"]) and d["cone median"] == 30.0

    fig, (ax_ll, ax_err) = plt.subplots(1, 2)
    draw_symsol(ax_ll, ax_err, header, rows)
    bars = {p.get_gid(): p.get_height() for ax in (ax_ll, ax_err) for p in ax.patches}
    plt.close(fig)
    assert header[:2] == ["rep", "loss"]  # the rows' labels: "A (loss=nll)", "6D (loss=chordal)"
    assert bars["LL:A (loss=nll):cone"] == 4.5 and bars["LL:A (loss=nll):all"] == 3.0
    assert bars["median:6D (loss=chordal):tet"] == 30.0 and np.isnan(bars["LL:6D (loss=chordal):cone"])
    assert len(bars) == 2 * 2 * 3  # 2 rows x 2 stats x (2 shapes + all)

    out = tmp_path / "report"
    res = subprocess.run([sys.executable, "scripts/results.py", str(tmp_path), "--symsol", "--out", str(out)],
                         cwd=Path(__file__).resolve().parents[1], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "| A | nll | 2 | 1.500 |" in (out / "symsol.md").read_text()
    assert (out / "symsol.png").stat().st_size > 10_000 and (out / "symsol.csv").exists()
