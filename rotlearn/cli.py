"""The commands: ``rotlearn-train``, ``rotlearn-eval``, ``rotlearn-predict`` (pyproject.toml ``[project.scripts]``)
and a checkout's ``python train.py`` / ``eval.py`` / ``predict.py``, which call the same functions here.

Each command reads its overrides from ``sys.argv``, refuses an override of a key that does not exist
(:func:`rotlearn.config_check.check_cli_overrides`) and runs Hydra's main over the configs of ``conf_dir``:
by default the package :mod:`rotlearn.conf` (the checkout's ``conf/``, mapped by pyproject.toml's
``package-dir``: a wheel holds a copy, an editable install reads the checkout's folder), the checkout's scripts
pass their own ``conf/``. Importing this module registers the config schema (:mod:`rotlearn.config_schema`),
so both roads compose the same configs. A run writes under ``outputs/`` of the current folder (or
``hydra.run.dir``); a user's mistake ends the command with a one-line message and exit status 1
(:func:`rotlearn.sweep.run_recorded`), a bug with its traceback.
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Callable

import hydra
from omegaconf import DictConfig, OmegaConf

import rotlearn.config_schema  # noqa: F401  (registers the config schema before Hydra composes)
from rotlearn.config_check import UnknownKeyError, check_cli_overrides
from rotlearn.errors import ConfigError


def package_conf_dir() -> Path:
    """The folder of the installed configs (the package ``rotlearn.conf``)."""
    import rotlearn.conf

    return Path(rotlearn.conf.__file__).resolve().parent


def check_overrides(argv: list[str], conf_dir: Path, config_name: str) -> None:
    """Exit with the valid keys if an override of ``argv`` names a key that ``<conf_dir>/<config_name>.yaml`` lacks."""
    try:
        check_cli_overrides(argv, conf_dir, config_name)
    except UnknownKeyError as error:
        sys.exit(f"Error in the command line: {error}")


def run_hydra(task: Callable[[DictConfig], Any], conf_dir: Path | None, config_name: str, argv: list[str]) -> None:
    """Hydra's main of ``task`` over ``<conf_dir>/<config_name>.yaml`` (``conf_dir`` None: the ConfigStore) with
    the overrides ``argv`` (Hydra's own options such as ``--cfg job`` or ``-m`` included). The job's name (its log:
    ``<name>.log``) is set by each config's ``hydra.job.name``."""
    sys.argv = [sys.argv[0], *argv]
    config_path = None if conf_dir is None else str(Path(conf_dir).resolve())
    hydra.main(version_base="1.3", config_path=config_path, config_name=config_name)(task)()


def train_job(cfg: DictConfig) -> float | None:
    """One training run; prints its summary and returns the ``optimized_metric`` (what a sweeper such as Optuna minimises).
    The config's checks that need no Lightning (:func:`rotlearn.config_check.check_train_config`) run before
    Lightning and the data modules are imported (rotlearn.train), so that such a mistake is answered in seconds."""
    from rotlearn.config_check import check_train_config
    from rotlearn.sweep import config_errors

    with config_errors():
        check_train_config(cfg)
    from rotlearn.train import format_summary, train

    metrics, _ = train(cfg)
    print(format_summary(metrics))
    return metrics.get(cfg.get("optimized_metric"))


def train_task(cfg: DictConfig) -> float | None:
    """Hydra's task of ``rotlearn-train``: a failing job leaves error.txt and metrics.json (status invalid_config
    or failed; beside a finished run, failed_<time>.json); in a multirun it returns the worst value (rotlearn/sweep.py)."""
    from rotlearn.sweep import run_recorded

    return run_recorded(cfg, train_job)


def train_main(conf_dir: Path | None = None) -> None:
    """``rotlearn-train [overrides]`` (``python train.py``): train a rotation regressor (conf/train.yaml)."""
    conf_dir = conf_dir or package_conf_dir()
    argv = sys.argv[1:]
    check_overrides(argv, conf_dir, "train")
    run_hydra(train_task, conf_dir, "train", argv)


def choose_training_data(argv: list[str]) -> list[str]:
    """Without ``data=...`` on the command line, select the data module the checkpoint was trained on."""
    from rotlearn.artifacts import training_run_config

    if any(a.startswith("data=") for a in argv):
        return argv
    ckpt = next((a.split("=", 1)[1] for a in argv if a.startswith("ckpt_path=")), None)
    train_cfg = training_run_config(ckpt) if ckpt else None
    if train_cfg is not None and "data" in train_cfg:
        return argv + [f"data={train_cfg.data.name}"]
    return argv


def script_options(argv: list[str], defaults: dict[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """A checkout script's ``key=value`` arguments -> its own options (the keys of ``defaults``, given values as
    strings, the others their default) and the remaining ones (Hydra overrides); an argument that is not
    ``key=value``, or no ``ckpt_path``, is a ConfigError naming the options."""
    options, overrides = dict(defaults), []
    for arg in argv:
        key, sep, value = arg.partition("=")
        if not sep:
            raise ConfigError(f"argument {arg!r} is not key=value; options: {', '.join(defaults)}, data=..., data.<key>=...")
        if key in defaults:
            options[key] = value
        else:
            overrides.append(arg)
    if options.get("ckpt_path") is None:
        raise ConfigError("ckpt_path is missing: give ckpt_path=<run>/checkpoints/last.ckpt")
    return options, overrides


def checkpoint_datamodule(ckpt: Path, overrides: list[str], conf_dir: Path):
    """The data module that ``eval.py ckpt_path=<ckpt> <overrides>`` evaluates: the checkpoint's training data
    (:func:`choose_training_data`, :func:`rotlearn.evaluate.resolve_data_config`) with the ``data.*`` overrides on top,
    or another data module named by ``data=...``; configs from ``conf_dir``."""
    from hydra import compose, initialize_config_dir

    from rotlearn.data import build_datamodule
    from rotlearn.evaluate import resolve_data_config

    overrides = choose_training_data([f"ckpt_path={ckpt}", *overrides])
    with initialize_config_dir(config_dir=str(Path(conf_dir).resolve()), version_base="1.3"):
        cfg = compose(config_name="eval", overrides=overrides)
    kwargs = OmegaConf.to_container(resolve_data_config(cfg, overrides), resolve=True)
    return build_datamodule(kwargs.pop("name"), **kwargs)


def eval_job(cfg: DictConfig) -> None:
    """One evaluation; prints the split metrics and the run directory. A missing checkpoint is refused before
    Lightning is imported (rotlearn.evaluate), so that the mistake is answered in seconds."""
    from hydra.core.hydra_config import HydraConfig

    from rotlearn.artifacts import checkpoint_file

    if OmegaConf.is_missing(cfg, "ckpt_path"):
        raise ConfigError("ckpt_path must be given, e.g. eval.py ckpt_path=<run>/checkpoints/last.ckpt")
    checkpoint_file(cfg.ckpt_path)
    from rotlearn.evaluate import evaluate

    metrics = evaluate(cfg, user_overrides=list(HydraConfig.get().overrides.task))
    for key, value in metrics.items():
        if "/" in key and not key.startswith("ood/"):
            print(f"{key:45s} {value:.4f}" if isinstance(value, float) else f"{key:45s} {value}")
    print(f"run directory: {cfg.paths.output_dir}")


def eval_task(cfg: DictConfig) -> None:
    """Hydra's task of ``rotlearn-eval``: a failing evaluation leaves error.txt and metrics.json, as a training run."""
    from rotlearn.sweep import run_recorded

    run_recorded(cfg, eval_job)


def eval_main(conf_dir: Path | None = None) -> None:
    """``rotlearn-eval ckpt_path=PATH [overrides]`` (``python eval.py``): evaluate a checkpoint, with OOD
    rejection (conf/eval.yaml)."""
    conf_dir = conf_dir or package_conf_dir()
    argv = choose_training_data(sys.argv[1:])
    check_overrides(argv, conf_dir, "eval")
    run_hydra(eval_task, conf_dir, "eval", argv)


def check_predict_keys(argv: list[str], config: DictConfig) -> None:
    """Exit with the valid keys if an override names a key that conf/predict.yaml does not have."""
    valid = [k for k in config if k not in ("defaults", "hydra")]
    for arg in argv:
        key = arg.split("=", 1)[0]
        if "=" in arg and not key.startswith("hydra") and key not in valid:
            sys.exit(f"Error in the command line: unknown key {key!r} in {arg!r}; valid keys: {', '.join(valid)}")


def predict_task(cfg: DictConfig) -> None:
    """Hydra's task of ``rotlearn-predict``: the predictions CSV; a user's mistake exits with its message alone
    (``HYDRA_FULL_ERROR=1``: with the traceback)."""
    import os

    from rotlearn.predict import predict_command
    from rotlearn.sweep import is_user_error

    missing = [key for key in ("ckpt_path", "input") if OmegaConf.is_missing(cfg, key)]
    if missing:
        sys.exit(f"Error: {' and '.join(missing)} must be given, e.g. predict.py ckpt_path=<run>/checkpoints/last.ckpt "
                 "input=<folder | manifest.csv | inputs.npy> out=predictions.csv")
    try:
        out = predict_command(str(cfg.ckpt_path), str(cfg.input), str(cfg.out), ood=str(cfg.ood),
                              batch_size=cfg.batch_size, device=str(cfg.device),
                              thresholds=None if cfg.thresholds is None else str(cfg.thresholds))
    except Exception as error:
        if is_user_error(error) and os.environ.get("HYDRA_FULL_ERROR") != "1":
            sys.exit(f"Error: {error}")
        raise
    print(f"predictions: {out}")


# Hydra takes a task function of a package's module as that package's configs (pkg://rotlearn, where the folder
# rotlearn/ood/ would make `ood=` a config group); predict's config is the ConfigStore's alone, as for a script's task.
predict_task.__module__ = "__main__"


def predict_main(conf_dir: Path | None = None) -> None:
    """``rotlearn-predict ckpt_path=PATH input=<folder | manifest.csv | inputs.npy> out=predictions.csv
    [ood=auto|none|dt|entropy|swap|any] [batch_size=64] [device=auto]`` (``python predict.py``; conf/predict.yaml)."""
    from hydra.core.config_store import ConfigStore

    config = OmegaConf.load((conf_dir or package_conf_dir()) / "predict.yaml")
    # Stored rather than read from conf/, where `ood` is a config group: here it is a plain key.
    ConfigStore.instance().store(name="predict", node=config)
    argv = sys.argv[1:]
    check_predict_keys(argv, config)
    run_hydra(predict_task, None, "predict", argv)
