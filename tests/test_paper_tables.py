"""The OOD tables script (Table I, the split table, the belief table) on constructed sweep directories."""
import json
import subprocess
import sys

import yaml

from conftest import REPO
from rotlearn.paper_tables import PAPER_TABLE1, split_numbers


def write_run(path, cfg, metrics):
    path.mkdir(parents=True)
    (path / "config.yaml").write_text(yaml.safe_dump(cfg))
    (path / "metrics.json").write_text(json.dumps(metrics))


def kitti_metrics(rep, base):
    m = {"rep": rep, "data": "kitti", "seed": 0, "test/err_mean_deg": base, "test/corrupted_pct": 0.0,
         "test_corrupted/err_mean_deg": 4 * base, "test_corrupted/corrupted_pct": 50.0}
    for method, kept in (("ae", 40.0), ("dt", 70.0)):
        m |= {f"test/{method}/err_mean_kept_deg": base / 2, f"test/{method}/kept_pct": kept,
              f"test/{method}/precision_pct": 100.0, f"test_corrupted/{method}/err_mean_kept_deg": base,
              f"test_corrupted/{method}/kept_pct": kept / 2, f"test_corrupted/{method}/precision_pct": 90.0}
    return m


def test_split_numbers_with_and_without_a_method():
    m = kitti_metrics("A", 0.2)
    assert split_numbers(m, "test_corrupted", None) == (0.8, 100.0, 50.0)
    assert split_numbers(m, "test_corrupted", "dt") == (0.2, 35.0, 90.0)
    err, kept, precision = split_numbers(m, "test", "missing")
    assert err != err and kept != kept  # NaN: the run has no such method


