"""YAML configuration: finding the config/ directory and turning YAML mappings into typed dataclasses.

Config files live in `config/` next to the repository and are installed with the package (ament share directory
`share/seeme_ros/config`). `find_config(name)` resolves `"model/default"` (or `"model/default.yaml"`, or a path) to a
file; `load_dataclass(cls, mapping)` builds a (nested) dataclass and rejects unknown or missing keys with a message
that names the offending key, so a typo in a YAML file never silently falls back to a default.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import types
import typing
from pathlib import Path

import yaml

PACKAGE = "seeme_ros"
ENV_CONFIG_DIR = "SEEME_CONFIG_DIR"


class ConfigError(ValueError):
    """A configuration file or mapping is malformed (unknown key, missing key, wrong type, file not found)."""


def config_dirs() -> list[Path]:
    """Directories searched for config files, in order: $SEEME_CONFIG_DIR, the repository's config/, the installed share
    directory (ament index when available, else <prefix>/share/seeme_ros/config)."""
    dirs: list[Path] = []
    env = os.environ.get(ENV_CONFIG_DIR)
    if env:
        dirs.append(Path(env))
    dirs.append(Path(__file__).resolve().parent.parent / "config")
    try:  # a full ROS install
        from ament_index_python.packages import get_package_share_directory

        dirs.append(Path(get_package_share_directory(PACKAGE)) / "config")
    except Exception:  # noqa: BLE001 - ament_index missing or package not registered
        pass
    dirs.append(Path(sys.prefix) / "share" / PACKAGE / "config")
    unique: list[Path] = []
    for d in dirs:
        if d not in unique:
            unique.append(d)
    return unique


def find_config(name: str | os.PathLike) -> Path:
    """Resolve a config name ("model/default", "train/vae.yaml") or an explicit path to an existing file."""
    p = Path(name)
    if p.is_file():
        return p
    rel = p if p.suffix in (".yaml", ".yml") else p.with_suffix(".yaml")
    searched = config_dirs()
    for d in searched:
        cand = d / rel
        if cand.is_file():
            return cand
    raise ConfigError(f"config {str(name)!r} not found; looked for {rel} in: " + ", ".join(str(d) for d in searched))


def load_yaml(name: str | os.PathLike) -> dict:
    path = find_config(name)
    with open(path, encoding="utf-8") as f:
        data = yaml.safe_load(f)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping, got {type(data).__name__}")
    return data


def _convert(tp, value, where: str):
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping for {tp.__name__}, got {type(value).__name__}")
        return load_dataclass(tp, value, where)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(a, value, where)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(f"{where}: value {value!r} does not match {tp}: " + "; ".join(errors))
    if origin in (list, tuple):
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: expected a list, got {type(value).__name__}")
        (arg, *_) = typing.get_args(tp) or (typing.Any,)
        items = [_convert(arg, v, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is typing.Literal:
        if value not in typing.get_args(tp):
            raise ConfigError(f"{where}: {value!r} is not one of {typing.get_args(tp)}")
        return value
    if tp is typing.Any:
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true/false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{where}: unsupported field type {tp}")


def load_dataclass(cls, mapping: dict, where: str = ""):
    """Build dataclass `cls` from `mapping`; unknown keys, missing required keys and wrong types raise ConfigError."""
    where = where or cls.__name__
    if not isinstance(mapping, dict):
        raise ConfigError(f"{where}: expected a mapping, got {type(mapping).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(mapping) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(fields)}")
    kwargs = {}
    for name, f in fields.items():
        if name in mapping:
            kwargs[name] = _convert(hints[name], mapping[name], f"{where}.{name}")
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{where}: missing required key {name!r}")
    return cls(**kwargs)


def to_dict(obj) -> dict:
    """Dataclass -> plain dict (tuples become lists) suitable for YAML/JSON."""

    def plain(v):
        if isinstance(v, tuple | list):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v

    return plain(dataclasses.asdict(obj))
