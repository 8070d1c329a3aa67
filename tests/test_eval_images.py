"""eval.py on an image-pair checkpoint: the training data config (KITTI layout) is reused, OOD methods apply."""
import json
import subprocess
import sys

import pytest

from conftest import REPO, compose_config, shrink
from test_data_kitti import write_kitti
from rotlearn.train import train


def test_eval_py_on_a_kitti_checkpoint_with_every_method(tmp_path):
    write_kitti(tmp_path / "k", n_frames=6)
    run_dir = tmp_path / "train"
    cfg = compose_config(["rep=A", "data=kitti", f"data.root={tmp_path / 'k'}", "data.test_seq=00",
                          "data.train_seqs=[02]", "data.image_size=16", "data.batch_size=4",
                          "model.channels=[8,8,8,8,8,8,8]", "model.hidden=16"])
    train(shrink(cfg, run_dir))
    out = tmp_path / "eval"
    proc = subprocess.run([sys.executable, "eval.py", f"ckpt_path={run_dir}/checkpoints/last.ckpt", "ood=all",
                           "ood.ae.epochs=1", "ood.ae.widths=[4,8]", "data.corrupt_fraction=0.5",
                           f"hydra.run.dir={out}"], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    m = json.loads((out / "metrics.json").read_text())
    assert m["data"] == "kitti" and m["test_corrupted/corrupted_pct"] == pytest.approx(40.0)  # the last 2 of 5 pairs
    for method in ("dt", "entropy", "ae"):
        assert 0.0 <= m[f"test_corrupted/{method}/kept_pct"] <= 100.0
    bad = subprocess.run([sys.executable, "eval.py", f"ckpt_path={run_dir}/checkpoints/last.ckpt", "ood.qq=1"],
                         cwd=REPO, capture_output=True, text=True, timeout=300)
    assert bad.returncode != 0 and "unknown config key 'ood.qq'" in bad.stderr and "Valid keys of ood" in bad.stderr
