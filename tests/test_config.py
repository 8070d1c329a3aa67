"""Config composition: every option of every group against its files, what the experiments claim, the
registries behind each group, and bad input."""
from pathlib import Path

import pytest
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf
from omegaconf.errors import ConfigAttributeError, ConfigKeyError

from conftest import CONF, compose_config, run_script
from rotlearn import REPRESENTATIONS
from rotlearn.data import DATAMODULES
from rotlearn.losses import LOSSES
from rotlearn.models import MODELS
from rotlearn.train import train

GROUP_REGISTRIES = {"rep": REPRESENTATIONS, "data": DATAMODULES, "loss": LOSSES, "model": MODELS}
#: Every config group: each folder of conf/ with option files (hydra/launcher too).
GROUPS = sorted({str(p.parent.relative_to(CONF)) for p in CONF.rglob("*.yaml") if p.parent != CONF})
#: Data read by the CNN (image pairs) and by the PointNet (point sets); every data option is one of them.
#: Image pairs from disk with rotlearn's image recipe; data whose default input is an image (the CNN); point data.
IMAGE_DATA, POINT_DATA = {"kitti", "mav"}, {"synthetic", "shapenet"}
IMAGE_INPUT = IMAGE_DATA | {"folder", "symsol"}


def options(group: str) -> set[str]:
    return {p.stem for p in (CONF / group).glob("*.yaml")}


ALL_OPTIONS = [(group, option) for group in GROUPS for option in sorted(options(group))]


# ----------------------------------------------------------------------------------------------
# What composing ``group=option`` must give, read from the option files alone (plain YAML): the
# option's own values at its package, on top of the options its defaults list includes from its
# own group, on top of the options it selects in other groups (``override /group: option``).
# ----------------------------------------------------------------------------------------------

def option_file(group: str, option: str) -> tuple[dict, list, str]:
    """An option file's values (defaults list left out), its defaults list, and its package ('' = global)."""
    path = CONF / group / f"{option}.yaml"
    values = OmegaConf.to_container(OmegaConf.load(path), resolve=False) or {}
    defaults = values.pop("defaults", [])
    header = path.read_text().splitlines()[0] if path.read_text() else ""
    package = "" if header.strip() == "# @package _global_" else group.replace("/", ".")
    return values, defaults, package


def at(package: str, values: dict) -> dict:
    if not values:
        return {}
    for key in reversed(package.split(".") if package else []):
        values = {key: values}
    return values


def merge(base: dict, top: dict) -> dict:
    """``top`` over ``base``: dicts merged key by key, anything else (lists too) replaced, as OmegaConf merges."""
    out = dict(base)
    for key, value in top.items():
        out[key] = merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def selections(group: str, option: str, package: str | None = None) -> tuple[dict[str, str], dict[str, dict], dict]:
    """``(choices, selected, own)`` of ``group=option``: the options it selects in other groups
    (``override /group: option``, also through the options of its own group it includes), the values
    of each selected option (a later selection of a group replaces an earlier one), and its own values
    on top of those of the options it includes; values nested from the config root."""
    values, defaults, own_package = option_file(group, option)
    package = own_package if package is None else package
    choices, selected, own = {}, {}, {}
    for entry in defaults if "_self_" in defaults else [*defaults, "_self_"]:
        if entry == "_self_":
            own = merge(own, at(package, values))
        elif isinstance(entry, str):  # another option of the same group, e.g. trainer/cpu: [default]
            # else a plugin's (hydra/launcher/slurm: [submitit_slurm]) or a schema of rotlearn.config_schema
            # (data/kitti: [/schema/data/kitti@_here_]), not in conf/
            if (CONF / group / f"{entry}.yaml").exists():
                sub_choices, sub_selected, sub_own = selections(group, entry, package)
                choices.update(sub_choices)
                selected.update(sub_selected)
                own = merge(own, sub_own)
        else:
            ((key, choice),) = entry.items()
            assert key.startswith("override /"), f"{group}/{option}.yaml: unexpected defaults entry {entry}"
            other, _, where = key.removeprefix("override /").partition("@")
            choices[other] = choice
            selected.pop(other, None)
            if (CONF / other / f"{choice}.yaml").exists():  # else a plugin's (hydra/sweeper: optuna)
                where = where.removeprefix("_global_").removeprefix(".") if where else other.replace("/", ".")
                if option_file(other, choice)[2] == "":  # `# @package _global_` (model/cnn): the header places it
                    where = ""
                sub_choices, sub_selected, sub_own = selections(other, choice, where)
                choices.update(sub_choices)
                selected.update(sub_selected)
                selected[other] = sub_own
    return choices, selected, own


def expected_values(group: str, option: str) -> tuple[dict, dict[str, str]]:
    """``(values, choices)``: the values composing ``group=option`` sets and the options it selects in
    other groups. The selected groups come before the option in the primary defaults list (model before
    data, every group before experiment): the option's own values win."""
    choices, selected, own = selections(group, option)
    values = {}
    for sub in [*selected.values(), own]:
        values = merge(values, sub)
    return values, choices


def leaves(values: dict, path: tuple[str, ...] = ()):
    """``(key path, value)`` of every non-dict value (and of every empty dict)."""
    for key, value in values.items():
        if isinstance(value, dict) and value:
            yield from leaves(value, (*path, key))
        else:
            yield (*path, key), value