def test_table1_layout_beside_the_paper(tmp_path):
    sweep = tmp_path / "sweep"
    for i, (seq, rep) in enumerate((s, r) for s in ("00", "02") for r in ("quat", "6D", "A")):
        write_run(sweep / str(i), {"rep": {"name": rep}, "data": {"name": "kitti", "test_seq": seq}},
                  kitti_metrics(rep, 0.1 * (i + 1)))
    (sweep / "9").mkdir()
    (sweep / "9" / "config.yaml").write_text(yaml.safe_dump({"rep": {"name": "A"}}))  # a run that crashed
    proc = subprocess.run([sys.executable, "scripts/ood_tables.py", str(sweep)], cwd=REPO, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    lines = (sweep / "table1.md").read_text().splitlines()
    rows = [line for line in lines if line.startswith("| 0")]
    assert len(rows) == 10  # 2 sequences x quat, 6D, 6D + AE, A, A + DT
    a_dt = next(line for line in rows if line.startswith("| 02 | A + DT |"))
    paper = PAPER_TABLE1[("02", "A + DT")]
    # run 5 (seq 02, A): base error 0.6 -> DT keeps 70 % with error 0.3; corrupted 0.6 / 35 % / 90 %
    assert a_dt == (f"| 02 | A + DT | 0.30 ({paper[0]:.2f}) | 70.0 ({paper[1]:.1f}) | 0.60 ({paper[2]:.2f}) | "
                    f"35.0 ({paper[3]:.1f}) | 90.0 ({paper[4]:.1f}) |")
    quat = next(line for line in rows if line.startswith("| 00 | quat |"))
    assert quat.endswith("| 100.0 (100.0) | - (-) |")  # no precision for a model that keeps everything
    assert "1 failed runs" in proc.stdout
    assert (sweep / "fig7.png").stat().st_size > 0
    assert (sweep / "table1.csv").read_text().startswith("seq,model,normal_err_deg")


def test_split_and_belief_tables(tmp_path):
    sweep = tmp_path / "mav"
    for i, loss in enumerate(("chordal", "bingham")):
        m = {"rep": "A", "data": "mav", "seed": 0, "test/err_mean_deg": 1.0 + i,  # Lightning's alias of test_outdoor
             "test_outdoor/err_mean_deg": 1.0 + i, "test_outdoor/corrupted_pct": 0.0,
             "test_indoor/err_mean_deg": 3.0, "test_indoor/corrupted_pct": 0.0,
             "test_outdoor/dt/err_mean_kept_deg": 0.5, "test_outdoor/dt/kept_pct": 75.0,
             "test_indoor/dt/err_mean_kept_deg": 1.5, "test_indoor/dt/kept_pct": 20.0,
             "test/log_likelihood": -3.0 + i, "test/calibration_error": 0.1, "test_corrupted/dt/auroc": 0.9,
             **({"calibration/scale": 40.0, "test/calibrated/log_likelihood": 1.5} if i == 0 else {})}
        write_run(sweep / str(i), {"rep": {"name": "A"}, "loss": {"name": loss}, "data": {"name": "mav"}}, m)
    proc = subprocess.run([sys.executable, "scripts/ood_tables.py", str(sweep), "--splits"], cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    text = (sweep / "splits.md").read_text()
    assert "test_outdoor err (deg) | test_outdoor kept %" in text and "test_indoor err (deg)" in text
    assert "| A + DT | 0.50 | 75.0 | 1.50 | 20.0 |" in text
    assert text.startswith("| model | test_outdoor err (deg) |")  # the alias is left out
    assert (sweep / "fig8.png").stat().st_size > 0
    proc = subprocess.run([sys.executable, "scripts/ood_tables.py", str(sweep), "--belief"], cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    belief = (sweep / "belief.md").read_text()
    assert "| mav | A | bingham | 0 | none | 2.000 | - | - | -2.000 | 0.100 | - | 0.900 | - |" in belief
    assert "| mav | A | chordal | 0 | temperature (x40) | 1.000 | - | - | 1.500 | - | - | 0.900 | - |" in belief


def test_shift_table_per_method_and_corruption(tmp_path):
    sweep = tmp_path / "shift"
    shifts = (("noise", 1, 0.42), ("noise", 5, 0.99), ("blur", 3, 0.8), (["noise", "blur"], 3, 0.7))
    for i, (corruption, severity, auroc) in enumerate(shifts):
        m = {"rep": "A", "data": "kitti", "seed": 0, "test/dt/kept_pct": 75.0, "test_corrupted/dt/auroc": auroc,
             "test_corrupted/dt/aurc": 1.0 + i, "test_corrupted/entropy/auroc": 0.5}
        write_run(sweep / str(i), {"rep": {"name": "A"}, "data": {"name": "kitti", "corruption": corruption,
                                                                  "severity": severity}}, m)
    proc = subprocess.run([sys.executable, "scripts/ood_tables.py", str(sweep), "--shift"], cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    text = (sweep / "shift.md").read_text()
    assert "| dt | noise | 1 | 0.420 <chance | 1.000 | 75.0 |" in text  # worse than chance is named
    assert "| dt | noise | 5 | 0.990 | 2.000 | 75.0 |" in text and "| dt | blur | 3 | 0.800 | 3.000 | 75.0 |" in text
    assert "| entropy | blur | 3 | 0.500 | - | - |" in text
    assert "| dt | noise+blur | 3 | 0.700 | 4.000 | 75.0 |" in text  # one split cycling through two types
    assert "| method | blur 3 | noise 1 | noise 5 | noise+blur 3 |" in text  # the AUROC matrix
    assert "| dt | 0.80 | 0.42* | 0.99 | 0.70 |" in text and "| entropy | 0.50 | 0.50 | 0.50 | 0.50 |" in text
    assert (sweep / "shift.csv").read_text().startswith("method,corruption,severity,auroc,aurc_deg,clean_kept_pct")
    assert (sweep / "shift.png").stat().st_size > 0


def test_shift_table_calls_a_split_of_many_types_a_mix_and_puts_it_last():
    from rotlearn.paper_tables import shift_table

    types = ["noise", "outliers", "dropout", "partial"]
    runs = [{"_cfg": {"data": {"corruption": c, "severity": 3}}, "test_corrupted/dt/auroc": a, "test/dt/kept_pct": 75.0}
            for c, a in ((types, 0.9), ("noise", 0.8), ("partial", 0.7))]
    text, rows = shift_table(runs)
    assert "| method | noise 3 | partial 3 | mix of 4 3 |" in text and "| dt | 0.80 | 0.70 | 0.90 |" in text
    assert ["dt", "noise+outliers+dropout+partial", 3, 0.9, None, 75.0] in rows  # the long table keeps the types


def test_shift_table_finds_a_named_corrupted_split_and_asks_when_there_are_several(tmp_path):
    """MAV: the corrupted copy of test split `test_outdoor` is `test_outdoor_corrupted`; its clean kept % is read
    from `test_outdoor`. With two corrupted splits, --split names the one to tabulate."""
    sweep = tmp_path / "shift"
    m = {"rep": "A", "data": "mav", "seed": 0, "test_outdoor/dt/kept_pct": 70.0, "test_outdoor_corrupted/dt/auroc": 0.9,
         "test_outdoor_corrupted/dt/aurc": 2.0, "test_indoor/dt/kept_pct": 10.0, "test_indoor_corrupted/dt/auroc": 0.6}
    write_run(sweep / "0", {"rep": {"name": "A"}, "data": {"name": "mav", "corruption": "blur", "severity": 3}}, m)
    script = [sys.executable, "scripts/ood_tables.py", str(sweep), "--shift"]
    proc = subprocess.run(script, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and "2 corrupted test splits with AUROCs (test_indoor_corrupted, test_outdoor_corrupted)" in proc.stderr
    assert "Traceback" not in proc.stderr
    proc = subprocess.run([*script, "--split", "test_outdoor_corrupted"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "| dt | blur | 3 | 0.900 | 2.000 | 70.0 |" in (sweep / "shift.md").read_text()


def test_belief_summary_averages_seeds_per_setting():
    from rotlearn.paper_tables import belief_summary

    runs = []
    for seed, err in ((0, 1.0), (1, 3.0)):
        for conc, ll in (("linear", 5.0), ("log", 7.0)):
            cfg = {"seed": seed, "rep": {"name": "A", "concentration": conc}, "loss": {"name": "nll"},
                   "callbacks": {"path": f"/runs/{seed}{conc}"}}
            runs.append({"_cfg": cfg, "test/err_mean_deg": err, "test/log_likelihood": ll + seed})
    runs.append({"_cfg": {"seed": 2, "rep": {"name": "A"}, "loss": {"name": "nll"}},  # written before the option:
                 "test/err_mean_deg": 2.0, "test/log_likelihood": 6.0})           # its schema default, linear
    text = belief_summary(runs)
    assert "| rep.concentration=linear | none | 3 | 2.000 (1.000) | - | - | 5.667 (0.577) |" in text
    assert "| rep.concentration=log | none | 2 | 2.000 (1.414) | - | - | 7.500 (0.707) |" in text


def test_learning_curves_group_by_any_config_keys(tmp_path):
    """results.py --fig3 --curves-by: one band per combination of the keys' values, percentiles over its runs."""
    from rotlearn.plots import learning_curve_bands

    runs = []
    for i, (norm, lr, curve) in enumerate((("none", 5e-4, [2.0, 2.0, 2.0]), ("batch", 2e-3, [3.0, 1.5, 1.0]),
                                           ("batch", 2e-3, [5.0, 2.5, 1.2, 0.9]))):
        run = tmp_path / str(i)
        run.mkdir()
        (run / "history.csv").write_text("epoch,val/err_mean_deg\n" + "".join(f"{e},{v}\n" for e, v in enumerate(curve)))
        runs.append({"_dir": str(run), "_cfg": {"model": {"norm": norm}, "optim": {"lr": lr}, "rep": {"name": "A"}}})
    bands = learning_curve_bands(runs, "val/err_mean_deg", by=("model.norm", "optim.lr"))
    assert sorted(bands) == ["model.norm=batch, optim.lr=0.002 (2 trials)", "model.norm=none, optim.lr=0.0005 (1 trials)"]
    batch = bands["model.norm=batch, optim.lr=0.002 (2 trials)"]
    assert batch.shape == (3, 3)  # the epochs both runs have
    assert batch[1].tolist() == [4.0, 2.0, 1.1]  # medians of (3, 5), (1.5, 2.5), (1.0, 1.2)
    assert list(learning_curve_bands(runs, "val/err_mean_deg")) == ["A (3 trials)"]  # the default: per rep


def test_selective_table_lists_scores_then_oracle_and_random(tmp_path):
    sweep = tmp_path / "sel"
    for seed, rho in ((0, 0.25), (1, 0.5)):
        m = {"rep": "A", "data": "kitti", "seed": seed, "test/err_mean_deg": 2.0,
             "test/dt/aurc": 1.5, "test/dt/eaurc": 0.5, "test/dt/spearman": rho,
             "test/entropy/aurc": 1.6, "test/entropy/eaurc": 0.6, "test/entropy/spearman": rho - 0.1,
             "test/oracle/aurc": 1.0, "test/oracle/eaurc": 0.0, "test/oracle/spearman": 1.0,
             "test/random/aurc": 2.0, "test/random/eaurc": 1.0, "test/random/spearman": 0.0,
             "test_corrupted/dt/eaurc": 0.2, "test_corrupted/dt/auroc": 0.9, "test/dt@q0.9/eaurc": 9.0}
        write_run(sweep / str(seed), {"rep": {"name": "A"}, "seed": seed, "data": {"name": "kitti"}}, m)
    proc = subprocess.run([sys.executable, "scripts/ood_tables.py", str(sweep), "--selective"], cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    text = (sweep / "selective.md").read_text()
    rows = [line for line in text.splitlines() if line.startswith("| 0 (seed 0) | test |")]
    assert rows == ["| 0 (seed 0) | test | dt | 1.500 | 0.500 | 0.250 | - |",
                    "| 0 (seed 0) | test | entropy | 1.600 | 0.600 | 0.150 | - |",
                    "| 0 (seed 0) | test | _oracle_ | 1.000 | 0.000 | 1.000 | - |",
                    "| 0 (seed 0) | test | _random_ | 2.000 | 1.000 | 0.000 | - |"]
    assert "| 1 (seed 1) | test_corrupted | dt | - | 0.200 | - | 0.900 |" in text
    assert "9.000" not in text  # a second quantile's keys are not a score of their own
    assert (sweep / "selective.csv").read_text().startswith("run,split,score,aurc_deg,eaurc_deg,spearman,auroc")
