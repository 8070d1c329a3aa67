"""Write small demo datasets in the KITTI odometry and EuRoC (MAV) layouts from real photographs.

Each sequence is a pinhole camera that only rotates, looking at a mosaic of photographs (the sample
photographs bundled in the scikit-image wheel, or the images in ``--images DIR``), tiled in a random
order per sequence so that every sequence sees every photograph in other arrangements (training and
test sequences share the textures, as KITTI's sequences share a city; ``--test-images`` below
breaks that on purpose): the mosaic is the view of a reference camera ``K_src`` with the world's orientation, and frame ``k`` with
orientation ``R_wk`` (camera-to-world) is the homography ``x_src ~ K_src R_wk K^-1 x_k`` of that view
(cv2.warpPerspective). The relative rotations are therefore exact. Orientations are a bounded random
walk, mostly yaw, with small pitch and roll.

KITTI: yaw steps of ``--yaw-step`` degrees std (default 2, near KITTI's), and a mosaic of
``--grid`` 8 x 6 small tiles, so that every view holds about ten photographs and every sequence has
the same image statistics (with 4 x 3 tiles a sequence sees about four photographs, and the
sequences differ in contrast by 2x; the scale of A's dispersion follows the contrast, so a
threshold fitted on the training sequences would not carry over to the test sequence). Every KITTI
tile also gets the same grey mean and contrast (``--exposure``, as a camera's auto exposure), which
halves the spread of contrast between the sequences, and the KITTI mosaics leave out scikit-image's
four pure textures (``FINE_TEXTURES``). EuRoC: steps of ``--mav-yaw-step`` (default 8) over a 4 x 3
mosaic of all twelve photographs as they are (the flights are meant to differ).

Scene shift (``--test-images DIR``): the KITTI sequences of ``--test-seqs`` (default 00, rotlearn's
default ``data.test_seq``) and the EuRoC flights of ``--mav-test-seqs`` (default none) are rendered
from the photographs in DIR only, every other sequence from the normal ones (``--images`` or
scikit-image's) only, so the test content is new to the training sequences; a photograph in both
sets (the same file bytes or the same decoded pixels) is an error. A held-out mosaic draws its tile
order from a stream of its own while the layout's stream still makes the draws of the mosaic it
replaces, so every other sequence, and the held-out sequences' orientations, are byte for byte those
of the run without the option (same seed). Each layout with held-out sequences gets a ``scenes.json``
naming the photographs (file name, sha256, tiles) of every sequence's mosaic.

Usage::

    python scripts/make_demo_data.py --out demo_data          # demo_data/kitti and demo_data/euroc
    python train.py data=kitti data.root=demo_data/kitti data.image_size=64
    python train.py data=mav data.root=demo_data/euroc data.image_size=64
    python scripts/make_demo_data.py --out demo_scenes --test-images DIR   # test sequence 00 shows DIR only

KITTI: sequences 00, 02, 05, 06, 07, 08, 09, 10 (the paper's), ``image_2`` colour and ``image_0``
grey, ``times.txt`` and ``poses/NN.txt`` (3x4 camera-to-world, translation 0).
EuRoC: sequences ``outdoor_01``, ``indoor_01``, ``transition_01`` (``conf/experiment/mav_fig8.yaml``
uses these names), grey ``cam0`` frames at 20 Hz, ``sensor.yaml`` with a non-identity ``T_BS``, and a
ground-truth csv (body pose, quaternions w-first) whose timestamps jitter by up to 3 ms around the
camera's, with extra rows half-way between frames and none for the first frames (so the loader's
nearest-timestamp matching and its count of unmatched frames are exercised).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

# Photographs that ship inside the scikit-image wheel (skimage/data/), read from disk: nothing is downloaded.
SAMPLE_IMAGES = ("astronaut.png", "coffee.png", "chelsea.png", "rocket.jpg", "ihc.png", "hubble_deep_field.jpg",
                 "camera.png", "grass.png", "gravel.png", "brick.png", "moon.png", "coins.png")
# Left out of the KITTI mosaics: at 64 px these pure textures are noise-like, and the network is least
# certain where they are in view, so a sequence's dispersion depended on where they lay in its mosaic.
FINE_TEXTURES = ("hubble_deep_field.jpg", "grass.png", "gravel.png", "brick.png")
KITTI_EXPOSURE = (110.0, 55.0)  # grey mean and std of every KITTI mosaic tile (--exposure)
KITTI_SEQUENCES = ("00", "02", "05", "06", "07", "08", "09", "10")
EUROC_SEQUENCES = ("outdoor_01", "indoor_01", "transition_01")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
# A cam0 extrinsic like EuRoC's: camera axes about 90 degrees from the body's about z, small offsets.
T_BS = np.array([[0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975],
                 [0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768],
                 [-0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949],
                 [0.0, 0.0, 0.0, 1.0]])


def image_files(folder: str | None, leave_out: tuple[str, ...] = ()) -> list[Path]:
    """The source images' files: every image in ``folder`` (sorted by name), or scikit-image's sample
    photographs but those named in ``leave_out``."""
    if folder:
        if not Path(folder).is_dir():
            raise SystemExit(f"{folder} is not a folder")
        files = [p for p in sorted(Path(folder).iterdir()) if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()]
        if not files:
            raise SystemExit(f"no images (.png, .jpg, .bmp, .tif) in {folder}")
        return files
    try:
        import skimage
    except ImportError:
        raise SystemExit("the default photographs come with scikit-image: pip install -e '.[demo]' "
                         "(or pass --images DIR)") from None
    return [Path(skimage.__file__).parent / "data" / n for n in SAMPLE_IMAGES if n not in leave_out]


def load_images(folder: str | None, leave_out: tuple[str, ...] = ()) -> list[np.ndarray]:
    """RGB uint8 source images: every image in ``folder``, or scikit-image's sample photographs but
    those named in ``leave_out`` (in the order of :func:`image_files`)."""
    images = []
    for p in image_files(folder, leave_out):
        img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if img is None:
            raise SystemExit(f"image {p} cannot be decoded" if folder else
                             f"scikit-image sample photograph {p} not found or unreadable")
        images.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
    return images


def file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def check_disjoint(test_files: list[Path], test_images: list[np.ndarray], files: list[Path],
                   images: list[np.ndarray]) -> None:
    """Fail (SystemExit) on the first held-out photograph that is also one of the others: the same file
    bytes, or the same decoded pixels (a lossless copy saved anew). Resized or re-compressed copies are
    not detected."""
    def pixels(img: np.ndarray) -> str:
        return hashlib.sha256(repr(img.shape).encode() + img.tobytes()).hexdigest()

    by_bytes = {file_sha256(p): p for p in files}
    by_pixels = {pixels(img): p for p, img in zip(files, images)}
    for p, img in zip(test_files, test_images):
        same, what = by_bytes.get(file_sha256(p)), "file content"
        if same is None:
            same, what = by_pixels.get(pixels(img)), "pixels"
        if same is not None:
            raise SystemExit(f"--test-images: {p} is also a training photograph ({same}, the same {what}); "
                             "a held-out photograph must not appear in the other sequences")


def scenes_manifest(orders: dict[str, list[int]], held_out: tuple[str, ...], files: list[Path],
                    test_files: list[Path], **info) -> dict:
    """``scenes.json``: ``info``, the held-out sequences, and per sequence the photographs of its mosaic
    (file name, sha256 of the file, number of tiles), sorted by file name."""
    digests = {p: file_sha256(p) for p in {*files, *test_files}}
    sequences = {}
    for seq, order in orders.items():
        source = test_files if seq in held_out else files
        tiles = np.bincount(order, minlength=len(source))
        sequences[seq] = {"held_out": seq in held_out, "photographs": sorted(
            ({"file": p.name, "sha256": digests[p], "tiles": int(n)} for p, n in zip(source, tiles) if n),
            key=lambda d: (d["file"], d["sha256"]))}
    return {**info, "held_out": list(held_out), "sequences": sequences}


def expose(tile: np.ndarray, mean: float, std: float) -> np.ndarray:
    """``tile`` (RGB uint8) with its grey mean and std set to ``mean`` and ``std`` (one gain and offset
    for all channels, as a camera's auto exposure), clipped to [0, 255]."""
    grey = cv2.cvtColor(tile, cv2.COLOR_RGB2GRAY).astype(np.float32)
    gain = std / max(float(grey.std()), 1.0)
    return np.clip((tile.astype(np.float32) - grey.mean()) * gain + mean, 0, 255).astype(np.uint8)


def tile_order(n_images: int, rng: np.random.Generator, n_tiles: int) -> list[int]:
    """The image of each of ``n_tiles`` tiles (row by row): the images in a random order, repeated."""
    order = [int(i) for i in rng.permutation(n_images)]
    return (order * (-(-n_tiles // len(order))))[:n_tiles]


def tile_mosaic(images: list[np.ndarray], order: list[int], cols: int = 4, rows: int = 3,
                size: tuple[int, int] = (1280, 720), exposure: tuple[float, float] | None = None) -> np.ndarray:
    """A ``size`` = (width, height) scene of ``rows x cols`` tiles, tile ``k`` the image ``order[k]``.
    ``exposure`` = (mean, std): every tile's grey level statistics (None: the photographs' own)."""
    tile = (size[0] // cols, size[1] // rows)
    tiles = [cv2.resize(images[i], tile, interpolation=cv2.INTER_AREA) for i in order]
    if exposure is not None:
        tiles = [expose(t, *exposure) for t in tiles]
    return np.concatenate([np.concatenate(tiles[r * cols:(r + 1) * cols], 1) for r in range(rows)], 0)


def mosaic(images: list[np.ndarray], rng: np.random.Generator, cols: int = 4, rows: int = 3,
           size: tuple[int, int] = (1280, 720), exposure: tuple[float, float] | None = None) -> np.ndarray:
    """A ``size`` = (width, height) scene of ``rows x cols`` tiles: the images in a random order, repeated.
    ``exposure`` = (mean, std): every tile's grey level statistics (None: the photographs' own)."""
    return tile_mosaic(images, tile_order(len(images), rng, rows * cols), cols, rows, size, exposure)


def scene_order(seq: str, n_images: int, rng: np.random.Generator, n_tiles: int, held_out: tuple[str, ...],
                n_test_images: int, test_rng: np.random.Generator | None) -> list[int]:
    """The tile order of ``seq``'s mosaic: of the normal images from ``rng``, or, for a ``held_out``
    sequence, of the held-out ones from ``test_rng``. ``rng`` makes its draw either way, so that the
    other sequences are those of a run without held-out sequences."""
    order = tile_order(n_images, rng, n_tiles)
    if seq not in held_out:
        return order
    if test_rng is None:
        raise ValueError("held-out sequences need test_rng")
    return tile_order(n_test_images, test_rng, n_tiles)


def flatten_bands(scene: np.ndarray, fraction: float) -> np.ndarray:
    """The top and bottom ``fraction / 2`` of ``scene``'s rows replaced by smooth, textureless vertical
    gradients (a sky and a ground, as in driving images): only the middle band keeps the photographs."""
    h = scene.shape[0]
    k = int(round(h * fraction / 2))
    if k == 0:
        return scene
    out = scene.copy()
    t = np.linspace(0.0, 1.0, k)[:, None, None]
    sky = (1 - t) * np.array([150.0, 190.0, 235.0]) + t * np.array([225.0, 230.0, 235.0])
    ground = (1 - t) * np.array([110.0, 105.0, 100.0]) + t * np.array([70.0, 68.0, 66.0])
    out[:k] = np.broadcast_to(sky, (k, scene.shape[1], 3)).astype(np.uint8)
    out[h - k:] = np.broadcast_to(ground, (k, scene.shape[1], 3)).astype(np.uint8)
    return out


def axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros((*np.shape(angle), 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[..., axis, axis] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


def random_walk_orientations(n: int, rng: np.random.Generator, yaw_step_deg: float = 8.0,
                             yaw_max_deg: float = 30.0) -> np.ndarray:
    """(n, 3, 3) camera-to-world rotations of a camera (x right, y down, z forward) that pans.

    Yaw (about y) walks with steps ~ N(0, yaw_step) reflected at +-yaw_max; pitch and roll walk with
    small steps inside +-4 and +-2 degrees.
    """
    bounds = np.radians([yaw_max_deg, 4.0, 2.0])
    steps = np.radians([yaw_step_deg, 0.6, 0.3])
    angles = np.zeros((n, 3))
    a = rng.uniform(-0.5, 0.5, 3) * bounds
    for k in range(n):
        angles[k] = a
        a = a + rng.normal(0.0, steps)
        for d in range(3):  # reflect at the bounds
            if a[d] > bounds[d]:
                a[d] = 2 * bounds[d] - a[d]
            elif a[d] < -bounds[d]:
                a[d] = -2 * bounds[d] - a[d]
    yaw, pitch, roll = angles.T
    return axis_rotation(1, yaw) @ axis_rotation(0, pitch) @ axis_rotation(2, roll)


def intrinsics(width: int, height: int, hfov_deg: float) -> np.ndarray:
    f = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
    return np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])


def render(src: np.ndarray, R_w: np.ndarray, width: int, height: int, view_hfov_deg: float = 50.0,
           src_hfov_deg: float = 84.0) -> list[np.ndarray]:
    """Views of ``src`` by a rotating pinhole camera. ``R_w``: (n, 3, 3) camera-to-world."""
    hs, ws = src.shape[:2]
    K_src = intrinsics(ws, hs, src_hfov_deg)
    K = intrinsics(width, height, view_hfov_deg)
    K_inv = np.linalg.inv(K)
    frames = []
    for R in R_w:
        H = K_src @ R @ K_inv  # frame pixel -> source pixel
        frames.append(cv2.warpPerspective(src, H, (width, height), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                          borderMode=cv2.BORDER_REFLECT101))
    return frames


def write_kitti(out: Path, images: list[np.ndarray], n_frames: int, rng: np.random.Generator,
                width: int = 320, height: int = 120, yaw_step_deg: float = 2.0, flat_fraction: float = 0.0,
                grid: tuple[int, int] = (8, 6), exposure: tuple[float, float] | None = KITTI_EXPOSURE,
                test_images: Sequence[np.ndarray] = (), held_out: tuple[str, ...] = (),
                test_rng: np.random.Generator | None = None) -> dict[str, list[int]]:
    """KITTI layout. ``grid`` = (cols, rows) of the mosaic: with small tiles every view holds several
    photographs, so that all sequences have alike image statistics, as KITTI's city drives do.
    The sequences in ``held_out`` show ``test_images`` only (tile order from ``test_rng``), the others
    ``images`` only. Returns each sequence's tile order (indices into its images)."""
    (out / "poses").mkdir(parents=True, exist_ok=True)
    orders = {}
    for s, seq in enumerate(KITTI_SEQUENCES):
        R_w = random_walk_orientations(n_frames, rng, yaw_step_deg)
        orders[seq] = scene_order(seq, len(images), rng, grid[0] * grid[1], held_out, len(test_images), test_rng)
        scene = tile_mosaic(test_images if seq in held_out else images, orders[seq], *grid, exposure=exposure)
        frames = render(flatten_bands(scene, flat_fraction), R_w, width, height)
        seq_dir = out / "sequences" / seq
        for cam in ("image_2", "image_0"):
            (seq_dir / cam).mkdir(parents=True, exist_ok=True)
        for k, f in enumerate(frames):
            cv2.imwrite(str(seq_dir / "image_2" / f"{k:06d}.png"), cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
            cv2.imwrite(str(seq_dir / "image_0" / f"{k:06d}.png"), cv2.cvtColor(f, cv2.COLOR_RGB2GRAY))
        (seq_dir / "times.txt").write_text("".join(f"{0.1036 * k:e}\n" for k in range(n_frames)))
        T = np.concatenate([R_w, np.zeros((n_frames, 3, 1))], -1).reshape(n_frames, 12)
        np.savetxt(out / "poses" / f"{seq}.txt", T, fmt="%.9e")
    print(f"KITTI layout: {len(KITTI_SEQUENCES)} sequences x {n_frames} frames ({width}x{height}) in {out}")
    return orders


def rotmat_to_quat_wxyz(R: np.ndarray) -> np.ndarray:
    """(n, 3, 3) -> (n, 4) unit quaternions, w first (EuRoC's order), w >= 0."""
    q = np.empty((len(R), 4))
    for i, M in enumerate(R):
        t = np.trace(M)
        if t > 0:
            s = 2 * math.sqrt(1 + t)
            q[i] = [s / 4, (M[2, 1] - M[1, 2]) / s, (M[0, 2] - M[2, 0]) / s, (M[1, 0] - M[0, 1]) / s]
        else:
            a = int(np.argmax(np.diag(M)))
            b, c = (a + 1) % 3, (a + 2) % 3
            s = 2 * math.sqrt(1 + M[a, a] - M[b, b] - M[c, c])
            v = np.zeros(3)
            v[a] = s / 4
            v[b] = (M[b, a] + M[a, b]) / s
            v[c] = (M[c, a] + M[a, c]) / s
            q[i] = [(M[c, b] - M[b, c]) / s, *v]
    return q * np.where(q[:, :1] < 0, -1.0, 1.0)


def slerp_mid(R1: np.ndarray, R2: np.ndarray) -> np.ndarray:
    """The rotation half-way between R1 and R2."""
    D = R1.T @ R2
    angle = math.acos(max(-1.0, min(1.0, (np.trace(D) - 1) / 2)))
    if angle < 1e-9:
        return R1.copy()
    axis = np.array([D[2, 1] - D[1, 2], D[0, 2] - D[2, 0], D[1, 0] - D[0, 1]]) / (2 * math.sin(angle))
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    h = angle / 2
    return R1 @ (np.eye(3) + math.sin(h) * K + (1 - math.cos(h)) * K @ K)


def write_sensor_yaml(path: Path, width: int, height: int) -> None:
    rows = ",\n         ".join(", ".join(f"{v:.12g}" for v in r) for r in T_BS)
    path.write_text(f"""%YAML:1.0
# General sensor definitions.
sensor_type: camera
comment: rotlearn demo cam0 (rendered)

# Sensor extrinsics wrt. the body-frame.
T_BS:
  cols: 4
  rows: 4
  data: [{rows}]

# Camera specific definitions.
rate_hz: 20
resolution: [{width}, {height}]
camera_model: pinhole
distortion_model: radial-tangential
distortion_coefficients: [0.0, 0.0, 0.0, 0.0]
""")


def write_euroc(out: Path, images: list[np.ndarray], n_frames: int, rng: np.random.Generator,
                width: int = 188, height: int = 120, n_unmatched: int = 3, yaw_step_deg: float = 8.0,
                test_images: Sequence[np.ndarray] = (), held_out: tuple[str, ...] = (),
                test_rng: np.random.Generator | None = None) -> dict[str, list[int]]:
    """EuRoC layout; ``test_images``, ``held_out``, ``test_rng`` and the return value as in :func:`write_kitti`."""
    R_bs = T_BS[:3, :3]
    t0 = 1403636579763555584
    orders = {}
    for s, seq in enumerate(EUROC_SEQUENCES):
        R_wc = random_walk_orientations(n_frames, rng, yaw_step_deg)
        orders[seq] = scene_order(seq, len(images), rng, 4 * 3, held_out, len(test_images), test_rng)
        src = cv2.cvtColor(tile_mosaic(test_images if seq in held_out else images, orders[seq]), cv2.COLOR_RGB2GRAY)
        frames = render(src, R_wc, width, height, view_hfov_deg=60.0)
        cam = out / seq / "mav0" / "cam0"
        (cam / "data").mkdir(parents=True, exist_ok=True)
        times = t0 + s * 10**12 + np.arange(n_frames, dtype=np.int64) * 50_000_000
        lines = ["#timestamp [ns],filename"]
        for k, f in enumerate(frames):
            cv2.imwrite(str(cam / "data" / f"{times[k]}.png"), f)
            lines.append(f"{times[k]},{times[k]}.png")
        (cam / "data.csv").write_text("\n".join(lines) + "\n")
        write_sensor_yaml(cam / "sensor.yaml", width, height)
        R_wb = R_wc @ R_bs.T  # R_wc = R_wb R_bs
        gt_t, gt_R = [], []
        for k in range(n_unmatched, n_frames):
            gt_t.append(int(times[k] + rng.integers(-3_000_000, 3_000_001)))
            gt_R.append(R_wb[k])
            if k + 1 < n_frames:
                gt_t.append(int(times[k] + 25_000_000))
                gt_R.append(slerp_mid(R_wb[k], R_wb[k + 1]))
        q = rotmat_to_quat_wxyz(np.stack(gt_R))
        gt = out / seq / "mav0" / "state_groundtruth_estimate0"
        gt.mkdir(parents=True, exist_ok=True)
        header = ("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
                  "v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], "
                  "b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], "
                  "b_a_RS_S_z [m s^-2]")
        rows = [header]
        for t, qi in zip(gt_t, q):
            rows.append(",".join([str(t), "0.0", "0.0", "0.0", *(f"{v:.12f}" for v in qi), *(["0.0"] * 9)]))
        (gt / "data.csv").write_text("\n".join(rows) + "\n")
    print(f"EuRoC layout: {len(EUROC_SEQUENCES)} sequences x {n_frames} frames ({width}x{height}) in {out}")
    return orders


def sequence_list(p: argparse.ArgumentParser, option: str, value: str, valid: tuple[str, ...]) -> tuple[str, ...]:
    """``value`` (comma-separated names, '' for none) as a tuple in ``valid``'s order; at least one of
    ``valid`` must be left out."""
    names = [v.strip() for v in value.split(",") if v.strip()]
    if option == "--test-seqs":
        names = [n.zfill(2) if n.isdigit() else n for n in names]  # 0 -> 00
    for n in names:
        if n not in valid:
            p.error(f"{option}: {n!r} is not one of the demo sequences {', '.join(valid)}")
    if set(valid) <= set(names):
        p.error(f"{option} holds out every sequence: at least one must keep the training photographs")
    return tuple(v for v in valid if v in names)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default="demo_data", help="output folder (gets kitti/ and euroc/)")
    p.add_argument("--images", default=None, help="folder of your own photographs (default: scikit-image's)")
    p.add_argument("--test-images", default=None, metavar="DIR",
                   help="scene shift: the --test-seqs and --mav-test-seqs sequences show the photographs in DIR "
                        "only, the others --images (or scikit-image's) only; writes scenes.json")
    p.add_argument("--test-seqs", default=None, metavar="LIST",
                   help="with --test-images: comma-separated KITTI sequences to hold out (default 00, rotlearn's "
                        "data.test_seq; '' for none)")
    p.add_argument("--mav-test-seqs", default=None, metavar="LIST",
                   help="with --test-images: comma-separated EuRoC flights to hold out, e.g. transition_01 "
                        "(default none: the EuRoC data as without --test-images)")
    p.add_argument("--frames", type=int, default=1600, help="frames per KITTI sequence")
    p.add_argument("--mav-frames", type=int, default=600, help="frames per EuRoC sequence")
    p.add_argument("--yaw-step", type=float, default=2.0,
                   help="KITTI: std of the yaw step between frames (degrees; KITTI's are mostly below 1-2)")
    p.add_argument("--mav-yaw-step", type=float, default=8.0, help="EuRoC: std of the yaw step (degrees)")
    p.add_argument("--grid", default="8x6",
                   help="KITTI: the mosaic's COLSxROWS tiles (4x3: one photograph fills most of a view)")
    p.add_argument("--exposure", default=",".join(f"{v:g}" for v in KITTI_EXPOSURE),
                   help="KITTI: MEAN,STD grey level of every mosaic tile (a camera's auto exposure), or 'none' "
                        "for the photographs' own")
    p.add_argument("--flat-fraction", type=float, default=0.0,
                   help="KITTI: fraction of the scene's rows (top and bottom bands) made textureless, in [0, 1)")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    if not 0.0 <= a.flat_fraction < 1.0:
        p.error(f"--flat-fraction must be in [0, 1), got {a.flat_fraction}")
    try:
        grid = tuple(int(v) for v in a.grid.lower().split("x"))
        if len(grid) != 2 or min(grid) < 1:
            raise ValueError
    except ValueError:
        p.error(f"--grid must be COLSxROWS with positive integers, e.g. 8x6, got {a.grid!r}")
    try:
        exposure = None if a.exposure.lower() == "none" else tuple(float(v) for v in a.exposure.split(","))
        if exposure is not None and (len(exposure) != 2 or not 0 < exposure[0] < 255 or exposure[1] <= 0):
            raise ValueError
    except ValueError:
        p.error(f"--exposure must be MEAN,STD with 0 < MEAN < 255 and STD > 0, or 'none', got {a.exposure!r}")
    if a.test_images is None and (a.test_seqs is not None or a.mav_test_seqs is not None):
        p.error("--test-seqs and --mav-test-seqs need --test-images DIR (the held-out photographs)")
    kitti_held_out = sequence_list(p, "--test-seqs", "00" if a.test_seqs is None else a.test_seqs, KITTI_SEQUENCES)
    euroc_held_out = sequence_list(p, "--mav-test-seqs", a.mav_test_seqs or "", EUROC_SEQUENCES)
    if a.test_images is None:
        kitti_held_out = euroc_held_out = ()
    elif not kitti_held_out and not euroc_held_out:
        p.error("--test-images holds out nothing: --test-seqs is empty and --mav-test-seqs names no flight")
    kitti_images, euroc_images = load_images(a.images, leave_out=FINE_TEXTURES), load_images(a.images)
    test_files, test_images = [], []
    if a.test_images is not None:
        test_files, test_images = image_files(a.test_images), load_images(a.test_images)
        # Against all of the normal photographs, the pure textures too: the EuRoC flights show them.
        check_disjoint(test_files, test_images, image_files(a.images), euroc_images)
    out = Path(a.out)
    # Each layout draws from its own stream, so that the KITTI options leave the EuRoC data as it is; the
    # held-out mosaics from two more, so that they leave the other sequences as they are.
    orders = write_kitti(out / "kitti", kitti_images, a.frames, np.random.default_rng(a.seed), yaw_step_deg=a.yaw_step,
                         flat_fraction=a.flat_fraction, grid=grid, exposure=exposure, test_images=test_images,
                         held_out=kitti_held_out, test_rng=np.random.default_rng([a.seed, 2]))
    mav_orders = write_euroc(out / "euroc", euroc_images, a.mav_frames, np.random.default_rng([a.seed, 1]),
                             yaw_step_deg=a.mav_yaw_step, test_images=test_images, held_out=euroc_held_out,
                             test_rng=np.random.default_rng([a.seed, 3]))
    # A layout without held-out sequences is as without --test-images, with no scenes.json.
    for layout, held_out, seq_orders, files in (("kitti", kitti_held_out, orders, image_files(a.images, FINE_TEXTURES)),
                                                ("euroc", euroc_held_out, mav_orders, image_files(a.images))):
        if not held_out:
            (out / layout / "scenes.json").unlink(missing_ok=True)  # a stale manifest would prove a split that is gone
        else:
            info = {"seed": a.seed, "images": a.images or "scikit-image", "test_images": a.test_images}
            manifest = scenes_manifest(seq_orders, held_out, files, test_files, **info)
            (out / layout / "scenes.json").write_text(json.dumps(manifest, indent=1) + "\n")
            print(f"{layout}: {', '.join(held_out)} held out ({len(test_files)} photographs in {a.test_images}), "
                  f"{out / layout / 'scenes.json'}")


if __name__ == "__main__":
    main()