def lookup(container: dict, path: tuple[str, ...] | str):
    for key in path.split(".") if isinstance(path, str) else path:
        assert isinstance(container, dict) and key in container, f"{path} is not in the composed config"
        container = container[key]
    return container


def composed(overrides: list[str], config_name: str = "train") -> tuple[dict, dict]:
    """The composed config as plain containers, interpolations and ``???`` left unresolved, and Hydra's choices."""
    cfg = compose_config(overrides, config_name=config_name, return_hydra_config=True)
    return (OmegaConf.to_container(cfg, resolve=False, enum_to_str=True),
            OmegaConf.to_container(cfg.hydra.runtime.choices))


def test_groups_are_discovered_and_include_every_group_of_the_primary_configs():
    for name in ("train", "eval"):
        primary = [next(iter(e)) for e in OmegaConf.to_container(OmegaConf.load(CONF / f"{name}.yaml").defaults)
                   if isinstance(e, dict)]
        assert set(primary) <= set(GROUPS), name
    assert {"data", "model", "experiment", "hydra/launcher"} <= set(GROUPS) and len(ALL_OPTIONS) > 40


@pytest.mark.parametrize("group, option", ALL_OPTIONS, ids=[f"{g}={o}" for g, o in ALL_OPTIONS])
def test_every_option_of_every_group_composes_to_the_values_of_its_files(group, option):
    cfg, choices = composed([f"{group}={option}"])
    assert choices[group] == option
    values, selected = expected_values(group, option)  # empty for options that set nothing (logger=none)
    for path, value in leaves(values):
        if path[:3] == ("hydra", "sweeper", "params"):  # Hydra keeps sweep values as strings ("seed: 0" -> "0")
            value = str(value)
        assert lookup(cfg, path) == value, f"{'.'.join(path)}: {group}/{option}.yaml and its defaults give {value!r}"
    for other, choice in selected.items():
        assert choices[other] == choice, other
    node = cfg.get(group) if not group.startswith("hydra") else None  # (Hydra's launchers have a job name)
    if group in GROUP_REGISTRIES or isinstance(node, dict) and "name" in node:  # rep, data, loss, ood, logger, ...
        assert node["name"] == option


@pytest.mark.parametrize("group", sorted(GROUP_REGISTRIES))
def test_config_files_and_registry_names_are_the_same_set(group):
    assert options(group) == set(GROUP_REGISTRIES[group].names())
    for name in options(group):
        assert compose_config([f"{group}={name}"])[group].name == name


def test_every_data_option_is_image_or_point_data():
    assert IMAGE_INPUT | POINT_DATA == options("data") and not IMAGE_INPUT & POINT_DATA


@pytest.mark.parametrize("config_name", ["train", "eval"])
@pytest.mark.parametrize("data", sorted(options("data")))
def test_image_data_selects_the_cnn_and_point_data_the_pointnet(config_name, data):
    cfg, choices = composed([f"data={data}"], config_name)
    assert cfg["data"]["name"] == choices["data"] == data
    if data in IMAGE_INPUT:
        assert cfg["model"]["name"] == choices["model"] == "cnn"
        assert cfg["model"] == {"name": "cnn", "channels": [64, 128, 256, 512, 1024, 1024, 1024], "hidden": 512,
                                "init": "kaiming", "dropout": 0.0, "norm": "batch"}  # the paper's widths, batch norm
    elif config_name == "train":
        assert cfg["model"]["name"] == choices["model"] == "pointnet"
    else:  # eval.py: the network comes from the checkpoint
        assert cfg.get("model") is None
    if config_name == "eval":
        assert cfg["ckpt_path"] == "???"  # required on the command line


@pytest.mark.parametrize("config_name", ["train", "eval"])
@pytest.mark.parametrize("data", sorted(options("data")))
def test_data_read_from_disk_needs_its_root_on_the_command_line(config_name, data):
    cfg, _ = composed([f"data={data}"], config_name)
    if data == "synthetic":  # drawn in memory
        assert "root" not in cfg["data"]
    elif data == "symsol":  # rendered here unless data.root names the published release
        assert cfg["data"]["root"] is None
    elif data == "folder":  # a manifest CSV names the files
        assert "root" not in cfg["data"] and cfg["data"]["manifest"] == "???"
        assert compose_config([f"data={data}", "data.manifest=/x.csv"], config_name=config_name).data.manifest == "/x.csv"
    else:
        assert cfg["data"]["root"] == "???"  # required: composing leaves it missing, using it fails
        assert compose_config([f"data={data}", "data.root=/x"], config_name=config_name).data.root == "/x"


def test_default_config_is_A_on_synthetic():
    cfg = compose_config()
    assert (cfg.rep.name, cfg.data.name, cfg.model.name, cfg.loss.name) == ("A", "synthetic", "pointnet", "chordal")
    assert (cfg.ood.name, cfg.logger._target_) == ("none", "lightning.pytorch.loggers.TensorBoardLogger")


# ----------------------------------------------------------------------------------------------
# What the header comment of each option claims, written out by hand.
# ----------------------------------------------------------------------------------------------

PAPER_CNN = {"channels": [64, 128, 256, 512, 1024, 1024, 1024], "hidden": 512}


def swept(cfg: dict, key: str) -> list[str]:
    """The values a multirun sweeps ``key`` over (Hydra's comma-separated sweep syntax)."""
    return str(cfg["hydra"]["sweeper"]["params"][key]).split(",")


