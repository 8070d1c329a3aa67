"""scripts/make_demo_data.py: the KITTI and EuRoC layouts it writes load, with exact targets."""
import hashlib
import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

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


# --- Scene shift (--test-images): held-out sequences rendered from photographs no other sequence shows.

#: digest() of `make_demo_data.py --frames 3 --mav-frames 5` (scikit-image's photographs, seed 0), taken
#: with the script before --test-images existed: without the option the output must stay this one (the
#: documented demo numbers were measured on it). Pixels, not PNG bytes, so that another zlib does not
#: matter; another OpenCV whose resize or warp rounds differently would, and would change the demo data.
PINNED_DIGEST = "598351076460faec0a55daf8c17c226eeed37caa700c181a7f0fda83099c589c"


def digest(root):
    """sha256 over every file under ``root``: its relative path and its content (decoded pixels for PNGs)."""
    h = hashlib.sha256()
    for p in sorted(q for q in root.rglob("*") if q.is_file()):
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED) if p.suffix == ".png" else None
        h.update(p.relative_to(root).as_posix().encode() + b"\0")
        h.update(repr(img.shape).encode() + img.tobytes() if img is not None else p.read_bytes())
    return h.hexdigest()


def make(demo, monkeypatch, *args):
    """Run the script's main() in this process (faster than a subprocess)."""
    monkeypatch.setattr(sys, "argv", ["make_demo_data.py", *map(str, args)])
    demo.main()


def tinted_photos(folder, channel, low, n, seed):
    """``n`` smooth textures in one colour channel only (0 = blue, 2 = red, as cv2 writes them), values in
    [low, 255]: their hue survives the exposure normalisation, so a frame tells which set it shows."""
    folder.mkdir()
    rng = np.random.default_rng(seed)
    for k in range(n):
        img = np.zeros((120, 160, 3), np.uint8)
        img[..., channel] = cv2.GaussianBlur(rng.integers(low, 256, (120, 160), dtype=np.uint8), (0, 0), 3)
        cv2.imwrite(str(folder / f"{'rb'[channel == 0]}{k}.png"), img)
    return sorted(folder.iterdir())


def test_without_test_images_the_output_is_the_pinned_one(demo, tmp_path, monkeypatch):
    make(demo, monkeypatch, "--out", tmp_path / "d", "--frames", 3, "--mav-frames", 5)
    assert not list(tmp_path.rglob("scenes.json"))
    assert digest(tmp_path / "d") == PINNED_DIGEST


def test_held_out_sequences_show_only_the_held_out_photographs(demo, tmp_path, monkeypatch):
    train_files = tinted_photos(tmp_path / "train", 2, 120, 3, seed=0)  # red: grey >= 36 in the EuRoC frames
    test_files = tinted_photos(tmp_path / "test", 0, 60, 2, seed=1)  # blue: grey <= 29
    common = ["--images", tmp_path / "train", "--frames", 4, "--mav-frames", 12]
    make(demo, monkeypatch, "--out", tmp_path / "plain", *common)
    shifted = tmp_path / "shifted"
    make(demo, monkeypatch, "--out", shifted, *common, "--test-images", tmp_path / "test", "--mav-test-seqs", "transition_01")

    for seq in demo.KITTI_SEQUENCES:  # every pixel of every frame from its own set (image_2 is BGR)
        frames = np.stack([cv2.imread(str(p)) for p in sorted((shifted / "kitti/sequences" / seq / "image_2").iterdir())])
        colour, others = (0, [1, 2]) if seq == "00" else (2, [0, 1])
        assert (frames[..., others] == 0).all() and (frames[..., colour] > 0).all(), seq
    for seq in demo.EUROC_SEQUENCES:
        frames = np.stack([cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
                           for p in sorted((shifted / "euroc" / seq / "mav0/cam0/data").iterdir())])
        assert (frames <= 30).all() if seq == "transition_01" else (frames >= 35).all(), seq

    # Only the held-out sequences' frames differ from the run without the option (their poses do not).
    plain = {p.relative_to(tmp_path / "plain"): p.read_bytes() for p in (tmp_path / "plain").rglob("*") if p.is_file()}
    now = {p.relative_to(shifted): p.read_bytes() for p in shifted.rglob("*") if p.is_file()}
    assert set(now) - set(plain) == {Path("kitti/scenes.json"), Path("euroc/scenes.json")}
    changed = {p.parts[:3] for p in plain if plain[p] != now[p]}
    assert changed == {("kitti", "sequences", "00"), ("euroc", "transition_01", "mav0")}
    assert all(plain[p] == now[p] for p in plain if p.name in ("times.txt", "00.txt") or "groundtruth" in str(p))

    sha = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in train_files + test_files}
    for layout, held_out, n_tiles in (("kitti", "00", 48), ("euroc", "transition_01", 12)):
        m = json.loads((shifted / layout / "scenes.json").read_text())
        assert m["held_out"] == [held_out] and m["test_images"] == str(tmp_path / "test") and m["seed"] == 0
        assert list(m["sequences"]) == list(demo.KITTI_SEQUENCES if layout == "kitti" else demo.EUROC_SEQUENCES)
        for seq, entry in m["sequences"].items():
            files = test_files if seq == held_out else train_files
            assert entry["held_out"] == (seq == held_out)
            assert [(d["file"], d["sha256"]) for d in entry["photographs"]] == [(p.name, sha[p.name]) for p in files]
            assert sum(d["tiles"] for d in entry["photographs"]) == n_tiles

    kitti = build_datamodule("kitti", root=str(shifted / "kitti"), image_size=16, cache_dir=str(tmp_path / "c"))
    kitti.setup()
    assert kitti.test_seq == "00" and len(kitti._train) == 7 * 3 * 2
    mav = build_datamodule("mav", root=str(shifted / "euroc"), image_size=16, cache_dir=str(tmp_path / "c"))
    mav.setup()
    assert mav.unmatched_frames == {"indoor_01": 3, "outdoor_01": 3, "transition_01": 3}

    # Written again without the option: as the plain run, the stale manifests removed.
    make(demo, monkeypatch, "--out", shifted, *common)
    assert digest(shifted) == digest(tmp_path / "plain")


