"""A failed start never destroys a finished run; a mistake in the config is told apart from a failed
training; a bug keeps its traceback."""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from conftest import QUIET_CLI, run_script
from rotlearn.errors import ConfigError, UnknownNameError, UnknownOptionError
from rotlearn.guard import NonFiniteError
from rotlearn.results import collect_runs
from rotlearn.sweep import ERROR_FILE, run_recorded
from rotlearn.train import train

TINY = [*QUIET_CLI, "trainer.max_epochs=1", "data.rotations_per_batch=4", "data.matches_per_rotation=8",
        "data.batches_per_epoch=1", "data.n_val=4", "data.n_test=4"]


def run_files(run_dir: Path) -> dict[str, bytes]:
    """The bytes of every file the run wrote (not Hydra's .hydra/ and train.log, nor failed_* records)."""
    return {str(p.relative_to(run_dir)): p.read_bytes() for p in sorted(run_dir.rglob("*"))
            if p.is_file() and p.parts[len(run_dir.parts)] != ".hydra" and p.name != "train.log"
            and not p.name.startswith("failed_")}


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("finished") / "run"
    proc = run_script("train.py", *TINY, f"hydra.run.dir={run_dir}", timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return run_dir


@pytest.mark.parametrize("typo, message", [
    ("nonfinite=skipp", "nonfinite='skipp' is not valid; allowed: error, skip"),  # the first check
    ("rep.solver=eighh", "rep.solver='eighh' is not valid"),  # found while the model is built
])
def test_a_typo_on_resume_leaves_the_finished_run_as_it_was(finished_run, typo, message):
    """Resuming a finished run with a typo: metrics.json, config.yaml, checkpoints, history.csv and
    test errors keep their bytes, the failure goes to failed_<time>.json (status invalid_config) and its
    traceback beside, and results.py still counts the run as finished. Catches a failure record
    written over metrics.json, a config.yaml written before the set-up's checks, and a failed_ record
    results.py mistakes for the run's own."""
    assert json.loads((finished_run / "metrics.json").read_text())["test/err_mean_deg"] > 0
    before = run_files(finished_run)
    assert {"metrics.json", "config.yaml", "history.csv", "checkpoints/last.ckpt"} <= set(before)
    records = set(finished_run.glob("failed_*.json"))

    proc = run_script("train.py", *TINY, f"hydra.run.dir={finished_run}", "ckpt_path=last", typo, timeout=240)
    assert proc.returncode == 1 and f"Error: {message}" in proc.stderr
    assert "Traceback" not in proc.stderr

    after = run_files(finished_run)
    new = [p for p in finished_run.glob("failed_*.json") if p not in records]
    assert len(new) == 1
    record = json.loads(new[0].read_text())
    assert record["status"] == "invalid_config" and message in record["error"]
    traceback_file = new[0].with_name(new[0].stem + "_error.txt")
    assert "Traceback" in traceback_file.read_text() and str(traceback_file) in proc.stderr
    assert after == before
    assert not (finished_run / ERROR_FILE).exists()
    runs, failed = collect_runs(finished_run)
    assert [r["_dir"] for r in runs] == [finished_run] and failed == []


def fresh_cfg(tmp_path: Path):
    return OmegaConf.create({"paths": {"output_dir": str(tmp_path)}, "rep": {"name": "A"}, "data": {"name": "synthetic"},
                             "seed": 0})


def fail_with(error: BaseException):
    def job(_):
        raise error
    return job


def test_a_config_mistake_is_told_apart_from_a_failed_training(tmp_path):
    """A ConfigError records status invalid_config, a training failure (NonFiniteError) status failed;
    results.py reports each with its status. Catches every failure recorded alike."""
    for name, error in (("config", ConfigError("optim.lr must be > 0, got -1")),
                        ("training", NonFiniteError("non-finite loss (nan) in training batch 0 of epoch 3"))):
        with pytest.raises(SystemExit, match="Error: "):
            run_recorded(fresh_cfg(tmp_path / name), fail_with(error))
    status = {p.parent.name: json.loads(p.read_text())["status"] for p in tmp_path.glob("*/metrics.json")}
    assert status == {"config": "invalid_config", "training": "failed"}
    runs, failed = collect_runs(tmp_path)
    assert runs == [] and {(f["_dir"].name, f["status"]) for f in failed} == {("config", "invalid_config"),
                                                                            ("training", "failed")}


def test_train_raises_the_set_ups_user_errors_as_config_errors(cfg_factory):
    """A bad value, an unknown option and a missing checkpoint before training are ConfigErrors with
    their message, the original error as the cause, nothing written. Catches a set-up error that a
    sweep would record as a failed training, or a config.yaml written for a run that never started."""
    cases = [(["optim.lr=-1"], ValueError, "optim.lr must be > 0, got -1"),
             (["+rep.solvr=eigh"], UnknownOptionError, "representation 'A' has no option 'solvr'"),
             (["ckpt_path=last"], FileNotFoundError, "ckpt_path=last but .* does not exist")]
    for overrides, cause, message in cases:
        cfg = cfg_factory(overrides)
        with pytest.raises(ConfigError, match=message) as info:
            train(cfg)
        assert isinstance(info.value.__cause__ or info.value, cause)
        assert not Path(cfg.paths.output_dir).exists()


@pytest.mark.parametrize("error", [TypeError("unsupported operand"), KeyError("rep")])
def test_a_type_or_key_error_from_code_keeps_its_traceback(tmp_path, error):
    """A TypeError or KeyError that rotlearn did not raise for a user's input is a bug: re-raised as is
    (its traceback printed), recorded as failed. Catches TypeError or KeyError treated as user errors."""
    with pytest.raises(type(error)):
        run_recorded(fresh_cfg(tmp_path), fail_with(error))
    assert json.loads((tmp_path / "metrics.json").read_text())["status"] == "failed"


@pytest.mark.parametrize("error", [UnknownOptionError("representation 'A' has no option 'solvr'"),
                                   UnknownNameError("unknown representation 'B'; valid names: 6D, A")])
def test_unknown_options_and_names_are_user_errors(tmp_path, error):
    """rotlearn's own TypeError and KeyError kinds print their message alone (no KeyError quotes) and
    record invalid_config. Catches a registry raising the bare built-ins again."""
    with pytest.raises(SystemExit, match=f"^Error: {re.escape(error.args[0])}"):
        run_recorded(fresh_cfg(tmp_path), fail_with(error))
    assert json.loads((tmp_path / "metrics.json").read_text())["status"] == "invalid_config"
