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

Panoramas (``--panorama FILE[,FILE...]``): every sequence is instead a pinhole camera, still only
rotating, inside an equirectangular panorama (longitude -180..180 degrees across, latitude 90..-90
down; :func:`render_panorama`), sequence number ``s`` of a layout viewing the ``s``-th entry (cycling). A
plain photograph (not about 2:1) is wrapped (:func:`wrap_photograph`): tiled around the 360 degrees,
every other copy mirrored, over ``--panorama-vfov`` (64) degrees of latitude, with a textureless sky
and ground above and below; ``mosaic`` is the sequence's mosaic (the tile order drawn as above)
wrapped so. ``--test-panorama FILE``: the held-out sequences (``--test-seqs``, ``--mav-test-seqs``)
view FILE. A panorama takes no random draws, so every other sequence is byte for byte that of the
run with any other or no ``--test-panorama``; FILE may not be a ``--panorama`` file (or, with
``mosaic``, a photograph), the same bytes or pixels. ``--val-panorama FILE``: the validation sequences
(``--val-seqs``, default 10; ``--mav-val-seqs``, default none), disjoint from the held-out ones, view
FILE, a scene new to the training and test sequences; every other sequence is again byte for byte
unchanged, so roots made with the same ``--val-panorama`` and other ``--test-panorama`` files share
their training and validation sequences. Each layout gets a ``scenes.json`` naming each sequence's
panorama (file name and sha256, or its mosaic's photographs) and role (train, val or test).

Trajectories (``--trajectory``, ``--mav-trajectory`` for EuRoC): ``random`` is the walk above;
``car`` (:func:`car_orientations`) and ``drone`` (:func:`drone_orientations`) are smooth, their yaw
free with a panorama and within +-30 degrees on the planar mosaic. Consecutive relative rotations
measured (seed 0, 8 x 1,600 and 3 x 600 frames): car mean 0.28-0.76 degrees a sequence (the number
of turns varies), 0.02 / 0.5-0.8 / 0.01 degrees about the camera's x / y / z, the largest 3-6
degrees; drone mean 1.56-1.58 degrees, 0.7 / 0.9 / 0.75 about x / y / z, the largest 3.5-4.2; the
random walk mean 1.72-1.78 (KITTI, 0.45 / 1.55 / 0.24) and 5.6-6.2 (EuRoC, mostly yaw). The script
prints these per sequence.

Camera effects, for every renderer (:func:`camera_effects`): ``--motion-blur S`` blurs each frame
along the optical flow of its centre since the previous frame (a line S times its length),
``--exposure-drift X`` multiplies each sequence's frames by a smooth gain exp(g), std(g) = X over the
sequence. Their randomness comes from streams of their own, so the orientations and mosaics are
those of the run without them. Not modelled: translation (no parallax), lens distortion, rolling
shutter.

Usage::

    python scripts/make_demo_data.py --out demo_data          # demo_data/kitti and demo_data/euroc
    python train.py data=kitti data.root=demo_data/kitti data.image_size=64
    python train.py data=mav data.root=demo_data/euroc data.image_size=64
    python scripts/make_demo_data.py --out demo_scenes --test-images DIR   # test sequence 00 shows DIR only
    python scripts/make_demo_data.py --out demo_pano --panorama mosaic --trajectory car --mav-trajectory drone \
        --test-panorama FILE                                  # rotating in wrapped mosaics; 00 views FILE
    python scripts/make_demo_data.py --out demo_pano --panorama mosaic --trajectory car \
        --val-panorama VAL --test-panorama FILE              # and 10 views VAL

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
from typing import TypeVar

import cv2
import numpy as np

# Photographs that ship inside the scikit-image wheel (skimage/data/), read from disk: nothing is downloaded.
SAMPLE_IMAGES = ("astronaut.png", "coffee.png", "chelsea.png", "rocket.jpg", "ihc.png", "hubble_deep_field.jpg",
                 "camera.png", "grass.png", "gravel.png", "brick.png", "moon.png", "coins.png")
# Left out of the KITTI mosaics: at 64 px these pure textures are noise-like, and the network is least
# certain where they are in view, so a sequence's dispersion depended on where they lay in its mosaic.
FINE_TEXTURES = ("hubble_deep_field.jpg", "grass.png", "gravel.png", "brick.png")
KITTI_EXPOSURE = (110.0, 55.0)  # grey mean and std of every KITTI mosaic tile (--exposure)
TRAJECTORIES = ("random", "car", "drone")  # --trajectory
PLANAR_YAW_BOUND = 30.0  # degrees: the car and drone yaw on the planar mosaic (the homography needs bounds)
PHOTO_VFOV_DEG = 64.0  # latitude span of a plain photograph wrapped as a panorama (--panorama-vfov)
KITTI_SEQUENCES = ("00", "02", "05", "06", "07", "08", "09", "10")
EUROC_SEQUENCES = ("outdoor_01", "indoor_01", "transition_01")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
Source = TypeVar("Source")  # what a sequence views: an image, a file, or None for its mosaic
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


def pixels_sha256(img: np.ndarray) -> str:
    return hashlib.sha256(repr(img.shape).encode() + img.tobytes()).hexdigest()


def find_copy(path: Path, img: np.ndarray, files: list[Path], images: list[np.ndarray]) -> tuple[Path, str] | None:
    """The first of ``files`` (decoded: ``images``) with the file content of ``path`` or the pixels ``img``, and
    which of the two ("file content" or "pixels"); None if there is none."""
    digest, pixels = file_sha256(path), pixels_sha256(img)
    for q in files:
        if file_sha256(q) == digest:
            return q, "file content"
    for q, im in zip(files, images):
        if pixels_sha256(im) == pixels:
            return q, "pixels"
    return None


def check_disjoint(test_files: list[Path], test_images: list[np.ndarray], files: list[Path],
                   images: list[np.ndarray]) -> None:
    """Fail (SystemExit) on the first held-out photograph that is also one of the others: the same file
    bytes, or the same decoded pixels (a lossless copy saved anew). Resized or re-compressed copies are
    not detected."""
    for p, img in zip(test_files, test_images):
        copy = find_copy(p, img, files, images)
        if copy is not None:
            raise SystemExit(f"--test-images: {p} is also a training photograph ({copy[0]}, the same {copy[1]}); "
                             "a held-out photograph must not appear in the other sequences")


def photograph_list(order: list[int], files: list[Path]) -> list[dict]:
    """The photographs of a mosaic of ``files`` in tile order ``order``: file name, sha256 of the file and
    number of tiles, sorted by file name."""
    tiles = np.bincount(order, minlength=len(files))
    return sorted(({"file": p.name, "sha256": file_sha256(p), "tiles": int(n)} for p, n in zip(files, tiles) if n),
                  key=lambda d: (d["file"], d["sha256"]))


def role(seq: str, held_out: tuple[str, ...], val_seqs: tuple[str, ...] = ()) -> str:
    """The role of ``seq`` in ``scenes.json``: "test" (held out), "val" or "train"."""
    return "test" if seq in held_out else "val" if seq in val_seqs else "train"


def scenes_manifest(orders: dict[str, list[int]], held_out: tuple[str, ...], files: list[Path],
                    test_files: list[Path], **info) -> dict:
    """``scenes.json``: ``info``, the held-out sequences, and per sequence its role (:func:`role`) and the
    photographs of its mosaic (:func:`photograph_list`)."""
    sequences = {seq: {"role": role(seq, held_out), "held_out": seq in held_out, "photographs": photograph_list(
        order, test_files if seq in held_out else files)} for seq, order in orders.items()}
    return {**info, "held_out": list(held_out), "sequences": sequences}


def panorama_manifest(sources: dict[str, Path | None], orders: dict[str, list[int]], held_out: tuple[str, ...],
                      val_seqs: tuple[str, ...], files: list[Path], **info) -> dict:
    """``scenes.json`` of a panorama run: ``info``, the held-out (test) and the validation sequences, and per
    sequence its role (:func:`role`) and panorama, ``{"file": name, "sha256": of the file}``, or, for a
    source None, ``"mosaic"`` and the photographs of the sequence's mosaic of ``files`` (:func:`photograph_list`)."""
    sequences = {}
    for seq, source in sources.items():
        sequences[seq] = {"role": role(seq, held_out, val_seqs), "held_out": seq in held_out}
        if source is None:
            sequences[seq].update(panorama="mosaic", photographs=photograph_list(orders[seq], files))
        else:
            sequences[seq]["panorama"] = {"file": source.name, "sha256": file_sha256(source)}
    return {**info, "held_out": list(held_out), "val_seqs": list(val_seqs), "sequences": sequences}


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


def resize(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``img`` resized to ``size`` = (width, height): area averaging to shrink, bilinear to enlarge."""
    shrink = size[0] * size[1] < img.shape[0] * img.shape[1]
    return cv2.resize(img, size, interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


def wrap_photograph(photo: np.ndarray, width: int, vfov_deg: float = PHOTO_VFOV_DEG) -> np.ndarray:
    """A plain photograph (RGB uint8) as a ``width // 2`` x ``width`` equirectangular panorama: it spans
    about ``vfov_deg`` of latitude around the horizon and is tiled across the 360 degrees of longitude,
    every other copy mirrored. The number of copies is even, so that every seam, the one at +-180
    degrees too, joins a column with itself; the strip of copies is stretched horizontally to fit. Above
    and below: the smooth, textureless sky and ground of :func:`flatten_bands`."""
    height = width // 2
    k = int(round(height * (180 - vfov_deg) / 360))  # rows of sky (and of ground)
    h, w = photo.shape[:2]
    copies = max(2, 2 * int(round(360 / (vfov_deg * w / h) / 2)))
    strip = np.concatenate([photo if c % 2 == 0 else photo[:, ::-1] for c in range(copies)], 1)
    pano = np.zeros((height, width, 3), np.uint8)
    pano[k:height - k] = resize(strip, (width, height - 2 * k))
    return flatten_bands(pano, 2 * k / height)


def equirectangular(image: np.ndarray, width: int, vfov_deg: float = PHOTO_VFOV_DEG) -> np.ndarray:
    """``image`` (RGB uint8) as a ``width // 2`` x ``width`` equirectangular panorama: resized if it is one
    (width / height in [1.9, 2.1]), else wrapped (:func:`wrap_photograph`)."""
    h, w = image.shape[:2]
    if 1.9 <= w / h <= 2.1:
        return resize(image, (width, width // 2))
    return wrap_photograph(image, width, vfov_deg)


def render_panorama(pano: np.ndarray, R_w: np.ndarray, width: int, height: int,
                    view_hfov_deg: float = 50.0) -> list[np.ndarray]:
    """Views of the equirectangular ``pano`` (longitude -180..180 degrees across, latitude 90..-90 down)
    by a rotating pinhole camera. ``R_w``: (n, 3, 3) camera-to-world. The ray of frame pixel x is
    d = R_w K^-1 x (camera and world: x right, y down, z forward), longitude atan2(d_x, d_z), latitude
    atan2(-d_y, |(d_x, d_z)|): the world's z axis is the panorama's centre, its x axis longitude 90.
    Bilinear (cv2.remap), wrapping in longitude."""
    hp, wp = pano.shape[:2]
    u, v = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(intrinsics(width, height, view_hfov_deg)).T
    wrapped = np.concatenate([pano[:, -1:], pano, pano[:, :1]], 1)  # each edge's column past the other edge
    frames = []
    for R in R_w:
        d = rays @ R.T
        lon = np.arctan2(d[..., 0], d[..., 2])
        lat = np.arctan2(-d[..., 1], np.hypot(d[..., 0], d[..., 2]))
        map_x = (lon / (2 * np.pi) + 0.5) * wp + 0.5  # pixel centres at +0.5, one column of padding
        map_y = (0.5 - lat / np.pi) * hp - 0.5
        frames.append(cv2.remap(wrapped, map_x.astype(np.float32), map_y.astype(np.float32), cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_REPLICATE))
    return frames


def panorama_views(scene: np.ndarray, R_w: np.ndarray, width: int, height: int, view_hfov_deg: float,
                   vfov_deg: float, grey: bool = False) -> list[np.ndarray]:
    """:func:`render_panorama` of ``scene`` (RGB uint8) made a panorama (:func:`equirectangular`) of
    2 pi f columns, one panorama pixel per frame pixel at the image centre; ``grey``: in grey levels."""
    f = intrinsics(width, height, view_hfov_deg)[0, 0]
    pano = equirectangular(scene, 2 * int(round(math.pi * f)), vfov_deg)
    return render_panorama(cv2.cvtColor(pano, cv2.COLOR_RGB2GRAY) if grey else pano, R_w, width, height,
                           view_hfov_deg)


def panorama_source(s: int, seq: str, panoramas: Sequence[Source], held: dict[str, Source]) -> Source:
    """The panorama of sequence number ``s`` (named ``seq``): ``held[seq]`` if it is held out (a test or a
    validation sequence), else ``panoramas[s % len(panoramas)]`` (the held-out sequences keep their places
    in the cycle)."""
    return held[seq] if seq in held else panoramas[s % len(panoramas)]


def held_sources(held_out: tuple[str, ...], test_source: Source, val_seqs: tuple[str, ...],
                 val_source: Source) -> dict[str, Source]:
    """{sequence: what it views} of the held-out sequences: ``test_source`` for ``held_out``, ``val_source``
    for ``val_seqs`` (:func:`panorama_source`)."""
    return {**dict.fromkeys(held_out, test_source), **dict.fromkeys(val_seqs, val_source)}


def smooth_noise(n: int, rng: np.random.Generator, sigma: float) -> np.ndarray:
    """(n,) stationary Gaussian noise of unit std: white noise smoothed by a Gaussian of ``sigma`` frames
    (a step k -> k + 1 changes it by about 1 / (sigma sqrt 2))."""
    r = int(math.ceil(3 * sigma))
    kernel = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    return np.convolve(rng.standard_normal(n + 2 * r), kernel / math.sqrt((kernel ** 2).sum()), "valid")


def soft_limit(x: np.ndarray, bound: float) -> np.ndarray:
    """``bound tanh(x / bound)``: about ``x`` where it is small, smoothly inside +-bound."""
    return bound * np.tanh(x / bound)


def fold(angle: np.ndarray, bound: float) -> np.ndarray:
    """``angle`` reflected into [-bound, bound] (unchanged inside): every step keeps its size."""
    return bound - np.abs(np.mod(angle + bound, 4 * bound) - 2 * bound)


def euler_orientations(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """(n,) angles in degrees -> (n, 3, 3) camera-to-world rotations R_y(yaw) R_x(pitch) R_z(roll), as
    :func:`random_walk_orientations` composes them."""
    yaw, pitch, roll = np.radians(yaw), np.radians(pitch), np.radians(roll)
    return axis_rotation(1, yaw) @ axis_rotation(0, pitch) @ axis_rotation(2, roll)


def car_orientations(n: int, rng: np.random.Generator, yaw_bound_deg: float | None = None) -> np.ndarray:
    """(n, 3, 3) camera-to-world rotations of a car's camera, a frame every 0.1 s (KITTI's 10 Hz).

    Yaw rate (degrees a frame): a smooth wander (:func:`smooth_noise`, std 0.3, 1 s) plus turns, one
    after a gap of exponentially distributed length (mean 150 frames), of 60-100 degrees either way,
    over 30-60 frames with a raised-cosine rate. Pitch and roll: smooth noise of std 0.5 and 0.3
    degrees (1.5 s) inside +-1.5 and +-1 degrees (:func:`soft_limit`). Yaw starts anywhere and is free
    (``yaw_bound_deg`` None: full turns, for a panorama) or folded into +-``yaw_bound_deg`` (:func:`fold`).
    Consecutive relative rotations: mean 0.3-0.8 degrees a sequence, mostly yaw (module docstring).
    """
    yaw0 = rng.uniform(-180, 180) if yaw_bound_deg is None else rng.uniform(-0.5, 0.5) * yaw_bound_deg
    rate = 0.3 * smooth_noise(n, rng, 10.0)
    k = int(rng.exponential(150))
    while k < n:
        duration = int(rng.integers(30, 61))
        angle = rng.uniform(60, 100) * rng.choice((-1.0, 1.0))
        pulse = angle / duration * (1 - np.cos(2 * np.pi * np.arange(duration) / duration))  # sums to angle
        rate[k:k + duration] += pulse[:n - k]
        k += duration + int(rng.exponential(150))
    yaw = yaw0 + np.concatenate([[0.0], np.cumsum(rate[:-1])])
    pitch = soft_limit(0.5 * smooth_noise(n, rng, 15.0), 1.5)
    roll = soft_limit(0.3 * smooth_noise(n, rng, 15.0), 1.0)
    return euler_orientations(yaw if yaw_bound_deg is None else fold(yaw, yaw_bound_deg), pitch, roll)


def drone_orientations(n: int, rng: np.random.Generator, yaw_bound_deg: float | None = None) -> np.ndarray:
    """(n, 3, 3) camera-to-world rotations of a drone's camera, a frame every 0.05 s (EuRoC's 20 Hz).

    Roll and pitch: smooth noise (:func:`smooth_noise`) of std 8 degrees over 5 frames inside +-15
    degrees (:func:`soft_limit`); yaw rate: smooth noise of std 1.2 degrees a frame (10 frames). Yaw
    starts anywhere and is free or folded as in :func:`car_orientations`. Consecutive relative
    rotations: mean about 1.6 degrees, on all three axes (module docstring).
    """
    yaw0 = rng.uniform(-180, 180) if yaw_bound_deg is None else rng.uniform(-0.5, 0.5) * yaw_bound_deg
    rate = 1.2 * smooth_noise(n, rng, 10.0)
    yaw = yaw0 + np.concatenate([[0.0], np.cumsum(rate[:-1])])
    pitch = soft_limit(8.0 * smooth_noise(n, rng, 5.0), 15.0)
    roll = soft_limit(8.0 * smooth_noise(n, rng, 5.0), 15.0)
    return euler_orientations(yaw if yaw_bound_deg is None else fold(yaw, yaw_bound_deg), pitch, roll)


def orientations(trajectory: str, n: int, rng: np.random.Generator, yaw_step_deg: float,
                 free_yaw: bool) -> np.ndarray:
    """(n, 3, 3) camera-to-world rotations of ``trajectory`` (one of ``TRAJECTORIES``): the random walk
    (``yaw_step_deg``, yaw within +-30 degrees whatever the scene), or a car's or a drone's, their yaw
    free (``free_yaw``, a panorama) or within +-``PLANAR_YAW_BOUND`` (the planar mosaic's homography)."""
    if trajectory == "random":
        return random_walk_orientations(n, rng, yaw_step_deg)
    walk = car_orientations if trajectory == "car" else drone_orientations
    return walk(n, rng, None if free_yaw else PLANAR_YAW_BOUND)


def rotation_vectors_deg(R: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotations -> (n, 3) rotation vectors (axis times angle) in degrees."""
    v = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], -1) / 2
    s = np.linalg.norm(v, axis=-1, keepdims=True)  # sin(angle)
    angle = np.arctan2(s, (np.trace(R, axis1=1, axis2=2)[:, None] - 1) / 2)
    return np.degrees(v * np.where(s > 1e-15, angle / np.maximum(s, 1e-15), 1.0))


def relative_rotation_stats(R_w: np.ndarray) -> str:
    """A line on the relative rotations R_21 = R_w2^T R_w1 of consecutive frames of ``R_w`` (n, 3, 3):
    mean angle and mean |component| of their rotation vectors about the camera's x, y (yaw), z."""
    v = np.abs(rotation_vectors_deg(R_w[1:].transpose(0, 2, 1) @ R_w[:-1]))
    if not len(v):
        return "one frame, no relative rotation"
    angles, (x, y, z) = np.linalg.norm(v, axis=1), v.mean(0)
    return (f"mean relative rotation {angles.mean():.2f} deg (|x| {x:.2f}, |y| {y:.2f}, |z| {z:.2f}), "
            f"max {angles.max():.2f}")


def exposure_gains(n: int, rng: np.random.Generator, std: float) -> np.ndarray:
    """(n,) multiplicative gains exp(g) of an auto exposure: g a smooth random walk (the running sum of
    :func:`smooth_noise`, 10 frames), shifted and scaled to mean 0 and std ``std`` over the sequence."""
    g = np.cumsum(smooth_noise(n, rng, 10.0))
    g -= g.mean()
    s = g.std()
    return np.exp(std * g / s) if s > 0 else np.ones(n)


def centre_flow(R_prev: np.ndarray, R: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(2,) image displacement (dx, dy) pixels, from the previous frame (camera-to-world ``R_prev``) to
    this one (``R``), of the scene point at this frame's principal point: the rotation's optical flow."""
    c = K[:, 2]
    x = K @ R_prev.T @ R @ np.linalg.inv(K) @ c
    return c[:2] - x[:2] / x[2]


def line_kernel(direction: np.ndarray, length: float) -> np.ndarray:
    """A blur kernel (odd square, sums to 1): a segment of ``length`` pixels through the centre along
    ``direction`` (dx, dy), each pixel weighted by 1 - its distance to the segment (anti-aliased)."""
    m = int(math.ceil(length / 2)) + 1
    y, x = np.mgrid[-m:m + 1, -m:m + 1].astype(float)
    u = direction / np.linalg.norm(direction)
    t = np.clip(x * u[0] + y * u[1], -length / 2, length / 2)
    w = np.clip(1 - np.hypot(x - t * u[0], y - t * u[1]), 0, None)
    return (w / w.sum()).astype(np.float32)


def camera_effects(frames: list[np.ndarray], R_w: np.ndarray, K: np.ndarray, motion_blur: float,
                   exposure_drift: float, rng: np.random.Generator | None) -> list[np.ndarray]:
    """``frames`` (uint8, orientations ``R_w``, intrinsics ``K``) through a camera's motion blur and auto
    exposure; ``frames`` themselves if both are 0. Motion blur: frame k (k >= 1) convolved with a
    :func:`line_kernel` along :func:`centre_flow` from frame k - 1, ``motion_blur`` times its length.
    Exposure drift: every frame times :func:`exposure_gains` of std ``exposure_drift`` (drawn from
    ``rng``), clipped to [0, 255]."""
    if motion_blur == 0 and exposure_drift == 0:
        return frames
    gains = exposure_gains(len(frames), rng, exposure_drift) if exposure_drift > 0 else np.ones(len(frames))
    out = []
    for k, (frame, gain) in enumerate(zip(frames, gains)):
        img = frame.astype(np.float32)
        if motion_blur > 0 and k > 0:
            flow = centre_flow(R_w[k - 1], R_w[k], K)
            length = motion_blur * float(np.linalg.norm(flow))
            if length > 0:
                img = cv2.filter2D(img, -1, line_kernel(flow, length), borderType=cv2.BORDER_REFLECT)
        out.append(np.clip(np.rint(img * gain), 0, 255).astype(np.uint8))
    return out


def write_kitti(out: Path, images: list[np.ndarray], n_frames: int, rng: np.random.Generator,
                width: int = 320, height: int = 120, yaw_step_deg: float = 2.0, flat_fraction: float = 0.0,
                grid: tuple[int, int] = (8, 6), exposure: tuple[float, float] | None = KITTI_EXPOSURE,
                test_images: Sequence[np.ndarray] = (), held_out: tuple[str, ...] = (),
                test_rng: np.random.Generator | None = None, trajectory: str = "random",
                panoramas: Sequence[np.ndarray | None] = (), test_panorama: np.ndarray | None = None,
                val_seqs: tuple[str, ...] = (), val_panorama: np.ndarray | None = None,
                panorama_vfov_deg: float = PHOTO_VFOV_DEG, motion_blur: float = 0.0, exposure_drift: float = 0.0,
                effects_rng: np.random.Generator | None = None) -> dict[str, list[int]]:
    """KITTI layout. ``grid`` = (cols, rows) of the mosaic: with small tiles every view holds several
    photographs, so that all sequences have alike image statistics, as KITTI's city drives do.
    The sequences in ``held_out`` show ``test_images`` only (tile order from ``test_rng``), the others
    ``images`` only. Returns each sequence's tile order (indices into its images).

    With ``panoramas`` (RGB images, None for the sequence's own mosaic) every sequence views a panorama
    (:func:`panorama_source`; the held-out ones ``test_panorama``, the ``val_seqs`` ``val_panorama``), with
    ``exposure`` applied to the photographs (a mosaic's tiles, a file's image) and ``panorama_vfov_deg`` to
    their wrap. ``trajectory``: :func:`orientations`; ``motion_blur``, ``exposure_drift`` and
    ``effects_rng``: :func:`camera_effects`."""
    (out / "poses").mkdir(parents=True, exist_ok=True)
    K = intrinsics(width, height, 50.0)
    held = held_sources(held_out, test_panorama, val_seqs, val_panorama)
    orders = {}
    for s, seq in enumerate(KITTI_SEQUENCES):
        R_w = orientations(trajectory, n_frames, rng, yaw_step_deg, free_yaw=bool(panoramas))
        orders[seq] = scene_order(seq, len(images), rng, grid[0] * grid[1], () if panoramas else held_out,
                                  len(test_images), test_rng)
        source = panorama_source(s, seq, panoramas, held) if panoramas else None
        if source is not None:
            scene = source if exposure is None else expose(source, *exposure)
        else:
            scene = tile_mosaic(test_images if seq in held_out else images, orders[seq], *grid, exposure=exposure)
        if panoramas:
            frames = panorama_views(scene, R_w, width, height, 50.0, panorama_vfov_deg)
        else:
            frames = render(flatten_bands(scene, flat_fraction), R_w, width, height)
        frames = camera_effects(frames, R_w, K, motion_blur, exposure_drift, effects_rng)
        print(f"  KITTI {seq}: {relative_rotation_stats(R_w)}")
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
                test_rng: np.random.Generator | None = None, trajectory: str = "random",
                panoramas: Sequence[np.ndarray | None] = (), test_panorama: np.ndarray | None = None,
                val_seqs: tuple[str, ...] = (), val_panorama: np.ndarray | None = None,
                panorama_vfov_deg: float = PHOTO_VFOV_DEG, motion_blur: float = 0.0, exposure_drift: float = 0.0,
                effects_rng: np.random.Generator | None = None) -> dict[str, list[int]]:
    """EuRoC layout (grey frames); the other arguments and the return value as in :func:`write_kitti`
    (no ``exposure``: the photographs as they are)."""
    R_bs = T_BS[:3, :3]
    t0 = 1403636579763555584
    K = intrinsics(width, height, 60.0)
    held = held_sources(held_out, test_panorama, val_seqs, val_panorama)
    orders = {}
    for s, seq in enumerate(EUROC_SEQUENCES):
        R_wc = orientations(trajectory, n_frames, rng, yaw_step_deg, free_yaw=bool(panoramas))
        orders[seq] = scene_order(seq, len(images), rng, 4 * 3, () if panoramas else held_out,
                                  len(test_images), test_rng)
        source = panorama_source(s, seq, panoramas, held) if panoramas else None
        scene = source if source is not None else tile_mosaic(test_images if seq in held_out else images, orders[seq])
        if panoramas:
            frames = panorama_views(scene, R_wc, width, height, 60.0, panorama_vfov_deg, grey=True)
        else:
            frames = render(cv2.cvtColor(scene, cv2.COLOR_RGB2GRAY), R_wc, width, height, view_hfov_deg=60.0)
        frames = camera_effects(frames, R_wc, K, motion_blur, exposure_drift, effects_rng)
        print(f"  EuRoC {seq}: {relative_rotation_stats(R_wc)}")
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
    if option in ("--test-seqs", "--val-seqs"):
        names = [n.zfill(2) if n.isdigit() else n for n in names]  # 0 -> 00
    for n in names:
        if n not in valid:
            p.error(f"{option}: {n!r} is not one of the demo sequences {', '.join(valid)}")
    if set(valid) <= set(names):
        p.error(f"{option} holds out every sequence: at least one must keep the training photographs")
    return tuple(v for v in valid if v in names)


def read_option_image(p: argparse.ArgumentParser, option: str, path: Path) -> np.ndarray:
    """The RGB uint8 image in the file ``path`` given to ``option``; an argparse error if there is no such
    file or it cannot be decoded."""
    if not path.is_file():
        p.error(f"{option}: {path} is not a file")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        p.error(f"{option}: {path} cannot be decoded as an image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default="demo_data", help="output folder (gets kitti/ and euroc/)")
    p.add_argument("--images", default=None, help="folder of your own photographs (default: scikit-image's)")
    p.add_argument("--test-images", default=None, metavar="DIR",
                   help="scene shift: the --test-seqs and --mav-test-seqs sequences show the photographs in DIR "
                        "only, the others --images (or scikit-image's) only; writes scenes.json")
    p.add_argument("--test-seqs", default=None, metavar="LIST",
                   help="with --test-images or --test-panorama: comma-separated KITTI sequences to hold out "
                        "(default 00, rotlearn's data.test_seq; '' for none)")
    p.add_argument("--mav-test-seqs", default=None, metavar="LIST",
                   help="with --test-images or --test-panorama: comma-separated EuRoC flights to hold out, e.g. "
                        "transition_01 (default none: the EuRoC data as without the option)")
    p.add_argument("--panorama", default=None, metavar="FILE[,FILE...]",
                   help="every sequence views an equirectangular panorama instead of the planar mosaic (sequence "
                        "number s: the s-th file mod their number); a plain photograph (not about 2:1) is wrapped "
                        "around 360 degrees, sky and ground above and below; 'mosaic': the sequence's mosaic of "
                        "the normal photographs, wrapped; writes scenes.json")
    p.add_argument("--test-panorama", default=None, metavar="FILE",
                   help="with --panorama: the --test-seqs (default 00) and --mav-test-seqs sequences view FILE; "
                        "every other sequence is byte for byte as without the option")
    p.add_argument("--val-panorama", default=None, metavar="FILE",
                   help="with --panorama: the --val-seqs (default 10) and --mav-val-seqs sequences view FILE, a "
                        "validation scene new to the others; every other sequence is byte for byte as without the "
                        "option")
    p.add_argument("--val-seqs", default=None, metavar="LIST",
                   help="with --val-panorama: comma-separated KITTI validation sequences, disjoint from --test-seqs "
                        "(default 10, as data.val_seq; '' for none)")
    p.add_argument("--mav-val-seqs", default=None, metavar="LIST",
                   help="with --val-panorama: comma-separated EuRoC validation flights, disjoint from "
                        "--mav-test-seqs (default none)")
    p.add_argument("--panorama-vfov", type=float, default=None, metavar="DEG",
                   help=f"with --panorama: latitude span of a wrapped photograph (default {PHOTO_VFOV_DEG:g}), "
                        "in [5, 175]")
    p.add_argument("--trajectory", choices=TRAJECTORIES, default="random",
                   help="the orientations: random (the bounded random walk, --yaw-step), car (smooth yaw with "
                        "turns, pitch and roll within 1-2 degrees) or drone (smooth attitude on all axes, roll and "
                        "pitch within 15 degrees); with --panorama car and drone turn freely")
    p.add_argument("--mav-trajectory", choices=TRAJECTORIES, default=None,
                   help="EuRoC: the orientations (default: --trajectory's)")
    p.add_argument("--exposure-drift", type=float, default=0.0, metavar="X",
                   help="auto exposure: every frame times exp(g), g a smooth random walk with std X over the "
                        "sequence (e.g. 0.3; default 0, off)")
    p.add_argument("--motion-blur", type=float, default=0.0, metavar="S",
                   help="blur every frame along the image motion of its centre since the previous frame, over S "
                        "times its length (default 0, off)")
    p.add_argument("--frames", type=int, default=1600, help="frames per KITTI sequence")
    p.add_argument("--mav-frames", type=int, default=600, help="frames per EuRoC sequence")
    p.add_argument("--yaw-step", type=float, default=None,
                   help="KITTI, --trajectory random: std of the yaw step between frames (degrees, default 2; "
                        "KITTI's are mostly below 1-2)")
    p.add_argument("--mav-yaw-step", type=float, default=None,
                   help="EuRoC, --trajectory random: std of the yaw step (degrees, default 8)")
    p.add_argument("--grid", default="8x6",
                   help="KITTI: the mosaic's COLSxROWS tiles (4x3: one photograph fills most of a view)")
    p.add_argument("--exposure", default=",".join(f"{v:g}" for v in KITTI_EXPOSURE),
                   help="KITTI: MEAN,STD grey level of every mosaic tile and --panorama photograph (a camera's "
                        "auto exposure), or 'none' for the photographs' own")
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
    for option, value in (("--exposure-drift", a.exposure_drift), ("--motion-blur", a.motion_blur)):
        if not 0 <= value < math.inf:
            p.error(f"{option} must be a number >= 0, got {value}")
    mav_trajectory = a.mav_trajectory or a.trajectory
    for option, value, layout, trajectory in (("--yaw-step", a.yaw_step, "KITTI", a.trajectory),
                                              ("--mav-yaw-step", a.mav_yaw_step, "EuRoC", mav_trajectory)):
        if value is not None and trajectory != "random":
            p.error(f"{option} is the random walk's step, and the {layout} trajectory is {trajectory!r}")
    panorama_names, panorama_files, panoramas, test_panorama, val_panorama = [], [], [], None, None
    if a.panorama is None:
        for option, value in (("--test-panorama", a.test_panorama), ("--val-panorama", a.val_panorama),
                              ("--panorama-vfov", a.panorama_vfov)):
            if value is not None:
                p.error(f"{option} needs --panorama (the panoramas of the other sequences)")
    else:
        if a.test_images is not None:
            p.error("--test-images holds out photographs of the planar mosaic; with --panorama, hold out a "
                    "panorama with --test-panorama FILE")
        if a.flat_fraction > 0:
            p.error("--flat-fraction is for the planar mosaic; with --panorama a wrapped photograph has its sky "
                    "and ground (--panorama-vfov)")
        if a.panorama_vfov is not None and not 5 <= a.panorama_vfov <= 175:
            p.error(f"--panorama-vfov must be in [5, 175] degrees, got {a.panorama_vfov}")
        panorama_names = [v.strip() for v in a.panorama.split(",") if v.strip()]
        if not panorama_names:
            p.error(f"--panorama names no file (FILE[,FILE...] or 'mosaic'), got {a.panorama!r}")
        panorama_files = [None if v == "mosaic" else Path(v) for v in panorama_names]
        panoramas = [None if f is None else read_option_image(p, "--panorama", f) for f in panorama_files]
        if a.test_panorama is not None:
            test_panorama = read_option_image(p, "--test-panorama", Path(a.test_panorama))
        if a.val_panorama is not None:
            val_panorama = read_option_image(p, "--val-panorama", Path(a.val_panorama))
    held_option = ("--test-images" if a.test_images is not None else
                   "--test-panorama" if a.test_panorama is not None else None)
    if held_option is None and (a.test_seqs is not None or a.mav_test_seqs is not None):
        p.error("--test-seqs and --mav-test-seqs need --test-images DIR or --test-panorama FILE (what the held-out "
                "sequences show)")
    kitti_held_out = sequence_list(p, "--test-seqs", "00" if a.test_seqs is None else a.test_seqs, KITTI_SEQUENCES)
    euroc_held_out = sequence_list(p, "--mav-test-seqs", a.mav_test_seqs or "", EUROC_SEQUENCES)
    if held_option is None:
        kitti_held_out = euroc_held_out = ()
    elif not kitti_held_out and not euroc_held_out:
        p.error(f"{held_option} holds out nothing: --test-seqs is empty and --mav-test-seqs names no flight")
    if a.val_panorama is None and (a.val_seqs is not None or a.mav_val_seqs is not None):
        p.error("--val-seqs and --mav-val-seqs need --val-panorama FILE (what the validation sequences view)")
    kitti_val = sequence_list(p, "--val-seqs", "10" if a.val_seqs is None else a.val_seqs, KITTI_SEQUENCES)
    euroc_val = sequence_list(p, "--mav-val-seqs", a.mav_val_seqs or "", EUROC_SEQUENCES)
    if a.val_panorama is None:
        kitti_val = euroc_val = ()
    elif not kitti_val and not euroc_val:
        p.error("--val-panorama holds out nothing: --val-seqs is empty and --mav-val-seqs names no flight")
    for val_option, test_option, val, test, valid in (
            ("--val-seqs", "--test-seqs", kitti_val, kitti_held_out, KITTI_SEQUENCES),
            ("--mav-val-seqs", "--mav-test-seqs", euroc_val, euroc_held_out, EUROC_SEQUENCES)):
        if set(val) & set(test):
            p.error(f"{val_option} and {test_option} share {', '.join(v for v in val if v in test)}: a sequence "
                    "validates or tests, not both")
        if set(valid) <= set(val) | set(test):
            p.error(f"{val_option} and {test_option} hold out every sequence together: at least one must train")
    kitti_images, euroc_images = load_images(a.images, leave_out=FINE_TEXTURES), load_images(a.images)
    test_files, test_images = [], []
    if a.test_images is not None:
        test_files, test_images = image_files(a.test_images), load_images(a.test_images)
        # Against all of the normal photographs, the pure textures too: the EuRoC flights show them.
        check_disjoint(test_files, test_images, image_files(a.images), euroc_images)
    # A held-out panorama against the panorama files and, where a sequence views its mosaic, all of the
    # normal photographs; the validation panorama against the test panorama too.
    files = [f for f in panorama_files if f is not None]
    images = [img for img in panoramas if img is not None]
    if None in panorama_files:
        files, images = files + image_files(a.images), images + euroc_images
    if test_panorama is not None:
        copy = find_copy(Path(a.test_panorama), test_panorama, files, images)
        if copy is not None:
            p.error(f"--test-panorama: {a.test_panorama} is also shown by the other sequences ({copy[0]}, the same "
                    f"{copy[1]}); a held-out panorama must be new to them")
        files, images = files + [Path(a.test_panorama)], images + [test_panorama]
    if val_panorama is not None:
        copy = find_copy(Path(a.val_panorama), val_panorama, files, images)
        if copy is not None:
            p.error(f"--val-panorama: {a.val_panorama} is also shown by the other sequences ({copy[0]}, the same "
                    f"{copy[1]}); the validation panorama must be new to the training and test sequences")
    out = Path(a.out)
    views = {"panoramas": panoramas, "test_panorama": test_panorama, "val_panorama": val_panorama,
             "motion_blur": a.motion_blur, "exposure_drift": a.exposure_drift,
             "panorama_vfov_deg": PHOTO_VFOV_DEG if a.panorama_vfov is None else a.panorama_vfov}
    # Each layout draws from its own stream, so that the KITTI options leave the EuRoC data as it is; the
    # held-out mosaics from two more, so that they leave the other sequences as they are; the exposure
    # drift from two more, so that the options before it leave the orientations and mosaics as they are.
    orders = write_kitti(out / "kitti", kitti_images, a.frames, np.random.default_rng(a.seed),
                         yaw_step_deg=2.0 if a.yaw_step is None else a.yaw_step, flat_fraction=a.flat_fraction,
                         grid=grid, exposure=exposure, test_images=test_images, held_out=kitti_held_out,
                         val_seqs=kitti_val, test_rng=np.random.default_rng([a.seed, 2]), trajectory=a.trajectory,
                         effects_rng=np.random.default_rng([a.seed, 4]), **views)
    mav_orders = write_euroc(out / "euroc", euroc_images, a.mav_frames, np.random.default_rng([a.seed, 1]),
                             yaw_step_deg=8.0 if a.mav_yaw_step is None else a.mav_yaw_step, test_images=test_images,
                             held_out=euroc_held_out, val_seqs=euroc_val, test_rng=np.random.default_rng([a.seed, 3]),
                             trajectory=mav_trajectory, effects_rng=np.random.default_rng([a.seed, 5]), **views)
    # A layout without panoramas or held-out sequences is as without the options, with no scenes.json.
    test_file = None if a.test_panorama is None else Path(a.test_panorama)
    val_file = None if a.val_panorama is None else Path(a.val_panorama)
    for layout, sequences, held_out, val, seq_orders, files in (
            ("kitti", KITTI_SEQUENCES, kitti_held_out, kitti_val, orders, image_files(a.images, FINE_TEXTURES)),
            ("euroc", EUROC_SEQUENCES, euroc_held_out, euroc_val, mav_orders, image_files(a.images))):
        info = {"seed": a.seed, "images": a.images or "scikit-image"}
        if panoramas:
            held = held_sources(held_out, test_file, val, val_file)
            sources = {seq: panorama_source(s, seq, panorama_files, held) for s, seq in enumerate(sequences)}
            manifest = panorama_manifest(sources, seq_orders, held_out, val, files, **info, panorama=panorama_names,
                                         test_panorama=a.test_panorama, val_panorama=a.val_panorama)
            what = f"panoramas of {', '.join(panorama_names)}; validation: {', '.join(val) or 'none'}"
        elif held_out:
            manifest = scenes_manifest(seq_orders, held_out, files, test_files, **info, test_images=a.test_images)
            what = f"{len(test_files)} photographs in {a.test_images}"
        else:
            (out / layout / "scenes.json").unlink(missing_ok=True)  # a stale manifest would prove a split that is gone
            continue
        (out / layout / "scenes.json").write_text(json.dumps(manifest, indent=1) + "\n")
        print(f"{layout}: {', '.join(held_out) or 'nothing'} held out ({what}), {out / layout / 'scenes.json'}")


if __name__ == "__main__":
    main()