def split_seqs(cfg: dict, split: str) -> list[str]:
    return [part["seq"] for part in cfg["data"]["splits"][split]]


def experiment(name: str) -> dict:
    cfg, choices = composed([f"experiment={name}"])
    cfg["choices"] = choices
    return cfg


def without(values: dict, *keys: str) -> dict:
    """``values`` less ``keys``: what two configs must share beyond the keys one of them sets."""
    return {k: v for k, v in values.items() if k not in keys}


def check_belief_synthetic(c):
    assert c["choices"]["data"] == "synthetic" and c["rep"]["name"] == "A" and c["ood"]["name"] == "all"
    assert swept(c, "seed") == ["0", "1", "2"] and c["hydra"]["mode"] == "MULTIRUN"
    assert (c["rep"]["concentration"], c["loss"]["name"], c["loss"]["chordal_weight"]) == ("log", "nll", 30.0)
    assert (c["choices"]["scheduler"], c["optim"]["lr"], c["trainer"]["gradient_clip_val"]) == ("onecycle", 3e-3, 1.0)
    assert (c["calibrate"], c["trainer"]["max_epochs"]) == ("temperature", 100)
    assert c["data"]["sigma"] == [0.002, 0.2]  # log-uniform per problem
    assert (c["data"]["corrupt_fraction"], c["data"]["corrupt_sigma"]) == (0.5, 0.5)  # second half: noise 0.5



def belief_recipe_differences(c: dict, base: str = "belief_synthetic") -> dict:
    """The settings of a belief_synthetic_<belief> recipe that differ from ``base``'s (the data, schedule,
    clipping, budget, calibration, OOD methods and seeds must be the same: asserted)."""
    b = experiment(base)
    shared = ("data", "scheduler", "trainer", "calibrate", "ood", "seed")
    assert {k: c[k] for k in shared} == {k: b[k] for k in shared}
    assert c["hydra"]["sweeper"]["params"] == b["hydra"]["sweeper"]["params"] and c["hydra"]["mode"] == "MULTIRUN"
    return {"rep": c["rep"]["name"], "concentration": c["rep"]["concentration"], "loss": c["loss"]["name"],
            "chordal_weight": c["loss"]["chordal_weight"], "lr": c["optim"]["lr"]}


def check_belief_synthetic_fisher(c):
    """The matrix Fisher on belief_synthetic: linear outputs, nll alone, lr 1e-2 (the study's fisher row)."""
    assert belief_recipe_differences(c) == {"rep": "fisher", "concentration": "linear", "loss": "nll",
                                            "chordal_weight": 0.0, "lr": 1e-2}


def check_belief_synthetic_laplace(c):
    """Rotation Laplace as the matrix Fisher's recipe: linear outputs, nll alone, lr 1e-2 (chosen on validation)."""
    assert belief_recipe_differences(c) == {"rep": "laplace", "concentration": "linear", "loss": "nll",
                                            "chordal_weight": 0.0, "lr": 1e-2}


def check_belief_synthetic_A_laplace(c):
    """A_laplace with A's recipe: log concentration, nll + 30 chordal, lr 3e-3 (chosen on validation)."""
    assert belief_recipe_differences(c) == {"rep": "A_laplace", "concentration": "log", "loss": "nll",
                                            "chordal_weight": 30.0, "lr": 3e-3}


def check_belief_synthetic_ipdf(c):
    """Implicit-PDF on belief_synthetic's data, budget (100 epochs), schedule, clipping, calibration, OOD methods
    and seeds; its own: 256 training queries, evaluation grid level 3, validation every 10 epochs, nll, lr 1e-3."""
    b = experiment("belief_synthetic")
    assert {k: c[k] for k in ("data", "scheduler", "calibrate", "ood", "seed")} == \
        {k: b[k] for k in ("data", "scheduler", "calibrate", "ood", "seed")}
    assert c["hydra"]["sweeper"]["params"] == b["hydra"]["sweeper"]["params"] and c["hydra"]["mode"] == "MULTIRUN"
    assert without(c["trainer"], "max_epochs", "check_val_every_n_epoch") == \
        without(b["trainer"], "max_epochs", "check_val_every_n_epoch")
    assert (c["trainer"]["max_epochs"], c["trainer"]["check_val_every_n_epoch"]) == (b["trainer"]["max_epochs"], 10) == (100, 10)
    assert (c["rep"]["name"], c["rep"]["train_queries"], c["rep"]["eval_grid"]) == ("ipdf", 256, 3)
    assert (c["loss"]["name"], c["loss"]["chordal_weight"], c["optim"]["lr"]) == ("nll", 0.0, 1e-3)

def check_kitti_demo(c):
    assert c["choices"]["data"] == "kitti" and c["model"]["name"] == "cnn"
    assert (c["data"]["image_size"], c["data"]["test_seq"], c["data"]["train_seqs"]) == (64, "00", None)
    assert c["data"]["root"] == "demo_data/kitti" and c["trainer"]["max_epochs"] == 10
    assert (c["data"]["mean"], c["data"]["std"]) == (0.45, 0.25)
    narrow = c["model"]  # the paper's 7 conv units + 2 linear layers, narrower
    assert len(narrow["channels"]) == len(PAPER_CNN["channels"])
    assert all(n < p for n, p in zip(narrow["channels"], PAPER_CNN["channels"])) and narrow["hidden"] < 512