def test_a_photograph_in_both_sets_fails_naming_it(demo, tmp_path, monkeypatch):
    train_files = tinted_photos(tmp_path / "train", 2, 120, 2, seed=0)
    tinted_photos(tmp_path / "test", 0, 60, 2, seed=1)
    out = tmp_path / "out"
    args = ["--out", out, "--images", tmp_path / "train", "--test-images", tmp_path / "test", "--frames", 2]
    shutil.copy(train_files[1], tmp_path / "test" / "copy.png")
    with pytest.raises(SystemExit, match=r"copy\.png is also a training photograph \(.*r1\.png, the same file content\)"):
        make(demo, monkeypatch, *args)
    # The same pixels in other PNG bytes: caught too.
    (tmp_path / "test" / "copy.png").unlink()
    img = cv2.imread(str(train_files[0]))
    cv2.imwrite(str(tmp_path / "test" / "resaved.png"), img, [cv2.IMWRITE_PNG_COMPRESSION, 0])
    assert (tmp_path / "test" / "resaved.png").read_bytes() != train_files[0].read_bytes()
    with pytest.raises(SystemExit, match=r"resaved\.png is also a training photograph \(.*r0\.png, the same pixels\)"):
        make(demo, monkeypatch, *args)
    assert not out.exists()  # checked before anything is written
    # scikit-image's photographs: the pure textures count too (the EuRoC flights show them).
    skimage_data = demo.image_files(None)[0].parent
    (tmp_path / "test" / "resaved.png").unlink()
    shutil.copy(skimage_data / "grass.png", tmp_path / "test" / "grass.png")
    with pytest.raises(SystemExit, match=r"grass\.png is also a training photograph"):
        make(demo, monkeypatch, "--out", out, "--test-images", tmp_path / "test", "--frames", 2)


@pytest.mark.parametrize("args, message", [
    (["--test-seqs", "02"], "--test-seqs and --mav-test-seqs need --test-images DIR"),
    (["--test-images", "T", "--test-seqs", "00,03"], "--test-seqs: '03' is not one of the demo sequences"),
    (["--test-images", "T", "--test-seqs", "0,2,5,6,7,8,9,10"], "--test-seqs holds out every sequence"),
    (["--test-images", "T", "--mav-test-seqs", "transition"], "--mav-test-seqs: 'transition' is not one of"),
    (["--test-images", "T", "--test-seqs", ""], "--test-images holds out nothing"),
])
def test_scene_shift_options_are_checked(demo, monkeypatch, capsys, args, message):
    with pytest.raises(SystemExit):
        make(demo, monkeypatch, "--out", "never_written", *args)
    assert message in capsys.readouterr().err
