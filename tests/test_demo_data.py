"""scripts/make_demo_data.py: the KITTI and EuRoC layouts it writes load, with exact targets."""
import importlib.util
import subprocess
import sys

import cv2
import numpy as np
import pytest
import torch

from conftest import REPO
from rotlearn.data import build_datamodule
from rotlearn.so3 import angular_distance_deg


@pytest.fixture(scope="module")
def demo():
    """scripts/make_demo_data.py as a module."""
    spec = importlib.util.spec_from_file_location("make_demo_data", REPO / "scripts" / "make_demo_data.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_demo_layouts_load_and_frames_follow_the_rotations(tmp_path):
    photos = tmp_path / "photos"
    photos.mkdir()
    rng = np.random.default_rng(0)
    for k in range(2):  # smooth random textures stand in for photographs
        img = cv2.GaussianBlur(rng.integers(0, 256, (240, 320, 3), dtype=np.uint8), (0, 0), 3)
        cv2.imwrite(str(photos / f"p{k}.png"), img)
    out = tmp_path / "demo"
    run = subprocess.run([sys.executable, "scripts/make_demo_data.py", "--out", str(out), "--images", str(photos),
                          "--frames", "4", "--mav-frames", "12"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr

    kitti = build_datamodule("kitti", root=str(out / "kitti"), image_size=16, cache_dir=str(tmp_path / "c"))
    kitti.setup()
    assert len(kitti._train) == 7 * 3 * 2 and kitti.input_shape == (6, 16, 16)
    poses = np.loadtxt(out / "kitti" / "poses" / "00.txt").reshape(-1, 3, 4)[:, :, :3]
    expected = torch.from_numpy(poses[1:].transpose(0, 2, 1) @ poses[:-1]).float()
    test = torch.cat([b["target"] for b in kitti.test_dataloader()])
    assert angular_distance_deg(test, expected).max() < 1e-3

    # The frames are views of a camera that only rotates: frame k+1 warped by the homography of
    # the target rotation R_21 (x_2 ~ K R_21 x_1) matches frame k in the image centre.
    f1, f2 = (cv2.imread(str(out / "kitti" / "sequences" / "00" / "image_2" / f"{k:06d}.png")).astype(float)
              for k in (0, 1))
    h, w = f1.shape[:2]
    f = (w / 2) / np.tan(np.radians(25.0))
    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]])
    H = K @ expected[0].double().numpy() @ np.linalg.inv(K)
    warped = cv2.warpPerspective(f2, H, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    c = (slice(h // 4, 3 * h // 4), slice(w // 4, 3 * w // 4))
    assert np.abs(warped[c] - f1[c]).mean() < 0.25 * np.abs(f2[c] - f1[c]).mean()

    mav = build_datamodule("mav", root=str(out / "euroc"), image_size=16, cache_dir=str(tmp_path / "c"))
    mav.setup()
    assert mav.unmatched_frames == {"indoor_01": 3, "outdoor_01": 3, "transition_01": 3}
    assert all(torch.isfinite(b["target"]).all() for b in mav.test_dataloader())


def test_flat_bands_make_the_top_and_bottom_of_the_scene_textureless(demo):
    scene = np.random.default_rng(0).integers(0, 256, (100, 60, 3), dtype=np.uint8)
    out = demo.flatten_bands(scene, 0.6)
    assert out.shape == scene.shape and out.dtype == np.uint8
    assert (out[:30] == out[:30, :1]).all() and (out[70:] == out[70:, :1]).all()  # rows constant: no texture
    assert np.array_equal(out[30:70], scene[30:70])
    assert np.array_equal(demo.flatten_bands(scene, 0.0), scene)
    bad = subprocess.run([sys.executable, "scripts/make_demo_data.py", "--flat-fraction", "1.0"], cwd=REPO,
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode != 0 and "--flat-fraction must be in [0, 1)" in bad.stderr


def test_mosaic_grid_repeats_every_photograph_in_small_tiles(demo):
    images = [np.full((30, 40, 3), 20 * k, dtype=np.uint8) for k in range(12)]  # photograph k: value 20 k
    scene = demo.mosaic(images, np.random.default_rng(0), 8, 6)
    assert scene.shape == (720, 1280, 3)
    tiles = scene.reshape(6, 120, 8, 160, 3).transpose(0, 2, 1, 3, 4).reshape(48, -1)
    assert (tiles == tiles[:, :1]).all()  # each tile is one photograph
    assert sorted(np.bincount(tiles[:, 0] // 20, minlength=12).tolist()) == [4] * 12
    bad = subprocess.run([sys.executable, "scripts/make_demo_data.py", "--grid", "8by6"], cwd=REPO,
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode != 0 and "--grid must be COLSxROWS" in bad.stderr


def test_exposure_gives_every_tile_the_same_grey_mean_and_contrast(demo):
    rng = np.random.default_rng(1)
    texture = np.repeat(rng.standard_normal((30, 40, 1)), 3, axis=2)
    dull = (100 + 10 * texture).clip(0, 255).astype(np.uint8)  # low contrast
    dark = (40 + 25 * texture).clip(0, 255).astype(np.uint8)
    for tile in (dull, dark):
        grey = cv2.cvtColor(demo.expose(tile, 110.0, 55.0), cv2.COLOR_RGB2GRAY).astype(float)
        assert abs(grey.mean() - 110) < 3 and abs(grey.std() - 55) < 3
    flat = np.full((30, 40, 3), 7, dtype=np.uint8)
    assert (demo.expose(flat, 110.0, 55.0) == 110).all()  # no texture to stretch: only the level moves
    scene = demo.mosaic([dull, dark], np.random.default_rng(0), 4, 3, exposure=(110.0, 55.0))
    tiles = scene.reshape(3, 240, 4, 320, 3).transpose(0, 2, 1, 3, 4).reshape(12, -1)
    assert np.abs(tiles.mean(1) - 110).max() < 3
    bad = subprocess.run([sys.executable, "scripts/make_demo_data.py", "--exposure", "110"], cwd=REPO,
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode != 0 and "--exposure must be MEAN,STD" in bad.stderr


def test_kitti_mosaics_leave_out_the_pure_textures(demo):
    everything = demo.load_images(None)
    scenes = demo.load_images(None, leave_out=demo.FINE_TEXTURES)
    assert len(everything) == len(demo.SAMPLE_IMAGES) == 12 and len(scenes) == 8
    kept = [n for n in demo.SAMPLE_IMAGES if n not in demo.FINE_TEXTURES]
    assert all(np.array_equal(a, everything[demo.SAMPLE_IMAGES.index(n)]) for a, n in zip(scenes, kept))