def check_belief_kitti_demo(c):
    """kitti_demo's network, data and training with the A setting chosen on validation; validation on held-out sequence 10."""
    demo = experiment("kitti_demo")
    assert c["model"] == demo["model"] and c["trainer"] == demo["trainer"]
    assert without(c["optim"], "lr") == without(demo["optim"], "lr")
    assert without(c["data"], "val_seq", "corrupt_fraction") == without(demo["data"], "val_seq", "corrupt_fraction")
    assert (c["data"]["val_seq"], c["data"]["test_seq"], c["data"]["corrupt_fraction"]) == ("10", "00", 0.5)
    assert c["rep"]["name"] == "A" and c["ood"]["name"] == "dt" and c["calibrate"] == "temperature"
    assert (c["rep"]["concentration"], c["loss"]["name"], c["loss"]["chordal_weight"]) == ("linear", "nll", 0.0)
    assert (c["optim"]["lr"], demo["optim"]["lr"]) == (2e-3, 1e-3)


def check_belief_kitti_demo_ipdf(c):
    """Implicit-PDF on belief_kitti_demo's network, data, training, validation and test splits, calibration and DT;
    its own: 256 training queries, grid level 3, nll alone, lr 1e-3 (chosen on validation), DT fitted on 2,000 pairs."""
    b = experiment("belief_kitti_demo")
    assert c["model"] == b["model"] and c["trainer"] == b["trainer"] and c["ood"] == b["ood"]
    assert (c["calibrate"], c["choices"]["data"]) == (b["calibrate"], b["choices"]["data"])
    assert without(c["data"], "ood_fit_pairs") == without(b["data"], "ood_fit_pairs")
    assert (c["data"]["ood_fit_pairs"], b["data"]["ood_fit_pairs"]) == (2000, None)
    assert (c["rep"]["name"], c["rep"]["train_queries"], c["rep"]["eval_grid"]) == ("ipdf", 256, 3)
    assert (c["loss"]["name"], c["loss"]["chordal_weight"], c["optim"]["lr"]) == ("nll", 0.0, 1e-3)
    assert without(c["optim"], "lr") == without(b["optim"], "lr")


def check_kitti_uncertainty(c):
    """belief_kitti_demo's network and training; thresholds fitted on validation sequence 10 (another scene);
    the recommended score any(dt, swap) at q = 0.85 beside every alternative, the autoencoder left out."""
    belief = experiment("belief_kitti_demo")
    assert c["model"] == belief["model"] and c["trainer"] == belief["trainer"] and c["optim"] == belief["optim"]
    assert (c["rep"]["name"], c["rep"]["concentration"], c["loss"]["name"], c["loss"]["chordal_weight"]) == \
        ("A", "linear", "nll", 0.0)
    assert (c["data"]["val_seq"], c["data"]["test_seq"], c["data"]["ood_fit_split"], c["data"]["corrupt_fraction"]) == \
        ("10", "00", "val", 0.5)
    assert c["data"]["root"] == "demo_pano/motorcycle/kitti" and c["calibrate"] == "temperature"
    assert c["ood"]["name"] == "all" and c["ood"]["methods"] == ["any", "dt", "entropy", "dt_band", "sharpness", "swap"]
    assert (c["ood"]["any"]["methods"], c["ood"]["any"]["q"], c["ood"]["dt"]["q"]) == (["dt", "swap"], 0.85, 0.75)


def check_mav_uncertainty(c):
    """kitti_uncertainty's recipe (rep, loss, lr, scores, fitting on validation) on mav_demo's network, whole flights as splits."""
    kitti, demo = experiment("kitti_uncertainty"), experiment("mav_demo")
    assert c["choices"]["data"] == "mav" and c["model"] == demo["model"] and c["trainer"] == demo["trainer"]
    for key in ("rep", "loss", "optim", "ood", "calibrate"):
        assert c[key] == kitti[key], key
    assert c["data"]["splits"] == {"train": [{"seq": "outdoor_01"}], "val": [{"seq": "indoor_01"}],
                                   "test": [{"seq": "transition_01"}]}
    assert (c["data"]["train_split"], c["data"]["val_split"], c["data"]["test_splits"]) == ("train", "val", ["test"])
    assert (c["data"]["ood_fit_split"], c["data"]["corrupt_fraction"], c["data"]["image_size"]) == ("val", 0.5, 64)


def check_kitti_table1(c):
    assert c["choices"]["data"] == "kitti" and c["model"]["name"] == "cnn" and c["hydra"]["mode"] == "MULTIRUN"
    assert swept(c, "data.test_seq") == ['"00"', '"02"', '"05"'] and swept(c, "rep") == ["quat", "6D", "A"]
    assert c["data"]["train_seqs"] is None  # the other sequences
    assert (c["trainer"]["max_epochs"], c["optim"]["lr"]) == (50, 5e-4)
    assert c["ood"]["name"] == "all" and (c["ood"]["dt"]["q"], c["ood"]["ae"]["q"]) == (0.75, 1.0)
    assert c["data"]["corrupt_fraction"] == 0.5


def check_kitti_table1_demo(c):
    demo = experiment("kitti_demo")
    assert c["model"] == demo["model"] and c["trainer"]["max_epochs"] == demo["trainer"]["max_epochs"]
    assert without(c["data"], "corrupt_fraction") == without(demo["data"], "corrupt_fraction")
    assert c["data"]["test_seq"] == "00" and swept(c, "rep") == ["quat", "6D", "A"]
    assert c["ood"]["name"] == "all" and c["data"]["corrupt_fraction"] == 0.5
    assert c["ood"]["ae"]["epochs"] == 3 and c["ood"]["ae"]["share_dir"].startswith("${hydra:sweep.dir}")


