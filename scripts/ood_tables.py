"""The paper's OOD tables from a sweep directory, beside the paper's numbers.

    python train.py experiment=kitti_table1 data.root=/data/kitti/dataset
    python scripts/ood_tables.py outputs/kitti_table1/multiruns/<time>            # Table I + Fig. 7
    python train.py experiment=mav_fig8 data.root=demo_data/euroc
    python scripts/ood_tables.py outputs/mav_fig8/multiruns/<time> --splits       # the MAV study
    python train.py experiment=belief_synthetic
    python scripts/ood_tables.py outputs/belief_synthetic/multiruns/<time> --belief  # log-likelihood, calibration, AUROC
    python eval.py -m ckpt_path=<run>/checkpoints/last.ckpt ood=all data.corrupt_fraction=0.5 \
        data.corruption=noise,outliers,dropout,partial data.severity=1,3,5
    python scripts/ood_tables.py outputs/eval/multiruns/<time> --shift     # AUROC / AURC per method x shift
    python scripts/ood_tables.py <sweep or run dir> --selective   # AURC / E-AURC / Spearman per score, oracle, random

Writes table1.md/.csv and fig7.png (or splits.md/.csv and fig8.png, belief.md/.csv, selective.md/.csv, shift.md/.csv and the AUROC heatmap shift.png) into the directory
(or --out).
"""
import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rotlearn.paper_tables import (  # noqa: E402
    BELIEF_COLUMNS,
    BELIEF_LABELS,
    SELECTIVE_COLUMNS,
    belief_summary,
    belief_table,
    reported_splits,
    selective_table,
    split_table,
    table1,
)
from rotlearn.plots import plot_fig8, plot_split_errors  # noqa: E402
from rotlearn.results import collect_runs, write_csv  # noqa: E402
from rotlearn.shift_study import write_shift_report  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("root", type=Path, help="a sweep directory (or a single run)")
    parser.add_argument("--out", type=Path, default=None, help="where to write the outputs (default: root)")
    parser.add_argument("--splits", action="store_true",
                        help="one column pair per test split (MAV study) instead of Table I's layout")
    parser.add_argument("--belief", action="store_true",
                        help="point error, log-likelihood, calibration error and OOD AUROCs per run (belief study)")
    parser.add_argument("--shift", action="store_true",
                        help="AUROC / AURC / clean kept %% per OOD method x data.corruption x data.severity (an eval.py "
                             "sweep over corruptions)")
    parser.add_argument("--selective", action="store_true",
                        help="per run, split and uncertainty score: AURC, E-AURC, Spearman(score, error), AUROC, with "
                             "the oracle and a random score beside")
    parser.add_argument("--split", default=None,
                        help="--shift: the corrupted test split (default: the only one, e.g. test_corrupted)")
    parser.add_argument("--seqs", default="00,02,05", help="Table I: the test sequences, comma-separated")
    args = parser.parse_args()

    runs, failed = collect_runs(args.root)
    if not runs:
        print(f"no finished runs (metrics.json) under {args.root}", file=sys.stderr)
        return 1
    out = args.out or args.root
    out.mkdir(parents=True, exist_ok=True)
    if args.shift:
        try:
            print(write_shift_report(runs, failed, out, args.split, title=str(args.root)))
        except ValueError as err:
            print(f"Error: {err}", file=sys.stderr)
            return 1
        return 0
    if args.selective:
        text, rows = selective_table(runs)
        if not rows:
            print(f"no run under {args.root} reports selective metrics (<split>/<score>/eaurc)", file=sys.stderr)
            return 1
        text += ("\n\nHigher score = less trusted. AURC: mean error of the kept samples averaged over coverages; "
                 "E-AURC: its excess over the oracle's (0 = errors ranked perfectly); _random_: a score independent "
                 "of the error (Spearman 0).")
        header, name = SELECTIVE_COLUMNS, "selective"
    elif args.belief:
        text, rows = belief_table(runs)
        text = f"Mean (sd) over seeds:\n\n{belief_summary(runs)}\n\nPer run:\n\n{text}"
        header = [*BELIEF_LABELS, *[key.format(belief="belief") for _, key in BELIEF_COLUMNS]]
        name = "belief"
    elif args.splits:
        splits = reported_splits(runs)
        text, rows = split_table(runs, splits)
        header = ["model"] + [f"{s}/{c}" for s in splits for c in ("err_mean_kept_deg", "kept_pct")]
        name = "splits"
        plot_fig8(rows, splits, out / "fig8.png", title=str(args.root))
    else:
        text, rows = table1(runs, tuple(args.seqs.split(",")))
        if not rows:
            print(f"no run under {args.root} has data.test_seq in {args.seqs} and rep quat, 6D or A",
                  file=sys.stderr)
            return 1
        text += "\n\nEach cell: rotlearn (paper). Error: mean over the kept samples; precision: clean share of the kept."
        header = ["seq", "model", "normal_err_deg", "normal_kept_pct", "corrupted_err_deg", "corrupted_kept_pct",
                  "corrupted_precision_pct"]
        name = "table1"
        plot_split_errors(rows, out / "fig7.png", title=str(args.root))
    if failed:
        text += f"\n\n{len(failed)} failed runs:\n" + "\n".join(f"- {f['_dir']}: {f.get('error')}" for f in failed)
    (out / f"{name}.md").write_text(text + "\n")
    write_csv(out / f"{name}.csv", header, rows)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
