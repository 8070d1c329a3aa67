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


# --- Panoramas (--panorama, --test-panorama), trajectories (--trajectory) and camera effects.

def skimage_photo(demo, name):
    """The path of one of scikit-image's bundled photographs."""
    return demo.image_files(None)[0].parent / name


def angle_deg(A, B):
    return float(np.degrees(np.arccos(np.clip((np.trace(A.T @ B) - 1) / 2, -1, 1))))


def rotation_from_views(f1, f2, K):
    """The rotation R with x_2 ~ K R K^-1 x_1 between two grey views of a rotating camera: SIFT matches,
    a RANSAC homography H (1 px), K^-1 H K projected onto SO(3)."""
    sift = cv2.SIFT_create()
    (k1, d1), (k2, d2) = sift.detectAndCompute(f1, None), sift.detectAndCompute(f2, None)
    matches = [m for m, n in cv2.BFMatcher().knnMatch(d1, d2, k=2) if m.distance < 0.75 * n.distance]
    assert len(matches) > 30
    H, _ = cv2.findHomography(np.float32([k1[m.queryIdx].pt for m in matches]),
                              np.float32([k2[m.trainIdx].pt for m in matches]), cv2.RANSAC, 1.0)
    U, _, Vt = np.linalg.svd(np.linalg.inv(K) @ H @ K)
    return U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt


def assert_rotation_seen(demo, f1, f2, K, R_21):
    """The rotation recovered from the views is R_21 within 0.3 degrees, and none of the wrong conventions
    (R_21^T, or one axis of its rotation vector negated where it turns more than 0.5 degrees) is."""
    R = rotation_from_views(f1, f2, K)
    v = demo.rotation_vectors_deg(R_21[None])[0]
    wrong = [R_21.T] + [cv2.Rodrigues(np.radians(v * np.where(np.arange(3) == i, -1, 1)))[0]
                        for i in range(3) if abs(v[i]) > 0.5]
    assert len(wrong) >= 2 and angle_deg(R_21, np.eye(3)) > 1.5
    assert angle_deg(R, R_21) < 0.3 and min(angle_deg(R, W) for W in wrong) > 0.6, (v, angle_deg(R, R_21))


def test_panorama_views_show_the_written_rotations(demo, tmp_path, monkeypatch):
    from rotlearn.data.mav import MavSequence

    out = tmp_path / "d"
    make(demo, monkeypatch, "--out", out, "--panorama", "mosaic", "--trajectory", "drone", "--frames", 7,
         "--mav-frames", 10)
    # KITTI: poses are camera-to-world, the target R_21 = R_w2^T R_w1 (rotlearn.data.kitti).
    poses = np.loadtxt(out / "kitti" / "poses" / "02.txt").reshape(-1, 3, 4)[:, :, :3]
    K = demo.intrinsics(320, 120, 50.0)
    for k in (0, 2, 4):
        f1, f2 = (cv2.imread(str(out / f"kitti/sequences/02/image_0/{i:06d}.png"), cv2.IMREAD_GRAYSCALE)
                  for i in (k, k + 2))
        assert_rotation_seen(demo, f1, f2, K, poses[k + 2].T @ poses[k])
    # EuRoC: the camera's orientation as the loader reads it, R_wc = R_wb R_bs (ground truth and T_BS).
    seq = MavSequence(out / "euroc" / "indoor_01", "indoor_01", "state_groundtruth_estimate0/data.csv",
                      tolerance_ns=30_000_000, use_extrinsic=True)
    K = demo.intrinsics(188, 120, 60.0)
    for k in (3, 5, 7):
        f1, f2 = (cv2.imread(str(seq.frames[i]), cv2.IMREAD_GRAYSCALE) for i in (k, k + 2))
        assert_rotation_seen(demo, f1, f2, K, seq.R_wc[k + 2].T @ seq.R_wc[k])


def smooth_photo(path, seed, size=(160, 120)):
    """A smooth random colour texture written to ``path`` (a photograph none of the others is)."""
    rng = np.random.default_rng(seed)
    cv2.imwrite(str(path), cv2.GaussianBlur(rng.integers(0, 256, (size[1], size[0], 3), dtype=np.uint8), (0, 0), 2))
    return path