def check_mav_demo(c):
    assert c["choices"]["data"] == "mav" and c["ood"]["name"] == "dt" and c["data"]["image_size"] == 64
    assert c["data"]["splits"]["train"] == [{"seq": "outdoor_01", "frames": [0, 500]}]
    assert c["data"]["splits"]["test_outdoor"] == [{"seq": "outdoor_01", "frames": [500, None]}]
    assert split_seqs(c, "test_outdoor_indoor") == ["outdoor_01", "indoor_01"]
    assert split_seqs(c, "test_outdoor_indoor_transition") == ["outdoor_01", "indoor_01", "transition_01"]
    assert c["data"]["test_splits"] == ["test_outdoor", "test_outdoor_indoor", "test_outdoor_indoor_transition"]
    assert c["model"] == experiment("kitti_demo")["model"]  # the narrow CNN of kitti_demo


def check_mav_fig8(c):
    assert c["choices"]["data"] == "mav" and c["model"]["name"] == "cnn" and c["hydra"]["mode"] == "MULTIRUN"
    assert {k: c["model"][k] for k in PAPER_CNN} == PAPER_CNN
    assert (c["trainer"]["max_epochs"], c["optim"]["lr"]) == (25, 1e-4)
    assert c["data"]["image_size"] == 224 and c["data"]["resize"] in (None, 256)  # null: round(224 * 256 / 224)
    assert (c["data"]["mean"], c["data"]["std"]) == (0.45, 0.25)
    assert {s["seq"] for s in c["data"]["splits"]["train"]} == {"outdoor_01"}
    assert split_seqs(c, "test_outdoor") == ["outdoor_01"]
    assert split_seqs(c, "test_outdoor_indoor") == ["outdoor_01", "indoor_01"]
    assert split_seqs(c, "test_outdoor_indoor_transition") == ["outdoor_01", "indoor_01", "transition_01"]
    assert swept(c, "rep") == ["6D", "A"] and c["ood"]["name"] == "all"
    assert (c["ood"]["dt"]["q"], c["ood"]["ae"]["q"]) == (0.5, 1.0)
    assert c["ood"]["ae"]["share_dir"].startswith("${hydra:sweep.dir}")  # one autoencoder for both


def check_mav_fig8_demo(c):
    demo = experiment("mav_demo")
    assert c["data"] == demo["data"] and c["model"] == demo["model"]
    assert c["trainer"]["max_epochs"] == demo["trainer"]["max_epochs"] == 15
    assert swept(c, "rep") == ["6D", "A"] and c["ood"]["name"] == "all"
    assert (c["ood"]["dt"]["q"], c["ood"]["ae"]["q"], c["ood"]["ae"]["epochs"]) == (0.5, 1.0, 5)
    assert c["ood"]["ae"]["share_dir"].startswith("${hydra:sweep.dir}")


def check_shapenet_fig5(c):
    assert c["choices"]["data"] == "shapenet" and c["model"]["name"] == "pointnet"
    assert swept(c, "rep") == ["quat", "6D", "A", "svd9"] and swept(c, "seed") == ["range(10)"]
    assert c["optim"]["lr_range"] == [1e-4, 1e-3]
    assert (c["trainer"]["max_epochs"], c["data"]["batches_per_epoch"]) == (150, 200)
    assert (c["data"]["rotations_per_batch"], c["data"]["test_rotations"]) == (10, 100)
    assert c["data"]["n_points"] is None  # the first half of each cloud's points
    assert c["data"]["val_source"] == "test"  # every training cloud trained on, as the authors


def check_shapenet_recipe(c):
    assert c["choices"]["data"] == "shapenet" and c["hydra"]["mode"] != "MULTIRUN"  # one run per call
    assert (c["trainer"]["max_epochs"], c["data"]["batches_per_epoch"], c["data"]["rotations_per_batch"]) == (150, 200, 10)
    assert (c["data"]["test_rotations"], c["data"]["n_points"], c["data"]["val_source"]) == (100, None, "test")
    assert c["choices"]["scheduler"] == "onecycle" and c["optim"]["lr"] == 1e-2 and c["optim"]["lr_range"] is None
    assert c["trainer"]["gradient_clip_val"] == 1.0


def check_wahba_fig3(c):
    assert c["choices"]["data"] == "synthetic" and c["hydra"]["mode"] == "MULTIRUN"
    assert c["hydra"]["sweeper"]["params"] == {"rep": "quat,6D,A", "seed": "range(25)"}
    assert c["optim"]["lr_range"] == [1e-4, 1e-3] and c["trainer"]["max_epochs"] == 250
    assert c["data"]["phi_max"] == 180


def check_wahba_fig4(c):
    assert c["choices"]["data"] == "synthetic" and c["hydra"]["mode"] == "MULTIRUN"
    assert swept(c, "data.phi_max") == ["10", "100", "180"] and swept(c, "rep") == ["quat", "6D", "A"]
    assert (c["trainer"]["max_epochs"], c["optim"]["lr"], c["optim"]["lr_range"]) == (100, 5e-4, None)


