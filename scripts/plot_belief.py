"""Draw the beliefs of a trained model's first test samples over SO(3) (rotlearn.belief_plots):

    python scripts/plot_belief.py ckpt_path=<run>/checkpoints/last.ckpt n=6 [source=samples|grid]
        [points=2000] [seed=0] [device=cpu|cuda] [out=beliefs.png] [data=... data.<key>=...]

Any belief representation, any data module. Without ``data=...`` the checkpoint's training data (its run's
config.yaml) is used, with the ``data.*`` overrides given here on top, as eval.py does. The samples are the
first ``n`` of the first test split (at most one evaluation batch); samples with equivalent rotations
(data=symsol) show every equivalent as a ground-truth circle.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rotlearn.artifacts import checkpoint_file  # noqa: E402
from rotlearn.belief_plots import POINTS, SOURCES, write_test_beliefs  # noqa: E402
from rotlearn.cli import checkpoint_datamodule, script_options  # noqa: E402
from rotlearn.errors import ConfigError  # noqa: E402

CONF = Path(__file__).resolve().parents[1] / "conf"
#: This script's own options and their defaults (the other arguments are eval.py's Hydra overrides).
OPTIONS = {"ckpt_path": None, "n": 6, "source": "samples", "points": POINTS, "seed": 0, "device": "cpu",
           "out": "beliefs.png"}


def parse(argv: list[str]) -> tuple[dict, list[str]]:
    """``key=value`` arguments -> this script's options (checked) and the remaining Hydra overrides."""
    options, overrides = script_options(argv, OPTIONS)
    for key in ("n", "points", "seed"):
        try:
            options[key] = int(options[key])
        except ValueError:
            raise ConfigError(f"{key} must be an integer, got {options[key]!r}") from None
    if options["n"] < 1 or options["points"] < 1:
        raise ConfigError(f"n and points must be >= 1, got n={options['n']}, points={options['points']}")
    if options["source"] not in SOURCES:
        raise ConfigError(f"source={options['source']!r} is not valid; allowed: {', '.join(SOURCES)}")
    if options["device"] not in ("cpu", "cuda"):
        raise ConfigError(f"device must be cpu or cuda, got {options['device']!r}")
    return options, overrides


def main(argv: list[str]) -> Path:
    from rotlearn.module import load_rotation_module

    options, overrides = parse(argv)
    ckpt = checkpoint_file(options["ckpt_path"])
    datamodule = checkpoint_datamodule(ckpt, overrides, CONF)
    module = load_rotation_module(ckpt, map_location=options["device"])
    if not module.rep.has_belief:
        raise ConfigError(f"the checkpoint's rep={module.hparams.rep!r} defines no belief to draw")
    return write_test_beliefs(module, datamodule, Path(options["out"]), n=options["n"], source=options["source"],
                              points=options["points"], seed=options["seed"])


if __name__ == "__main__":
    try:
        print(f"wrote {main(sys.argv[1:])}")
    except ConfigError as error:
        sys.exit(f"Error: {error}")
