"""One typed loader for every config/*.yaml: unknown keys are refused, file and key named."""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")

PACKAGE_ROOT = Path(__file__).resolve().parent


def installed_share(folder: str) -> Path:
    """``folder`` (config, msg, models, ...) of the source tree (venv, editable install), or
    else of the installed package: share/fusion_poser_ros/<folder> in a ROS 2 workspace."""
    here = PACKAGE_ROOT.parent / folder
    if here.is_dir():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("fusion_poser_ros")) / folder
    except (ImportError, LookupError, ValueError):
        return here


CONFIG_DIR = installed_share("config")


class ConfigError(ValueError):
    pass


_FROM_FILE = "from_file"


def source_field() -> Any:
    """A settings dataclass's ``source``: the file ``load`` read it from (None when built
    in code). Never a key of the file, kept by ``dataclasses.replace``, left out of
    ``to_dict`` (a path of one machine has no place in a checkpoint or a manifest)."""
    return dataclasses.field(default=None, compare=False, repr=False,
                             metadata={_FROM_FILE: False})


def _file_fields(cls: Any) -> list:
    return [f for f in dataclasses.fields(cls) if f.metadata.get(_FROM_FILE, True)]


def _convert(value: Any, tp: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {type(value).__name__}")
        return from_dict(tp, value, where)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(value, a, where)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if errors else f"{where}: bad value {value!r}")
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        item = args[0] if args else Any
        out = [_convert(v, item, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(out) if origin is tuple else out
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {value!r}")
        vt = args[1] if len(args) == 2 else Any
        return {str(k): _convert(v, vt, f"{where}.{k}") for k, v in value.items()}
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true/false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    return value


def from_dict(cls: type[T], data: dict, where: str = "config") -> T:
    """Build dataclass ``cls`` from ``data``; every key must be a field."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping")
    fields = {f.name: f for f in _file_fields(cls)}
    hints = typing.get_type_hints(cls)
    unknown = [k for k in data if k not in fields]
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(fields)})")
    kwargs = {k: _convert(v, hints[k], f"{where}.{k}") for k, v in data.items()}
    try:
        return cls(**kwargs)
    except TypeError as e:
        raise ConfigError(f"{where}: {e}") from None


EXTENDS = "extends"


def _merged(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) \
            else v
    return out


def read_yaml(path: Path, seen: tuple[Path, ...] = ()) -> Any:
    """A settings file's data. A top-level ``extends: other.yaml`` (relative to the file's
    folder) takes that file's data and sets this one's keys over it (mappings merged key by
    key, anything else replaced), so a variant names only what differs. Relative paths the
    settings hold (a model, a bone file) are then taken from the extending file's folder,
    whichever file names them: keep a variant beside its base, or name its paths."""
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(data, dict) or EXTENDS not in data:
        return data
    base_name = data.pop(EXTENDS)
    if not isinstance(base_name, str):
        raise ConfigError(f"{path}: {EXTENDS}: expected a file name, got {base_name!r}")
    base_path = (path.parent / base_name).resolve()
    if base_path in seen or base_path == path.resolve():
        raise ConfigError(f"{path}: {EXTENDS}: {base_name} extends itself")
    base = read_yaml(base_path, seen + (path.resolve(),))
    if not isinstance(base, dict):
        raise ConfigError(f"{base_path}: expected a mapping (extended by {path})")
    return _merged(base, data)


def load(cls: type[T], path: str | Path, section: str | None = None) -> T:
    """Load ``path`` (or one top-level ``section`` of it) into dataclass ``cls``."""
    path = Path(path)
    data = read_yaml(path)
    where = str(path)
    if section is not None:
        if section not in data:
            raise ConfigError(f"{path}: missing section {section!r}")
        data, where = data[section], f"{path}:{section}"
    obj = from_dict(cls, data, where)
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        if not f.metadata.get(_FROM_FILE, True):
            object.__setattr__(obj, f.name, str(path))     # also for a frozen dataclass
    return obj


def load_settings_file(cls: type[T], path: str | Path | None, default: Path) -> T:
    """The one way a settings file is read: ``path`` (None: ``default``) into ``cls``
    (its ``source`` field, if it declares one, set to the file), then ``cls.check(where)``
    if it has one. Errors name the file and the key."""
    path = Path(path) if path is not None else default
    obj = load(cls, path)
    check = getattr(obj, "check", None)
    if check is not None:
        check(str(path))
    return obj


def to_dict(obj: Any) -> Any:
    """Plain dict of the settings in the file (for checkpoints, ONNX metadata, manifests)."""
    out = dataclasses.asdict(obj)
    for f in dataclasses.fields(obj):
        if not f.metadata.get(_FROM_FILE, True):
            del out[f.name]
    return out