def check_wahba_paper(c):
    assert c["choices"]["data"] == "synthetic" and c["hydra"]["mode"] == "MULTIRUN"
    assert (c["data"]["phi_max"], c["data"]["sigma"]) == (180, 0.01)
    assert (c["trainer"]["max_epochs"], c["optim"]["lr"], c["optim"]["lr_range"]) == (250, 5e-4, None)
    assert c["hydra"]["sweeper"]["params"] == {"rep": "quat,6D,A"}  # one run per representation


def check_wahba_recipe(c):
    assert c["choices"]["data"] == "synthetic" and c["hydra"]["mode"] != "MULTIRUN"  # one run per call
    assert (c["data"]["phi_max"], c["data"]["sigma"], c["data"]["batches_per_epoch"]) == (180, 0.01, 5)
    assert (c["data"]["rotations_per_batch"], c["data"]["matches_per_rotation"]) == (100, 100)
    assert c["choices"]["scheduler"] == "onecycle" and c["optim"]["lr"] == 1e-2
    assert (c["trainer"]["max_epochs"], c["trainer"]["gradient_clip_val"]) == (250, 1.0)


def check_belief_shapenet(c):
    recipe = experiment("shapenet_recipe")
    assert c["choices"]["data"] == "shapenet" and c["rep"]["name"] == "A" and c["ood"]["name"] == "all"
    assert {k: c["data"][k] for k in ("n_points", "rotations_per_batch", "batches_per_epoch", "test_rotations")} == \
        {k: recipe["data"][k] for k in ("n_points", "rotations_per_batch", "batches_per_epoch", "test_rotations")}
    assert (c["rep"]["concentration"], c["loss"]["name"], c["loss"]["chordal_weight"]) == ("log", "nll", 30.0)
    assert (c["choices"]["scheduler"], c["optim"]["lr"], c["trainer"]["gradient_clip_val"]) == ("onecycle", 3e-3, 1.0)
    assert (c["calibrate"], c["data"]["val_source"], c["data"]["corrupt_fraction"]) == ("temperature", "train", 0.5)
    assert c["trainer"]["max_epochs"] == 150 and c["hydra"]["mode"] != "MULTIRUN"


def check_belief_shapenet_ipdf(c):
    """Implicit-PDF on belief_shapenet's data, protocol, schedule, clipping, calibration and OOD methods; its own:
    256 training queries, evaluation grid level 3, nll alone, peak lr 1e-3 (belief_synthetic_ipdf's)."""
    b = experiment("belief_shapenet")
    for key in ("data", "scheduler", "trainer", "calibrate", "ood", "seed"):
        assert c[key] == b[key], key
    assert c["choices"]["scheduler"] == b["choices"]["scheduler"] == "onecycle"
    assert (c["rep"]["name"], c["rep"]["train_queries"], c["rep"]["eval_grid"]) == ("ipdf", 256, 3)
    assert (c["loss"]["name"], c["loss"]["chordal_weight"], c["optim"]["lr"]) == ("nll", 0.0, 1e-3)
    assert without(c["optim"], "lr") == without(b["optim"], "lr")


IMAGE_SHIFTS = ["erase", "noise", "blur", "brightness", "contrast", "jpeg", "occlusion", "swap"]


def shift_experiment_claims(c, members: str | None, data: str, corruptions: list, rule: str):
    assert swept(c, "seed") == ["0", "1", "2"] and c["hydra"]["mode"] == "MULTIRUN"
    assert c["choices"]["data"] == data
    if members is not None:
        assert {k: v for k, v in c["model"].items()} == experiment(members)["model"]
    study = c["hydra"]["callbacks"]["shift_study"]
    assert study["corruptions"] == [*corruptions, corruptions] and study["severities"] == [1, 3, 5]
    assert (study["corrupt_fraction"], study["ood"]) == (0.5, "all")
    assert f"ood.any.methods={rule}" in study["overrides"]


def check_shift_kitti_demo(c):
    shift_experiment_claims(c, "kitti_demo", "kitti", IMAGE_SHIFTS, "[dt,sharpness,ensemble]")
    assert {k: v for k, v in c["data"].items()} == experiment("kitti_demo")["data"]
    assert "data.ood_fit_pairs=4000" in c["hydra"]["callbacks"]["shift_study"]["overrides"]


def check_shift_mav_demo(c):
    """mav_demo's recipe (network, scaling, rate, epochs), trained on outdoor_01's first 400 frames, tested on the rest."""
    shift_experiment_claims(c, None, "mav", IMAGE_SHIFTS, "[dt,sharpness,ensemble]")
    demo = experiment("mav_demo")
    assert c["model"] == demo["model"] and c["optim"] == demo["optim"] and c["trainer"] == demo["trainer"]
    for key in ("root", "image_size", "batch_size", "reverse_pairs", "mean", "std"):
        assert c["data"][key] == demo["data"][key], key
    assert c["data"]["splits"] == {"train": [{"seq": "outdoor_01", "frames": [0, 400]}],
                                   "test_outdoor": [{"seq": "outdoor_01", "frames": [400, None]}]}
    assert c["data"]["test_splits"] == ["test_outdoor"] and c["data"]["val_split"] == "test_outdoor"


def check_shift_shapenet(c):
    shift_experiment_claims(c, "shapenet_recipe", "shapenet", ["noise", "outliers", "dropout", "partial"], "[dt,ensemble]")
    assert c["data"]["val_source"] == "train" and c["optim"]["lr"] == experiment("shapenet_recipe")["optim"]["lr"]


