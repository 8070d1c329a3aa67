"""Command-line overrides of keys that do not exist are rejected before any work, with the valid keys.

Hydra's struct mode already refuses ``optim.lrr=1e-3`` but does not say what the valid keys are.
:func:`check_cli_overrides` composes the config the overrides select (their config-group choices,
the first choice of a sweep) and checks every ``key=value`` override against it; an unknown key
raises :class:`UnknownKeyError` naming the override, the closest valid keys and all valid keys of
its parent node. Anything it cannot judge (a bad group option, ``+key=...`` additions, ``hydra.*``
keys) is left to Hydra's own checks.
"""
from __future__ import annotations

import difflib
from pathlib import Path

from omegaconf import DictConfig

import rotlearn.config_schema  # noqa: F401  (the configs compose with the schema registered, as train.py's)
from rotlearn.errors import UnknownNameError


class UnknownKeyError(UnknownNameError):
    """An override names a config key that does not exist (the message lists the valid keys)."""


def valid_keys_message(cfg: DictConfig, key: str) -> str | None:
    """None if ``key`` (dotted) exists in ``cfg``; else why not, with the valid keys where it fails."""
    node, path = cfg, []
    for part in key.split("."):
        if not isinstance(node, DictConfig):
            return None  # inside a list or a value: not a question of key names
        keys = [str(k) for k in node.keys()]
        if part not in keys:
            where = ".".join(path) or "the top level"
            prefix = ".".join(path) + "." if path else ""
            close = difflib.get_close_matches(part, keys, n=3, cutoff=0.6)
            hint = f" Did you mean {' or '.join(repr(prefix + c) for c in close)}?" if close else ""
            return (f"unknown config key {key!r}: {where} has no key {part!r}.{hint}\n"
                    f"Valid keys of {where}: {', '.join(sorted(keys))}.\n"
                    f"(To add a new key on purpose, write +{key}=...)")
        child = node._get_node(part)
        node = child if isinstance(child, DictConfig) else None
        path.append(part)
    return None


def check_cli_overrides(argv: list[str], config_dir: str | Path, config_name: str) -> None:
    """Raise :class:`UnknownKeyError` if a ``key=value`` override in ``argv`` names no config key."""
    from hydra import compose, initialize_config_dir
    from hydra._internal.utils import get_args_parser
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.core.override_parser.types import OverrideType

    try:
        args = get_args_parser().parse_args(argv)
    except SystemExit:  # Hydra reports malformed command lines itself
        return
    if args.help or args.hydra_help or args.shell_completion or args.info:
        return
    try:
        overrides = OverridesParser.create().parse_overrides(args.overrides)
    except Exception:  # a syntax error: Hydra's message is the right one
        return
    config_dir = Path(args.config_dir or config_dir)
    to_compose, to_check = [], []
    for o in overrides:
        key = o.key_or_group
        if key.startswith("hydra") or o.package is not None:
            continue
        if o.type != OverrideType.CHANGE or (config_dir / key).is_dir():
            if o.is_sweep_override():  # compose one point of the sweep: its first choice
                first = next(iter(o.sweep_string_iterator()), None)
                if first is None:
                    continue
                to_compose.append(f"{o.get_key_element()}={first}")
            else:
                to_compose.append(o.input_line)
        else:
            to_check.append(o)
    if not to_check:
        return
    try:
        with initialize_config_dir(config_dir=str(config_dir.resolve()), version_base="1.3"):
            cfg = compose(config_name=args.config_name or config_name, overrides=to_compose)
    except Exception:  # e.g. an unknown group option: Hydra reports it with its options listed
        return
    for o in to_check:
        message = valid_keys_message(cfg, o.key_or_group)
        if message:
            raise UnknownKeyError(f"{message}\nin the override {o.input_line!r}")
