"""The shift benchmark's corruptions (rotlearn/data/corruptions.py) through the data modules: which
samples change and how, reproducibility, severity ordering, bad keys, and training + evaluation end to end."""
from __future__ import annotations

import csv
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from scipy.optimize import linprog

from conftest import TINY_SYNTHETIC
from rotlearn.artifacts import read_test_errors
from rotlearn.data import build_datamodule
from rotlearn.data.base import stream_generator
from rotlearn.data.corruptions import (
    IMAGE_CORRUPTIONS,
    POINT_CORRUPTIONS,
    corrupt_pair,
    corrupt_uint8_pair,
    random_erasing_boxes,
)
from rotlearn.so3 import angular_distance_deg
from test_data_kitti import write_kitti
from test_data_shapenet import toy_benchmark

SIZE = 32  # frame side of the KITTI fixture (blur's std scales with it)
N_PAIRS = 8


@pytest.fixture(scope="module")
def kitti_root(tmp_path_factory) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("corruptions") / "kitti"
    return root, write_kitti(root, seqs=("00", "02"), n_frames=N_PAIRS + 1, size=(40, 30))


def kitti(root: tuple[Path, dict], **kw):
    path, _ = root
    # mean 0, std 1: the inputs are the intensities in [0, 1] the corruptions act on (KITTI's defaults normalise)
    kw = {"test_seq": "00", "train_seqs": ["02"], "image_size": SIZE, "cache_dir": str(path.parent / "cache"),
          "corrupt_fraction": 0.5, "eval_batch_size": 3, "mean": 0.0, "std": 1.0, **kw}
    return build_datamodule("kitti", root=str(path), **kw)


def split(dm, name: str = "test_corrupted") -> dict[str, torch.Tensor]:
    dm.setup()
    batches = list(dm.test_dataloaders()[name])
    return {k: torch.cat([b[k] for b in batches]) for k in ("input", "target", "corrupted")}


def psnr(a: torch.Tensor, b: torch.Tensor) -> float:
    """Peak signal-to-noise ratio (dB) of intensities in [0, 1]."""
    return float(10 * torch.log10(1.0 / ((a - b) ** 2).mean()))


# ----------------------------------------------------------------------------- image corruptions

@pytest.mark.parametrize("name", IMAGE_CORRUPTIONS.names())
def test_an_image_corruption_changes_the_corrupted_pairs_only_reproducibly(kitti_root, name):
    clean, bad = split(kitti(kitti_root, corruption=name), "test"), split(kitti(kitti_root, corruption=name))
    flags = torch.arange(N_PAIRS) >= N_PAIRS // 2
    assert torch.equal(bad["corrupted"], flags) and torch.equal(bad["target"], clean["target"])
    assert torch.equal(bad["input"][~flags], clean["input"][~flags])
    changed = (bad["input"] != clean["input"]).flatten(2).any(-1)  # (n, 6): per channel
    first, second = changed[:, :3].any(1), changed[:, 3:].any(1)
    assert second[flags].all() and torch.equal(first[flags], torch.full((4,), name != "swap"))  # swap: frame 2 only
    assert 0 <= bad["input"].min() and bad["input"].max() <= 1
    # The same seed gives the same pairs whatever the batch size and the reading order; another seed others.
    ds = kitti(kitti_root, corruption=name, eval_batch_size=1)
    ds.setup()
    ds = ds.test_datasets()["test_corrupted"]
    again = torch.stack([ds[k]["input"] for k in reversed(range(N_PAIRS))]).flip(0)
    assert torch.equal(again, bad["input"])
    if name not in ("brightness", "contrast", "blur", "jpeg"):  # those draw nothing
        assert not torch.equal(split(kitti(kitti_root, corruption=name, seed=1))["input"], bad["input"])