def symsol_claims(c, task: str, input_: str) -> None:
    """The SYMSOL study's shared settings: SYMSOL I rendered here, 2,000 / 200 / 200 per shape, A_mix (k 24) + nll."""
    assert (c["choices"]["data"], c["task_name"], c["data"]["input"], c["data"]["image_size"]) == ("symsol", task, input_, 64)
    assert c["data"]["shapes"] == ["tet", "cube", "icosa", "cone", "cyl"] and c["data"]["root"] is None
    assert (c["data"]["n_train"], c["data"]["n_val"], c["data"]["n_test"]) == (2000, 200, 200)
    assert (c["rep"]["name"], c["rep"]["k"], c["loss"]["name"]) == ("A_mix", 24, "nll")
    assert c["trainer"]["max_epochs"] == 20 and c["choices"]["logger"] == "csv"


def check_symsol_points(c):
    """Depth-camera points (256) into a narrow PointNet."""
    symsol_claims(c, "symsol_points", "points")
    assert c["data"]["n_points"] == 256 and c["model"]["name"] == "pointnet"
    assert (c["model"]["point_channels"], c["model"]["head_channels"]) == ([64, 128, 256], [256, 128])


def check_symsol_images(c):
    """64 px renders into kitti_demo's narrow CNN."""
    symsol_claims(c, "symsol_images", "image")
    assert c["model"]["name"] == "cnn" and c["model"]["channels"] == [16, 32, 64, 128, 128, 128, 128]
    assert c["model"]["hidden"] == 128


EXPERIMENT_CLAIMS = {name.removeprefix("check_"): check for name, check in globals().items()
                     if name.startswith("check_")}


def test_every_experiment_has_its_claims_written_out():
    assert set(EXPERIMENT_CLAIMS) == options("experiment")


@pytest.mark.parametrize("name", sorted(options("experiment")))
def test_experiment_sets_what_its_header_claims(name):
    EXPERIMENT_CLAIMS[name](experiment(name))


@pytest.mark.parametrize("option, claims", [
    ("fast", {"trainer.fast_dev_run": True, "trainer.enable_progress_bar": False}),
    ("overfit", {"trainer.overfit_batches": 1, "trainer.max_epochs": 50}),
    ("profile", {"trainer.max_epochs": 3, "trainer.profiler": "simple"}),
])
def test_debug_options_set_what_they_claim(option, claims):
    cfg, choices = composed([f"debug={option}"])
    for key, value in claims.items():
        assert lookup(cfg, key) == value, key
    assert ("_target_" in cfg["logger"]) == (option != "fast")  # fast: no logger


@pytest.mark.parametrize("option, claims", [
    ("cpu", {"accelerator": "cpu", "devices": 1, "strategy": "auto"}),
    ("gpu", {"accelerator": "gpu", "devices": 1, "strategy": "auto"}),
    ("ddp", {"accelerator": "gpu", "devices": -1, "strategy": "ddp", "sync_batchnorm": True}),
    ("ddp_cpu", {"accelerator": "cpu", "devices": 2, "strategy": "ddp"}),
])
def test_trainer_options_set_what_they_claim_on_top_of_every_trainer_argument(option, claims):
    default = compose_config().trainer
    trainer = compose_config([f"trainer={option}"]).trainer
    assert set(trainer) == set(default)
    for key, value in claims.items():
        assert trainer[key] == value, key


def test_logger_none_builds_no_logger():
    assert "_target_" not in compose_config(["logger=none"]).logger


def test_experiments_express_the_papers_studies():
    fig3 = compose_config(["experiment=wahba_fig3"], return_hydra_config=True)
    fig4 = compose_config(["experiment=wahba_fig4"], return_hydra_config=True)
    assert fig3.hydra.sweeper.params == {"rep": "quat,6D,A", "seed": "range(25)"}
    assert list(fig3.optim.lr_range) == [1e-4, 1e-3] and fig3.trainer.max_epochs == 250 and fig3.data.phi_max == 180
    assert fig4.hydra.sweeper.params["data.phi_max"] == "10,100,180"


def test_unknown_option_lists_the_available_ones():
    with pytest.raises(ConfigCompositionException, match="Could not find 'rep/B'"):
        compose_config(["rep=B"])


def test_misspelt_key_is_rejected():
    with pytest.raises((ConfigCompositionException, ConfigKeyError, ConfigAttributeError), match="lrr"):
        compose_config(["optim.lrr=1e-3"])
    with pytest.raises(ConfigCompositionException, match="limit_train_batchs"):
        compose_config(["trainer.limit_train_batchs=2"])


def test_every_trainer_argument_is_overridable():
    cfg = compose_config(["trainer.limit_train_batches=3", "trainer.gradient_clip_val=1.0", "trainer.devices=1"])
    assert cfg.trainer.limit_train_batches == 3 and cfg.trainer.gradient_clip_val == 1.0


