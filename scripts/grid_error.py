"""The normalisation error of an Implicit-PDF checkpoint's evaluation grid: the mean test log-likelihood of
its first ``n`` test samples on the grids of ``levels`` (N, 8N, ... points), raw and at ``scale``:

    python scripts/grid_error.py ckpt_path=<run>/checkpoints/last.ckpt [n=100] [levels=3,4] [scale=1.0]
        [device=cpu|cuda] [data=... data.<key>=...]

The change from one level to the next bounds what the coarser grid misses (docs/belief.md, "Normalisation
error"); rotlearn's evaluations use the checkpoint's ``rep.eval_grid``. ``scale``: a temperature to check
beside the raw belief, e.g. the ``calibration/scale`` of the run's metrics.json (1.0: the raw belief only).
The data are the checkpoint's training data (its run's config.yaml) with the ``data.*`` overrides given here,
as eval.py reads them. Cost: about ``n * 72 * 8^level`` scorer evaluations per level (0.13 s a sample at level
3 and 1.5 s at level 4 for the ShapeNet recipe's scorer on one CPU core).
"""
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rotlearn.artifacts import checkpoint_file  # noqa: E402
from rotlearn.cli import checkpoint_datamodule, script_options  # noqa: E402
from rotlearn.errors import ConfigError  # noqa: E402

CONF = Path(__file__).resolve().parents[1] / "conf"
#: This script's own options and their defaults (the other arguments are eval.py's Hydra data overrides).
OPTIONS = {"ckpt_path": None, "n": "100", "levels": None, "scale": "1.0", "device": "cpu"}


def parse(argv: list[str]) -> tuple[dict, list[str]]:
    """``key=value`` arguments -> this script's options (checked; ``levels`` None: the checkpoint's and the next)
    and the remaining Hydra overrides."""
    options, overrides = script_options(argv, OPTIONS)
    try:
        options["n"] = int(options["n"])
        options["scale"] = float(options["scale"])
        if options["levels"] is not None:
            options["levels"] = [int(v) for v in options["levels"].split(",")]
    except ValueError:
        raise ConfigError(f"n must be an integer, scale a number and levels comma-separated integers (e.g. levels=3,4); "
                          f"got n={options['n']!r}, scale={options['scale']!r}, levels={options['levels']!r}") from None
    if options["n"] < 1 or not options["scale"] > 0:
        raise ConfigError(f"n must be >= 1 and scale > 0, got n={options['n']}, scale={options['scale']}")
    if options["device"] not in ("cpu", "cuda"):
        raise ConfigError(f"device must be cpu or cuda, got {options['device']!r}")
    return options, overrides


def first_test_samples(module, datamodule, n: int):
    """The network's features (n', n_params) and targets (n', 3, 3) of the first ``n`` samples of the first test
    split (n' = n, or all of a smaller split)."""
    import torch

    datamodule.setup("test")
    loader = next(iter(datamodule.test_dataloaders().values()))
    xs, targets, have = [], [], 0
    with torch.no_grad():
        for batch in loader:
            xs.append(module(batch["input"].to(module.device)))
            targets.append(batch["target"].to(module.device))
            have += len(targets[-1])
            if have >= n:
                break
    return torch.cat(xs)[:n], torch.cat(targets)[:n]


def main(argv: list[str]) -> list[str]:
    from rotlearn.module import load_rotation_module
    from rotlearn.representations import ImplicitPDF
    from rotlearn.so3.grids import so3_grid_size

    options, overrides = parse(argv)
    ckpt = checkpoint_file(options["ckpt_path"])
    module = load_rotation_module(ckpt, map_location=options["device"]).eval()
    rep = module.rep
    if not isinstance(rep, ImplicitPDF):
        raise ConfigError(f"the checkpoint's rep={module.hparams.rep!r} has an exact normaliser: the grid check is "
                          "for rep=ipdf, whose belief is normalised over a grid")
    levels = options["levels"] or [rep.eval_grid, rep.eval_grid + 1]
    datamodule = checkpoint_datamodule(ckpt, overrides, CONF)
    x, R = first_test_samples(module, datamodule, options["n"])
    scales = [1.0] if options["scale"] == 1.0 else [1.0, options["scale"]]
    lines = [f"{ckpt}: mean test log-likelihood of {len(x)} samples (rep.eval_grid of the checkpoint: {rep.eval_grid})",
             "| level | grid points | scale | mean LL | change from the previous level | s per level |",
             "|---:|---:|---:|---:|---:|---:|"]
    rows, previous = {}, {}
    for level in levels:
        start = time.perf_counter()
        values = rep.mean_log_likelihood_by_level(x, R, [level], scales)[level]
        seconds = time.perf_counter() - start
        for scale, value in zip(scales, values):
            change = f"{value - previous[scale]:+.4f}" if scale in previous else ""
            rows.setdefault(scale, []).append(f"| {level} | {so3_grid_size(level):,} | {scale:g} | {value:.4f} | "
                                              f"{change} | {seconds:.1f} |")
            previous[scale] = value
    for scale in scales:
        lines += rows[scale]
    return lines


if __name__ == "__main__":
    try:
        print("\n".join(main(sys.argv[1:])), flush=True)
    except ConfigError as error:
        sys.exit(f"Error: {error}")