def test_erase_at_the_default_severity_is_the_papers_random_erasing(kitti_root):
    """The defaults (erase, severity 3) reproduce rotlearn's corruption before severities bit for bit:
    RandomErasing rectangles (area 0.25-0.5) drawn for all pairs at once from stream (seed, 3), set to 0."""
    clean, bad = split(kitti(kitti_root, seed=3), "test"), split(kitti(kitti_root, seed=3))
    assert torch.equal(bad["input"], split(kitti(kitti_root, seed=3, corruption="erase", severity=3))["input"])
    boxes = random_erasing_boxes(2 * N_PAIRS, SIZE, SIZE, stream_generator(3, 3)).view(N_PAIRS, 2, 4)
    expected = clean["input"].clone()
    for k in range(N_PAIRS // 2, N_PAIRS):
        for f in range(2):
            top, left, h, w = boxes[k, f].tolist()
            expected[k, 3 * f:3 * f + 3, top:top + h, left:left + w] = 0.0
    assert torch.equal(bad["input"], expected)


def test_deterministic_image_corruptions_match_their_formulas(kitti_root):
    clean = split(kitti(kitti_root), "test")["input"][N_PAIRS // 2:]
    got = {n: split(kitti(kitti_root, corruption=n))["input"][N_PAIRS // 2:]
           for n in ("brightness", "contrast", "blur")}
    assert torch.allclose(got["brightness"], (clean + 0.3).clamp(0, 1))  # severity 3
    frames = clean.view(-1, 2, 3, SIZE, SIZE)
    m = frames.mean((2, 3, 4), keepdim=True)
    assert torch.allclose(got["contrast"], ((frames - m) * 0.2 + m).view_as(clean), atol=1e-6)
    planes = clean.reshape(-1, SIZE, SIZE).numpy()
    blurred = np.stack([cv2.GaussianBlur(p, (0, 0), 3.0 * SIZE / 224) for p in planes]).reshape(clean.shape)
    assert torch.allclose(got["blur"], torch.from_numpy(blurred), atol=1e-6)


def test_noise_and_jpeg_have_their_statistics(kitti_root):
    clean = split(kitti(kitti_root), "test")["input"][N_PAIRS // 2:]
    noisy = split(kitti(kitti_root, corruption="noise"))["input"][N_PAIRS // 2:]
    inside = (noisy > 0) & (noisy < 1) & (clean > 0.4) & (clean < 0.6)  # rarely clipped there
    assert (noisy - clean)[inside].std() == pytest.approx(0.18, rel=0.1)
    coded = split(kitti(kitti_root, corruption="jpeg"))["input"][N_PAIRS // 2:] * 255
    assert torch.allclose(coded, coded.round(), atol=1e-3)  # decoded 8-bit frames


def test_occlusion_is_one_rectangle_of_one_colour_in_both_frames(kitti_root):
    clean = split(kitti(kitti_root), "test")["input"]
    bad = split(kitti(kitti_root, corruption="occlusion"))["input"]
    for k in range(N_PAIRS // 2, N_PAIRS):
        frames = bad[k].view(2, 3, SIZE, SIZE)
        region = (bad[k] != clean[k]).view(2, 3, SIZE, SIZE).any(1)
        # changed pixels fall inside the region where both frames show the same constant colour
        same = (frames[0] == frames[1]).all(0)
        rows, cols = torch.nonzero(region[0] | region[1], as_tuple=True)
        box = (slice(int(rows.min()), int(rows.max()) + 1), slice(int(cols.min()), int(cols.max()) + 1))
        assert same[box].all()
        colour = frames[0][:, box[0], box[1]].flatten(1)
        assert (colour == colour[:, :1]).all()
        area = (box[0].stop - box[0].start) * (box[1].stop - box[1].start) / SIZE ** 2
        assert area == pytest.approx(0.2, abs=0.05)  # severity 3


def test_swap_replaces_the_second_frame_by_one_from_elsewhere(kitti_root):
    _, R_w = kitti_root
    clean = split(kitti(kitti_root), "test")
    x = clean["input"]
    for severity, weight in ((5, 1.0), (3, 0.6)):
        bad = split(kitti(kitti_root, corruption="swap", severity=severity))["input"]
        for k in range(N_PAIRS // 2, N_PAIRS):
            assert torch.equal(bad[k, :3], x[k, :3])
            # the second frame is a cross-fade into the second frame of a pair at least N/4 away
            errs = ((bad[k, 3:] - ((1 - weight) * x[k, 3:] + weight * x[:, 3:])) ** 2).flatten(1).amax(1)
            j = int(errs.argmin())
            assert errs[j] < 1e-10 and min(abs(j - k), N_PAIRS - abs(j - k)) >= N_PAIRS // 4
            if severity == 5:  # no longer the pair's rotation: frames k and j + 1 are related by another one
                true = torch.from_numpy(R_w["00"][j + 1].T @ R_w["00"][k])
                assert angular_distance_deg(true, clean["target"][k].double()) > 5


@pytest.mark.parametrize("name", IMAGE_CORRUPTIONS.names())
def test_image_severity_lowers_the_psnr(kitti_root, name):
    clean = split(kitti(kitti_root), "test")["input"]
    scores = [psnr(split(kitti(kitti_root, corruption=name, severity=s, corrupt_fraction=1.0))["input"], clean)
              for s in range(1, 6)]
    assert all(a > b for a, b in zip(scores, scores[1:])), scores


def test_a_list_cycles_its_types_over_the_corrupted_pairs(kitti_root):
    clean = split(kitti(kitti_root), "test")["input"]
    mixed = split(kitti(kitti_root, corruption=["swap", "brightness"]))["input"]
    alone = {n: split(kitti(kitti_root, corruption=n))["input"] for n in ("swap", "brightness")}
    assert torch.equal(mixed[:4], clean[:4])
    for k, name in zip(range(4, 8), ["swap", "brightness"] * 2):  # a pair's draws do not depend on the list
        assert torch.equal(mixed[k], alone[name][k])
    dm = kitti(kitti_root, corruption=["swap", "brightness"], severity=2)
    dm.setup()
    kinds = {n: torch.cat([b["corruption"] for b in loader]) for n, loader in dm.test_dataloaders().items()}
    assert kinds["test"].tolist() == [-1] * 8 and kinds["test_corrupted"].tolist() == [-1] * 4 + [0, 1, 0, 1]
    assert kinds["test_corrupted"].dtype == torch.int64
    assert dm.corruption_kinds() == [("swap", 2), ("brightness", 2)]


def test_jpeg_codes_the_stored_8_bit_frames(kitti_root):
    """jpeg acts on the 8-bit frames as stored (``fn.uint8``): each frame encoded and decoded by OpenCV at the
    severity's quality, bit for bit, then scaled and normalised as a clean pair; float callers of
    corrupt_pair get the same from the intensities."""
    clean = split(kitti(kitti_root), "test")["input"]
    for severity, quality in ((1, 25), (5, 7)):
        bad = split(kitti(kitti_root, corruption="jpeg", severity=severity, mean=0.45, std=0.25))["input"]
        for k in range(N_PAIRS // 2, N_PAIRS):
            stored = torch.round(clean[k] * 255).to(torch.uint8).view(2, 3, SIZE, SIZE).numpy()
            coded = []
            for frame in stored:
                ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(frame[::-1].transpose(1, 2, 0)),
                                       [cv2.IMWRITE_JPEG_QUALITY, quality])
                coded.append(cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1].transpose(2, 0, 1))
            intensities = torch.from_numpy(np.concatenate(coded)).float().mul_(1.0 / 255.0)
            assert torch.equal(bad[k], intensities.clone().sub_(0.45).div_(0.25))
            floats = corrupt_pair(clean[k].numpy().reshape(2, 3, SIZE, SIZE).copy(), "jpeg", severity, None)
            assert floats.dtype == np.float32 and torch.equal(torch.from_numpy(floats).view(6, SIZE, SIZE), intensities)
    grey = np.random.default_rng(0).integers(0, 256, (2, 1, SIZE, SIZE), dtype=np.uint8)
    ok, buf = cv2.imencode(".jpg", grey[1, 0], [cv2.IMWRITE_JPEG_QUALITY, 15])
    assert np.array_equal(corrupt_uint8_pair(grey.copy(), "jpeg", 3, None)[1, 0], cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE))
    with pytest.raises(ValueError, match="acts on float intensities"):
        corrupt_uint8_pair(grey, "noise", 3, None)


# ----------------------------------------------------------------------------- point corruptions

def synthetic(**kw):
    kw = {"matches_per_rotation": 64, "n_val": 4, "n_test": 12, "eval_batch_size": 5, "corrupt_fraction": 0.5, **kw}
    return build_datamodule("synthetic", **kw)


def clean_inputs(dm) -> torch.Tensor:
    dm.setup()
    return torch.cat([b["input"] for b in dm.test_dataloader()])


def rms_radius(q: torch.Tensor) -> torch.Tensor:
    """(..., N, 3) -> (...,) RMS distance of the points from their centroid."""
    return (q - q.mean(-2, keepdim=True)).pow(2).sum(-1).mean(-1).sqrt()


def rows_in(x: torch.Tensor, clean: torch.Tensor) -> torch.Tensor:
    """(N,) for each row of ``x``, the index of the equal row of ``clean`` (-1: none)."""
    eq = (x[:, None, :] == clean[None, :, :]).all(-1)
    return torch.where(eq.any(1), eq.long().argmax(1), torch.full((len(x),), -1))


def separable(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether a plane strictly separates the point sets ``a`` and ``b`` (a linear program)."""
    A = np.concatenate([np.c_[-a, np.ones(len(a))], np.c_[b, -np.ones(len(b))]])  # -d.a + t <= -1, d.b - t <= -1
    res = linprog(np.zeros(4), A_ub=A, b_ub=-np.ones(len(A)), bounds=[(None, None)] * 4)
    return res.status == 0


@pytest.mark.parametrize("name", POINT_CORRUPTIONS.names())
def test_a_point_corruption_changes_what_it_should(name):
    dm = synthetic(corruption=name)
    clean, bad = clean_inputs(dm), split(dm)
    flags = bad["corrupted"]
    assert flags.tolist() == [False] * 6 + [True] * 6
    assert torch.equal(bad["input"][~flags], clean[~flags])
    n = clean.shape[1]
    for k in torch.nonzero(flags).flatten().tolist():
        x, c = bad["input"][k], clean[k]
        if name in ("noise", "outliers"):  # the rotated cloud q only
            assert torch.equal(x[:, :3], c[:, :3])
            moved = (x[:, 3:] != c[:, 3:]).any(1)
            if name == "noise":
                assert moved.all()
            else:
                assert int(moved.sum()) == round(0.2 * n)
                lo, hi = c[:, 3:].min(0).values, c[:, 3:].max(0).values
                assert ((x[moved, 3:] >= lo) & (x[moved, 3:] <= hi)).all()
        else:  # whole rows removed, the freed ones copies of kept rows
            source = rows_in(x, c)
            assert (source >= 0).all()
            kept = torch.zeros(n, dtype=torch.bool)
            kept[source] = True
            assert int((~kept).sum()) == round(0.5 * n if name == "dropout" else 0.3 * n)
            q = c[:, 3:].double().numpy()
            assert separable(q[~kept.numpy()], q[kept.numpy()]) == (name == "partial")
    if name == "noise":  # |N(0, s^2 I_3)| has mean s sqrt(8 / pi); s = 0.1 RMS radius at severity 3
        shift = (bad["input"][flags, :, 3:] - clean[flags, :, 3:]).norm(dim=-1).mean(-1)
        ratio = (shift / rms_radius(clean[flags, :, 3:])).mean()
        assert ratio == pytest.approx(0.1 * np.sqrt(8 / np.pi), rel=0.15)


@pytest.mark.parametrize("name", POINT_CORRUPTIONS.names())
def test_point_severity_raises_the_damage(name):
    clean = clean_inputs(synthetic())

    def damage(severity: int) -> float:
        x = split(synthetic(corruption=name, severity=severity, corrupt_fraction=1.0))["input"]
        if name == "noise":
            return float((x - clean).norm(dim=-1).mean())
        if name == "outliers":
            return float((x != clean).any(-1).float().mean())
        lost = [1 - len(set(rows_in(a, c).tolist())) / len(c) for a, c in zip(x, clean)]
        return float(np.mean(lost))

    scores = [damage(s) for s in range(1, 6)]
    assert all(a < b for a, b in zip(scores, scores[1:])), scores


def test_synthetic_keeps_corrupt_sigma_and_mixes_it_with_point_corruptions():
    default = split(synthetic(corrupt_sigma=0.5))
    assert torch.equal(default["input"], split(synthetic(corrupt_sigma=0.5, corruption="sigma", severity=5))["input"])
    dm = synthetic(corrupt_sigma=0.5, corruption=["sigma", "outliers"])
    mixed = torch.cat([b["sigma"] for b in dm.test_dataloaders()["test_corrupted"]])
    clean = torch.cat([b["sigma"] for b in dm.test_dataloader()])
    assert torch.equal(mixed[6::2], torch.full((3,), 0.5)) and torch.equal(mixed[7::2], clean[7::2])
    assert torch.equal(split(dm)["input"][6::2], default["input"][6::2])
    kinds = torch.cat([b["corruption"] for b in dm.test_dataloaders()["test_corrupted"]])
    assert kinds.tolist() == [-1] * 6 + [0, 1] * 3
    assert dm.corruption_kinds() == [("sigma", 0), ("outliers", 3)]  # sigma's strength is corrupt_sigma


def test_shapenet_corrupted_split_is_per_sample_whatever_the_batch(tmp_path):
    toy_benchmark(tmp_path / "s")

    def build(batch: int, seed: int = 0):
        dm = build_datamodule("shapenet", root=str(tmp_path / "s"), n_points=30, test_rotations=6,
                              eval_batch_size=batch, cache_dir=str(tmp_path / "cache"), corrupt_fraction=0.5,
                              corruption=["dropout", "noise"], seed=seed)
        dm.setup()
        return dm

    dm = build(4)
    assert dm.test_split_names == ["test", "test_corrupted"]
    clouds = dm.test_clouds.points.clone()
    a, b = split(dm), split(build(6))
    assert torch.equal(a["input"], b["input"]) and not torch.equal(a["input"], split(build(4, seed=1))["input"])
    assert a["corrupted"].view(-1, 6).tolist() == [[False] * 3 + [True] * 3] * (len(a["input"]) // 6)
    kinds = torch.cat([b["corruption"] for b in dm.test_dataloaders()["test_corrupted"]])  # cycled cloud-major
    assert kinds.view(-1, 6)[:2].tolist() == [[-1, -1, -1, 0, 1, 0], [-1, -1, -1, 1, 0, 1]]
    assert dm.corruption_kinds() == [("dropout", 3), ("noise", 3)]
    clean = clean_inputs(dm)
    assert torch.equal(a["input"][~a["corrupted"]], clean[~a["corrupted"]])
    assert not torch.equal(a["input"][a["corrupted"]], clean[a["corrupted"]])
    assert torch.equal(dm.test_clouds.points, clouds)  # the loaded clouds are never corrupted


# ----------------------------------------------------------------------------- bad keys and train.py

@pytest.mark.parametrize("kind, value, severity, message", [
    ("kitti", "outliers", 3, "data.corruption='outliers' is not valid for image data; allowed: blur, brightness,"),
    ("kitti", ["noise", "fog"], 3, "data.corruption='fog' is not valid"),
    ("kitti", [], 3, "data.corruption=[] is not valid"),
    ("kitti", "noise", 0, "data.severity=0 is not valid; allowed: 1, 2, 3, 4, 5"),
    ("mav", "erase", 6, "data.severity=6 is not valid"),
    ("synthetic", "blur", 3, "data.corruption='blur' is not valid for point data; allowed: sigma, dropout, noise,"),
    ("synthetic", "noise", "3", "data.severity='3' is not valid"),
    ("shapenet", "sigma", 3, "allowed: dropout, noise, outliers, partial"),
])
def test_bad_corruption_keys_fail_in_the_constructor(kitti_root, tmp_path, kind, value, severity, message):
    roots = {"kitti": {"root": str(kitti_root[0])}, "mav": {"root": str(tmp_path)}, "synthetic": {},
             "shapenet": {"root": str(tmp_path)}}
    with pytest.raises(ValueError) as info:
        build_datamodule(kind, **roots[kind], corruption=value, severity=severity)
    assert message in str(info.value)


def test_train_evaluates_an_image_and_a_point_corruption(kitti_root, cfg_factory):
    """``python train.py <overrides>``'s config, trained and evaluated in process (a subprocess per run would
    double the file's time)."""
    from rotlearn.train import train

    runs = {"kitti": ["data=kitti", f"data.root={kitti_root[0]}", "data.train_seqs=[02]", "data.image_size=16",
                      "data.batch_size=4", "data.corruption=[noise,swap]", "data.severity=5",
                      f"data.cache_dir={kitti_root[0].parent / 'cache'}", "model.channels=[4,4,4,4,4,4,4]",
                      "model.hidden=8"],
            "synthetic": [*TINY_SYNTHETIC, "data.corruption=partial", "data.severity=2"]}
    # test_errors_deg.csv: every test sample of both splits, with its corruption type and severity
    types = {"kitti": [("noise", "5"), ("swap", "5")] * 2, "synthetic": [("partial", "2")] * 4}
    for name, args in runs.items():
        cfg = cfg_factory([*args, "data.corrupt_fraction=0.5"])
        metrics, objects = train(cfg)
        outputs = objects["module"].test_outputs
        assert torch.equal(outputs["test_corrupted"]["corrupted"], torch.arange(8) >= 4), name
        assert metrics["test_corrupted/corrupted_pct"] == 50.0 and metrics["test/corrupted_pct"] == 0.0
        errs = outputs["test_corrupted"]["err_deg"], outputs["test"]["err_deg"]
        assert torch.equal(errs[0][:4], errs[1][:4]) and not torch.equal(errs[0][4:], errs[1][4:]), name
        with (Path(cfg.paths.output_dir) / "test_errors_deg.csv").open(newline="") as f:
            rows = list(csv.reader(f))
        assert rows[0] == ["err_deg", "split", "index", "corruption", "severity"], name
        expected = [("test", str(i), "clean", "0") for i in range(8)]
        expected += [("test_corrupted", str(i), "clean", "0") for i in range(4)]
        expected += [("test_corrupted", str(4 + i), *t) for i, t in enumerate(types[name])]
        assert [tuple(r[1:]) for r in rows[1:]] == expected, name
        saved = torch.tensor([float(r[0]) for r in rows[1:]], dtype=torch.float64)
        assert torch.allclose(saved, torch.cat([errs[1], errs[0]]).double(), atol=1e-6), name
        assert read_test_errors(Path(cfg.paths.output_dir) / "test_errors_deg.csv") == [float(r[0]) for r in rows[1:9]]


def test_error_rows_name_each_samples_corruption():
    """test_errors_deg.csv's rows: clean samples ``clean``/0, corrupted ones their type and severity, and
    ``corrupted``/0 where the data module names no type (no ``corruption`` output, or an unknown index)."""
    from rotlearn.evaluate import test_error_rows

    outputs = {"test": {"err_deg": torch.tensor([1.0, 2.0]), "corrupted": torch.tensor([False, False]),
                        "index": torch.tensor([0, 1])},
               "test_corrupted": {"err_deg": torch.tensor([1.0, 5.0, 6.0]), "corrupted": torch.tensor([False, True, True]),
                                  "index": torch.tensor([0, 1, 2]), "corruption": torch.tensor([-1, 1, 2])},
               "other_corrupted": {"err_deg": torch.tensor([7.0]), "corrupted": torch.tensor([True])}}
    rows = test_error_rows(outputs, [("noise", 4), ("jpeg", 4)])
    assert rows == [(1.0, "test", 0, "clean", 0), (2.0, "test", 1, "clean", 0), (1.0, "test_corrupted", 0, "clean", 0),
                    (5.0, "test_corrupted", 1, "jpeg", 4), (6.0, "test_corrupted", 2, "corrupted", 0),
                    (7.0, "other_corrupted", 0, "corrupted", 0)]


def test_measure_corruptions_times_every_type_against_a_clean_pair(kitti_root):
    """scripts/bench.py --data's corruption table: microseconds per pair, clean and per type, on one thread."""
    from rotlearn.data.kitti import measure_corruptions

    threads = torch.get_num_threads(), cv2.getNumThreads()
    r = measure_corruptions(kitti_root[0], "00", image_size=16, n_pairs=4, repeats=1)
    assert (r["pairs"], r["image_size"], r["severity"]) == (4, 16, 3)
    assert list(r["us_per_pair"]) == ["clean", *IMAGE_CORRUPTIONS.names()]
    assert all(v > 0 for v in r["us_per_pair"].values())
    assert (torch.get_num_threads(), cv2.getNumThreads()) == threads
