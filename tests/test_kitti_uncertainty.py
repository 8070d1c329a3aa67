"""experiment=kitti_uncertainty end to end, tiny, on panorama data of three scenes (training, validation and test)
written by scripts/make_demo_data.py (its settings: tests/test_config.py check_kitti_uncertainty)."""
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from conftest import REPO, run_script
from rotlearn.data import build_datamodule
from rotlearn.module import RotationModule


@pytest.fixture(scope="module")
def three_scenes(tmp_path_factory) -> Path:
    """A KITTI-layout root: training sequences of the mosaic, sequence 10 of one photograph, 00 of another."""
    import skimage

    photos = Path(skimage.__file__).parent / "data"
    out = tmp_path_factory.mktemp("pano")
    proc = subprocess.run([sys.executable, "scripts/make_demo_data.py", "--out", str(out), "--panorama", "mosaic",
                           "--trajectory", "car", "--frames", "9", "--mav-frames", "6",
                           "--val-panorama", str(photos / "cell.png"),
                           "--test-panorama", str(photos / "motorcycle_left.png")],
                          cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out / "kitti"


@pytest.mark.slow  # ~1 min: the generator and a train.py run
def test_a_tiny_run_fits_on_the_validation_scene_and_reports_every_score(three_scenes, tmp_path):
    run = tmp_path / "run"
    proc = run_script("train.py", "experiment=kitti_uncertainty", f"data.root={three_scenes}",
                      f"data.cache_dir={tmp_path / 'cache'}", "data.image_size=16", "data.batch_size=8",
                      "model.channels=[8,8,8,8,8,8,8]", "model.hidden=16", "trainer.max_epochs=1",
                      "logger=none", f"hydra.run.dir={run}", timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    m = json.loads((run / "metrics.json").read_text())
    assert m["test_corrupted/corrupted_pct"] == pytest.approx(100 * 4 / 8)  # the second half of 8 pairs erased
    for score in ("any", "dt", "entropy", "dt_band", "sharpness", "swap"):
        for key in ("aurc", "eaurc", "spearman"):
            assert f"test/{score}/{key}" in m and f"test_corrupted/{score}/{key}" in m
        assert f"test_corrupted/{score}/auroc" in m
    assert m["test/random/aurc"] == pytest.approx(m["test/err_mean_deg"], rel=1e-6) and "calibration/scale" in m
    # DT's threshold is the 0.75-quantile of the validation scene's dispersions (sequence 10), not the training pairs'
    module = RotationModule.load_from_checkpoint(str(run / "checkpoints" / "last.ckpt"), map_location="cpu").eval()
    data = build_datamodule("kitti", root=str(three_scenes), image_size=16, val_seq="10", test_seq="00",
                            cache_dir=str(tmp_path / "cache"))

    def dispersions(loader):
        with torch.inference_mode():
            return torch.cat([module.rep.dispersion(module(b["input"])) for b in loader]).double()

    val, train = dispersions(data.val_dataloader()), dispersions(data.ood_fit_dataloader())
    assert len(val) == 8 and len(train) == 6 * 8 * 2
    assert m["ood/dt/threshold"] == pytest.approx(float(torch.quantile(val, 0.75)), rel=1e-5)
    assert m["ood/dt/threshold"] != pytest.approx(float(torch.quantile(train, 0.75)), rel=1e-3)