def contents(root):
    """{path relative to ``root``: bytes} of every file under ``root``."""
    return {p.relative_to(root): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def test_training_sequences_do_not_depend_on_the_test_panorama(demo, tmp_path, monkeypatch):
    motorcycle, other = skimage_photo(demo, "motorcycle_left.png"), smooth_photo(tmp_path / "other.png", 0)
    common = ["--panorama", f"mosaic,{skimage_photo(demo, 'chelsea.png')}", "--trajectory", "car",
              "--mav-trajectory", "drone", "--exposure-drift", 0.3, "--motion-blur", 0.5, "--mav-test-seqs",
              "transition_01", "--frames", 4, "--mav-frames", 6]
    roots = {}
    for name, test in (("a", motorcycle), ("again", motorcycle), ("b", other)):
        make(demo, monkeypatch, "--out", tmp_path / name, *common, "--test-panorama", test)
        roots[name] = contents(tmp_path / name)
    assert roots["a"] == roots["again"]  # deterministic for a seed, with every new option

    a, b = roots["a"], roots["b"]
    assert set(a) == set(b)
    changed = {p.parts[:3] for p in a if a[p] != b[p] and p.name != "scenes.json"}
    assert changed == {("kitti", "sequences", "00"), ("euroc", "transition_01", "mav0")}
    assert all(a[p] != b[p] for p in a if p.suffix == ".png" and p.parts[:3] in changed)  # every held-out frame
    assert all(a[p] == b[p] for p in a if p.name in ("times.txt", "00.txt") or "groundtruth" in str(p))

    sha = {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in (motorcycle, other)}
    for layout, held_out in (("kitti", "00"), ("euroc", "transition_01")):
        for root, test in (("a", motorcycle), ("b", other)):
            m = json.loads((tmp_path / root / layout / "scenes.json").read_text())
            assert m["held_out"] == [held_out] and m["test_panorama"] == str(test) and m["seed"] == 0
            assert m["sequences"][held_out]["panorama"] == {"file": test.name, "sha256": sha[test]}
            sources = [e["panorama"] if e["panorama"] == "mosaic" else e["panorama"]["file"]
                       for seq, e in m["sequences"].items() if seq != held_out]
            assert set(sources) == {"mosaic", "chelsea.png"}  # sequence s views the s-th entry, cycling
    mosaic = next(e for e in m["sequences"].values() if e["panorama"] == "mosaic")
    assert sum(d["tiles"] for d in mosaic["photographs"]) == 12  # EuRoC's 4 x 3 mosaic

    # Without --test-panorama the held-out sequences view their place in the cycle; the others are as above.
    make(demo, monkeypatch, "--out", tmp_path / "none", *common[:-6], "--frames", 4, "--mav-frames", 6)
    none = contents(tmp_path / "none")
    assert {p.parts[:3] for p in a if a[p] != none[p] and p.name != "scenes.json"} == changed


def changed_sequences(a, b):
    """The (layout, ..., sequence) folders whose files differ between the contents ``a`` and ``b`` (scenes.json
    aside), after checking that every frame there differs and that the poses and timestamps do not."""
    assert set(a) == set(b)
    changed = {p.parts[:3] for p in a if a[p] != b[p] and p.name != "scenes.json"}
    assert all(a[p] != b[p] for p in a if p.suffix == ".png" and p.parts[:3] in changed)
    assert all(a[p] == b[p] for p in a if p.suffix == ".txt" or "groundtruth" in str(p))
    return changed


def test_the_validation_panorama_changes_only_the_validation_sequences(demo, tmp_path, monkeypatch):
    cell, motorcycle = skimage_photo(demo, "cell.png"), skimage_photo(demo, "motorcycle_left.png")
    other = smooth_photo(tmp_path / "other.png", 0)
    common = ["--panorama", "mosaic", "--trajectory", "car", "--mav-trajectory", "drone", "--exposure-drift", 0.3,
              "--mav-test-seqs", "transition_01", "--frames", 3, "--mav-frames", 5]
    val = ["--val-panorama", cell, "--mav-val-seqs", "indoor_01"]
    roots = {}
    for name, args in (("train", ["--test-panorama", motorcycle]), ("a", [*val, "--test-panorama", motorcycle]),
                       ("b", [*val, "--test-panorama", other])):
        make(demo, monkeypatch, "--out", tmp_path / name, *common, *args)
        roots[name] = contents(tmp_path / name)
    # --val-panorama leaves the training and test sequences as they are; the test panorama leaves the
    # training and validation sequences as they are.
    val_dirs = {("kitti", "sequences", "10"), ("euroc", "indoor_01", "mav0")}
    test_dirs = {("kitti", "sequences", "00"), ("euroc", "transition_01", "mav0")}
    assert changed_sequences(roots["train"], roots["a"]) == val_dirs
    assert changed_sequences(roots["a"], roots["b"]) == test_dirs

    sha = hashlib.sha256(cell.read_bytes()).hexdigest()
    for layout, test, validation in (("kitti", "00", "10"), ("euroc", "transition_01", "indoor_01")):
        m = json.loads((tmp_path / "a" / layout / "scenes.json").read_text())
        assert m["val_panorama"] == str(cell) and m["val_seqs"] == [validation] and m["held_out"] == [test]
        assert m["sequences"][validation]["panorama"] == {"file": "cell.png", "sha256": sha}
        roles = {seq: e["role"] for seq, e in m["sequences"].items()}
        assert roles == {seq: "test" if seq == test else "val" if seq == validation else "train" for seq in roles}
        assert [seq for seq, e in m["sequences"].items() if e["held_out"]] == [test]  # held_out: the test ones
        plain = json.loads((tmp_path / "train" / layout / "scenes.json").read_text())
        assert plain["val_panorama"] is None and plain["val_seqs"] == []
        assert {e["role"] for seq, e in plain["sequences"].items() if seq != test} == {"train"}


def test_car_turns_gently_and_mostly_in_yaw_the_drone_on_all_axes(demo):
    def stats(R):
        v = np.abs(demo.rotation_vectors_deg(R[1:].transpose(0, 2, 1) @ R[:-1]))
        pitch, roll = np.degrees(np.arcsin(R[:, 1, 2])), np.degrees(np.arctan2(R[:, 1, 0], R[:, 1, 1]))
        heading = np.degrees(np.unwrap(np.arctan2(R[:, 0, 2], R[:, 2, 2])))
        return np.linalg.norm(v, axis=1).mean(), v.mean(0), np.abs(pitch).max(), np.abs(roll).max(), heading

    car = [stats(demo.orientations("car", 2000, np.random.default_rng(s), 0.0, free_yaw=True)) for s in range(4)]
    mean = np.mean([c[0] for c in car])
    x, y, z = np.mean([c[1] for c in car], 0)
    assert 0.4 < mean < 1.0 and y > 10 * (x + z)
    assert max(c[2] for c in car) < 1.5 and max(c[3] for c in car) < 1.0
    assert max(np.ptp(c[4]) for c in car) > 360  # with a panorama the car turns all the way round
    drone = [stats(demo.orientations("drone", 1000, np.random.default_rng(s), 0.0, free_yaw=True)) for s in range(4)]
    assert 1.0 < np.mean([d[0] for d in drone]) < 3.0 and np.mean([d[1] for d in drone], 0).min() > 0.4
    assert 8 < max(d[2] for d in drone) < 15 and 8 < max(d[3] for d in drone) < 15
    # On the planar mosaic the yaw stays within the bound the homography needs.
    for walk in ("car", "drone"):
        bounded = stats(demo.orientations(walk, 2000, np.random.default_rng(0), 0.0, free_yaw=False))
        assert np.abs(bounded[4]).max() < demo.PLANAR_YAW_BOUND + 0.5


def test_a_wrapped_photograph_has_textureless_sky_and_ground(demo):
    photo = cv2.cvtColor(cv2.imread(str(skimage_photo(demo, "coffee.png"))), cv2.COLOR_BGR2RGB)
    pano = demo.equirectangular(photo, 1024)
    assert pano.shape == (512, 1024, 3) and pano.dtype == np.uint8
    k = int(round(512 * (180 - demo.PHOTO_VFOV_DEG) / 360))  # rows of sky, and of ground
    lap = [cv2.Laplacian(cv2.cvtColor(pano[rows], cv2.COLOR_RGB2GRAY), cv2.CV_64F)[2:-2].var()
           for rows in (slice(0, k - 1), slice(512 - k + 1, 512), slice(k, 512 - k))]
    assert lap[0] < 1 and lap[1] < 1 and lap[2] > 50  # sky and ground (but the gradients' uint8 steps), photographs
    band = pano[k:512 - k].astype(int)
    assert np.abs(band[:, 0] - band[:, -1]).mean() < 0.1 * np.abs(band[:, 0] - band[:, 300]).mean()  # no seam at 180
    two_to_one = np.random.default_rng(0).integers(0, 256, (50, 100, 3), dtype=np.uint8)
    assert np.array_equal(demo.equirectangular(two_to_one, 200), cv2.resize(two_to_one, (200, 100)))  # a panorama


def test_motion_blur_follows_the_flow_and_exposure_drifts_smoothly(demo):
    K = demo.intrinsics(320, 120, 50.0)
    yaw = demo.euler_orientations(np.array([0.0, 1.0]), np.zeros(2), np.zeros(2))
    flow = demo.centre_flow(yaw[0], yaw[1], K)  # turning right: the scene moves left
    assert abs(flow[0] + K[0, 0] * np.tan(np.radians(1.0))) < 1e-9 and abs(flow[1]) < 1e-9
    kernel = demo.line_kernel(np.array([1.0, 0.0]), 7.0)
    m = kernel.shape[0] // 2
    assert abs(kernel.sum() - 1) < 1e-6 and (kernel[m] > 0).sum() == 9  # 7 pixels, and a half at each end
    assert kernel[np.arange(len(kernel)) != m].max() == 0  # on the centre row only
    dot = np.zeros((120, 320), np.uint8)
    dot[60, 160] = 255
    blurred = demo.camera_effects([dot, dot], yaw, K, 2.0, 0.0, None)
    assert np.array_equal(blurred[0], dot)  # the first frame has no previous one
    length = 2.0 * abs(flow[0])  # 12 pixels
    assert blurred[1].any(1).sum() == 1 and length <= blurred[1].any(0).sum() <= length + 3  # a horizontal streak
    frames = [np.full((4, 4), 100, np.uint8)] * 400
    assert demo.camera_effects(frames, np.stack([np.eye(3)] * 400), K, 0.0, 0.0, None) is frames  # off: untouched
    gains = demo.exposure_gains(400, np.random.default_rng(0), 0.3)
    assert abs(np.log(gains).std() - 0.3) < 1e-9 and np.abs(np.diff(np.log(gains))).max() < 0.05


@pytest.mark.parametrize("args, message", [
    (["--panorama", "{tmp}/missing.png"], "--panorama: {tmp}/missing.png is not a file"),
    (["--panorama", "mosaic,{tmp}/text.png"], "--panorama: {tmp}/text.png cannot be decoded as an image"),
    (["--panorama", "mosaic", "--test-panorama", "{tmp}/text.png"],
     "--test-panorama: {tmp}/text.png cannot be decoded"),
    (["--panorama", "{tmp}/p.png", "--test-panorama", "{tmp}/copy.png"],
     "--test-panorama: {tmp}/copy.png is also shown by the other sequences ({tmp}/p.png, the same file content)"),
    (["--panorama", "mosaic", "--test-panorama", "{coffee}"], "the same file content"),  # a photograph of the mosaic
    (["--test-panorama", "{tmp}/p.png"], "--test-panorama needs --panorama"),
    (["--panorama", "mosaic", "--test-images", "{tmp}"], "--test-images holds out photographs of the planar mosaic"),
    (["--panorama", "mosaic", "--flat-fraction", "0.5"], "--flat-fraction is for the planar mosaic"),
    (["--panorama", ","], "--panorama names no file"),
    (["--panorama", "mosaic", "--panorama-vfov", "200"], "--panorama-vfov must be in [5, 175] degrees, got 200.0"),
    (["--motion-blur", "-1"], "--motion-blur must be a number >= 0, got -1.0"),
    (["--exposure-drift", "nan"], "--exposure-drift must be a number >= 0, got nan"),
    (["--trajectory", "boat"], "argument --trajectory: invalid choice: 'boat'"),
    (["--trajectory", "car", "--yaw-step", "3"],
     "--yaw-step is the random walk's step, and the KITTI trajectory is 'car'"),
    (["--panorama", "mosaic", "--test-panorama", "{tmp}/p.png", "--test-seqs", ""],
     "--test-panorama holds out nothing"),
    (["--val-panorama", "{tmp}/p.png"], "--val-panorama needs --panorama"),
    (["--panorama", "mosaic", "--val-seqs", "10"], "--val-seqs and --mav-val-seqs need --val-panorama FILE"),
    (["--panorama", "mosaic", "--mav-val-seqs", "indoor_01"], "--val-seqs and --mav-val-seqs need --val-panorama"),
    (["--panorama", "mosaic", "--val-panorama", "{tmp}/missing.png"],
     "--val-panorama: {tmp}/missing.png is not a file"),
    (["--panorama", "mosaic", "--val-panorama", "{tmp}/text.png"], "--val-panorama: {tmp}/text.png cannot be decoded"),
    (["--panorama", "mosaic", "--val-panorama", "{tmp}/p.png", "--val-seqs", "3"],
     "--val-seqs: '03' is not one of the demo sequences"),
    (["--panorama", "mosaic", "--val-panorama", "{tmp}/p.png", "--mav-val-seqs", "indoor"],
     "--mav-val-seqs: 'indoor' is not one of the demo sequences"),
    (["--panorama", "mosaic", "--val-panorama", "{tmp}/p.png", "--val-seqs", "0,2,5,6,7,8,9,10"],
     "--val-seqs holds out every sequence"),
    (["--panorama", "mosaic", "--val-panorama", "{tmp}/p.png", "--val-seqs", ""], "--val-panorama holds out nothing"),
    (["--panorama", "mosaic", "--val-panorama", "{tmp}/p.png", "--test-panorama", "{tmp}/q.png", "--val-seqs", "0,10"],
     "--val-seqs and --test-seqs share 00: a sequence validates or tests, not both"),
    (["--panorama", "mosaic", "--val-panorama", "{tmp}/p.png", "--test-panorama", "{tmp}/q.png", "--mav-test-seqs",
      "indoor_01", "--mav-val-seqs", "indoor_01"], "--mav-val-seqs and --mav-test-seqs share indoor_01"),
    (["--panorama", "mosaic", "--val-panorama", "{tmp}/p.png", "--test-panorama", "{tmp}/q.png", "--test-seqs",
      "0,2,5,6", "--val-seqs", "7,8,9,10"], "--val-seqs and --test-seqs hold out every sequence together"),
    (["--panorama", "mosaic", "--val-panorama", "{tmp}/p.png", "--test-panorama", "{tmp}/q.png", "--mav-test-seqs",
      "indoor_01,outdoor_01", "--mav-val-seqs", "transition_01"],
     "--mav-val-seqs and --mav-test-seqs hold out every sequence together"),
    (["--panorama", "{tmp}/p.png", "--val-panorama", "{tmp}/copy.png"],
     "--val-panorama: {tmp}/copy.png is also shown by the other sequences ({tmp}/p.png, the same file content)"),
    (["--panorama", "mosaic", "--val-panorama", "{coffee}"], "--val-panorama: {coffee} is also shown"),
    (["--panorama", "mosaic", "--test-panorama", "{tmp}/q.png", "--val-panorama", "{tmp}/resaved.png"],
     "--val-panorama: {tmp}/resaved.png is also shown by the other sequences ({tmp}/q.png, the same pixels)"),
])
def test_panorama_options_are_checked(demo, tmp_path, monkeypatch, capsys, args, message):
    (tmp_path / "text.png").write_text("not an image")
    smooth_photo(tmp_path / "p.png", 0)
    shutil.copy(tmp_path / "p.png", tmp_path / "copy.png")
    cv2.imwrite(str(tmp_path / "resaved.png"), cv2.imread(str(smooth_photo(tmp_path / "q.png", 1))),
                [cv2.IMWRITE_PNG_COMPRESSION, 0])  # q's pixels in other bytes
    fill = {"tmp": tmp_path, "coffee": skimage_photo(demo, "coffee.png")}
    with pytest.raises(SystemExit):
        make(demo, monkeypatch, "--out", tmp_path / "never_written", *(a.format(**fill) for a in args))
    assert message.format(**fill) in capsys.readouterr().err
    assert not (tmp_path / "never_written").exists()