@pytest.mark.parametrize(
    "override, message",
    [
        ("data.sigma=-0.1", "data.sigma must be in \\[0.0, inf\\], got -0.1"),
        ("data.phi_max=0", "data.phi_max must be in \\(0.0, 180.0\\], got 0"),
        ("data.phi_max=181", "data.phi_max must be in \\(0.0, 180.0\\], got 181"),
        ("data.rotations_per_batch=0", "data.rotations_per_batch must be a positive integer, got 0"),
        ("data.matches_per_rotation=-5", "data.matches_per_rotation must be a positive integer, got -5"),
        ("optim.lr=0", "optim.lr must be > 0, got 0"),
        ("optim.lr=-1e-3", "optim.lr must be > 0"),
        ("optim.lr_range=[1e-3,1e-4]", "optim.lr_range must be \\[lo, hi\\]"),
        ("optim._target_=torch.optim.Adamm", "optim._target_: torch.optim.Adamm is not importable"),
        ("rep.solver=qr", "rep.solver='qr' is not valid"),
        ("seed=-1", "seed must be a non-negative integer"),
    ],
)
def test_invalid_values_fail_before_training_naming_the_key(cfg_factory, override, message):
    cfg = cfg_factory([override])
    with pytest.raises(ValueError, match=message):
        train(cfg)
    assert not (Path(cfg.paths.output_dir) / "checkpoints").exists()


def test_command_line_bad_value_exits_with_the_message(tmp_path):
    proc = run_script("train.py", "data.sigma=-1", f"hydra.run.dir={tmp_path}", timeout=120)
    assert proc.returncode != 0
    assert "data.sigma must be in [0.0, inf], got -1" in proc.stderr


def test_registry_entry_rejects_an_option_it_does_not_take():
    """An option that reaches a registry entry it does not belong to (e.g. from an experiment file) is named."""
    from rotlearn.ood import OOD_METHODS
    from rotlearn.representations import REPRESENTATIONS

    with pytest.raises(TypeError, match=r"OOD method 'dt' has no option 'ae'; its options: none"):
        OOD_METHODS.build("dt", ae={"epochs": 3})
    with pytest.raises(TypeError, match=r"representation 'A' has no option 'solvr'; its options: solver, gap_eps_rel"):
        REPRESENTATIONS.build("A", solvr="eigh")
    assert REPRESENTATIONS.build("A", solver="eigh").solver == "eigh"


@pytest.mark.parametrize("name, row", [
    ("belief_synthetic", ["rep.concentration=linear", "loss=chordal", "~loss.chordal_weight", "optim.lr=1e-2"]),
    ("belief_synthetic", ["rep=fisher", "rep.concentration=linear", "loss.chordal_weight=0", "optim.lr=1e-2"]),
    ("belief_synthetic", ["rep=6D", "~rep.concentration", "loss=chordal", "~loss.chordal_weight", "optim.lr=1e-2",
                          "calibrate=none"]),
    ("belief_kitti_demo", ["loss=chordal", "~loss.chordal_weight", "optim.lr=1e-3"]),
    ("belief_kitti_demo", ["rep.concentration=log", "loss.chordal_weight=30", "optim.lr=1e-3"]),
    ("belief_kitti_demo", ["rep=fisher"]),
    ("belief_kitti_demo", ["rep=6D", "~rep.concentration", "loss=chordal", "~loss.chordal_weight", "optim.lr=1e-3",
                           "calibrate=none"]),
])
def test_belief_study_rows_compose_as_the_experiment_header_says(name, row):
    cfg = compose_config([f"experiment={name}", *row])
    assert cfg.rep.name == next((o.split("=")[1] for o in row if o.startswith("rep=")), "A")
    assert "chordal_weight" not in cfg.loss or cfg.loss.name == "nll"


#: What the image experiments pin against rotlearn's recipe defaults of data=kitti / data=mav (model.norm=batch,
#: mean 0.45, std 0.25, lr 2e-3): the paper's CNN (no normalisation layers), inputs and rates; the demos'
#: narrow CNN keeps the paper's units.
PAPER_IMAGE_SETTINGS = {
    "kitti_table1": {"model.norm": "none", "model.dropout": 0.0, "data.mean": 0.0, "data.std": 1.0, "optim.lr": 5e-4},
    "mav_fig8": {"model.norm": "none", "model.dropout": 0.0, "data.mean": 0.45, "data.std": 0.25, "optim.lr": 1e-4},
    "kitti_demo": {"model.norm": "none", "data.mean": 0.45, "data.std": 0.25, "optim.lr": 1e-3},
    "kitti_table1_demo": {"model.norm": "none", "data.mean": 0.45, "data.std": 0.25, "optim.lr": 1e-3},
    "mav_demo": {"model.norm": "none", "data.mean": 0.45, "data.std": 0.25, "optim.lr": 1e-3},
    "mav_fig8_demo": {"model.norm": "none", "data.mean": 0.45, "data.std": 0.25, "optim.lr": 1e-3},
}


@pytest.mark.parametrize("data", sorted(IMAGE_DATA))
def test_image_data_defaults_are_rotlearns_recipe(data):
    cfg, choices = composed([f"data={data}"])
    assert (cfg["model"]["norm"], cfg["data"]["mean"], cfg["data"]["std"]) == ("batch", 0.45, 0.25)
    assert cfg["optim"]["lr"] == 2e-3 and choices["scheduler"] == "none"
    synthetic, _ = composed([])
    assert synthetic["optim"]["lr"] == 5e-4  # the point-cloud data keep the paper's rate


@pytest.mark.parametrize("name", sorted(PAPER_IMAGE_SETTINGS))
def test_image_experiments_pin_the_papers_cnn_inputs_and_rate(name):
    c = experiment(name)
    assert {key: lookup(c, key) for key in PAPER_IMAGE_SETTINGS[name]} == PAPER_IMAGE_SETTINGS[name]
    assert c["choices"]["scheduler"] == "none"
