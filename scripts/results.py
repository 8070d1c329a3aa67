"""Results of a run or a sweep directory: a table (markdown + CSV) and the paper's plots.

    python scripts/results.py outputs/wahba_fig3/multiruns/<time> --fig3
    python scripts/results.py outputs/wahba_fig4/multiruns/<time> --fig4
    python scripts/results.py outputs/shapenet_fig5/multiruns/<time> --fig5b
    python scripts/results.py <folder of symsol runs> --symsol

Writes results.md, results.csv (and fig3.png / fig4.png / fig5b.png + fig5b.md, the ShapeNet table beside
the published numbers) into the directory (or --out); --symsol writes symsol.md, symsol.csv and symsol.png (the SYMSOL protocol's metrics per shape
and representation).
"""
import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rotlearn.plots import plot_error_boxes, plot_fig5b, plot_learning_curves, plot_symsol  # noqa: E402
from rotlearn.results import (  # noqa: E402
    collect_runs,
    fig5b_table,
    summarize,
    symsol_shapes,
    symsol_table,
    to_markdown,
    write_csv,
)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("root", type=Path, help="a run directory or a multirun (sweep) directory")
    parser.add_argument("--out", type=Path, default=None, help="where to write the outputs (default: root)")
    parser.add_argument("--metric", default="test/err_mean_deg", help="per-run metric summarised over trials")
    parser.add_argument("--fig3", action="store_true", help="plot Fig. 3 (learning-curve percentile bands)")
    parser.add_argument("--fig4", action="store_true", help="plot Fig. 4 (error box plots per phi_max)")
    parser.add_argument("--fig5b", action="store_true",
                        help="plot Fig. 5b (ShapeNet: held-out error percentiles per epoch, final test error boxes)")
    parser.add_argument("--symsol", action="store_true",
                        help="the SYMSOL table and figure (per shape: log-likelihood of the equivalents, spread, "
                             "median error to the nearest, Acc@15)")
    parser.add_argument("--box-by", default="data.phi_max", help="config key on the x axis of the box plot")
    parser.add_argument("--curves-by", default="rep.name",
                        help="--fig3: comma-separated config keys, one learning curve per combination of their values")
    args = parser.parse_args()

    runs, failed = collect_runs(args.root)
    failures = f"{len(failed)} failed runs:\n" + "\n".join(f"- {f['_dir']} ({f['status']}): {f['error']}" for f in failed)
    if not runs:
        print(f"no finished runs (metrics.json) under {args.root}" + (f"\n\n{failures}" if failed else ""),
              file=sys.stderr)
        return 1
    out = args.out or args.root
    out.mkdir(parents=True, exist_ok=True)
    header, rows = summarize(runs, args.metric)
    table = to_markdown(header, rows)
    notes = f"\n\n{len(runs)} finished runs; statistics over trials of `{args.metric}` and over all test samples."
    if failed:
        notes += f"\n\n{failures}"
    (out / "results.md").write_text(table + notes + "\n")
    write_csv(out / "results.csv", header, rows)
    print(table + notes)
    if args.fig3:
        plot_learning_curves(runs, out / "fig3.png", by=args.curves_by.split(","))
        print(f"wrote {out / 'fig3.png'}")
    if args.fig4:
        plot_error_boxes(runs, out / "fig4.png", by=args.box_by)
        print(f"wrote {out / 'fig4.png'}")
    if args.fig5b:
        plot_fig5b(runs, out / "fig5b.png")
        header, rows = fig5b_table(runs)
        table = to_markdown(header, rows)
        (out / "fig5b.md").write_text(table + "\n\nmean / median / p90: over every test sample of the group's trials "
                                      "(deg); published: mean test errors of other papers, their own budgets.\n")
        write_csv(out / "fig5b.csv", header, rows)
        print(f"\n{table}\nwrote {out / 'fig5b.png'}, {out / 'fig5b.md'}")
    if args.symsol:
        if not symsol_shapes(runs):
            print(f"no run under {args.root} has per-shape symmetry metrics (data=symsol)", file=sys.stderr)
            return 1
        header, rows = symsol_table(runs)
        table = to_markdown(header, rows)
        (out / "symsol.md").write_text(table + "\n\nPer shape and overall: the mean over trials of each run's test "
                                       "statistic; LL: log-likelihood of the equivalent rotations (Haar, uniform 0; IPDF's "
                                       "convention 2.29 lower), spread and median in degrees, acc15 in %.\n")
        write_csv(out / "symsol.csv", header, rows)
        plot_symsol(header, rows, out / "symsol.png")
        print(f"\n{table}\nwrote {out / 'symsol.png'}, {out / 'symsol.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
