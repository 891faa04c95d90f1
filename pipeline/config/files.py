"""Config files: YAML with calibpipe's scalar rules, presets and their ``base:``, ``--set`` overrides, and where each
value came from.

A config file is a mapping of sections; it gives only what differs from the defaults, or from the preset it names
as ``base: NAME`` (a built-in preset, or a file path relative to the file that names it). A file's keys override its
base's, section by section and field by field; a list (``stages``, ``train.pretrain``) is replaced whole. A base
that does not exist, or a chain of bases that comes back to itself, is a one-line :class:`ConfigError`.

Files and ``--set`` values are read with :class:`~pipeline.config.user_yaml.GuardedLoader`: alias bombs, recursive
aliases, nesting too deep and keys given twice are one-line errors naming the file or the ``--set`` key.

Built-in presets are the YAML files of ``configs/`` (in a source checkout) or of the installed package's
``pipeline/presets/`` (the same files, shipped as package data): ``--config tiny`` finds ``tiny.yaml``.
"""

from __future__ import annotations

import copy
import dataclasses
import re
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from pipeline.config.schema import Config, config_from_dict, to_plain
from pipeline.core.user_yaml import GuardedLoader, YamlRefused, load_yaml, preview
from pipeline.errors import ConfigError

PACKAGE_DIR = Path(__file__).resolve().parents[1]  # pipeline/
PRESET_DIRS = (PACKAGE_DIR / "presets", PACKAGE_DIR.parent / "configs")  # installed package data, source checkout


def preset_dir() -> Path | None:
    """The folder of the built-in presets: the installed package's, else the source checkout's ``configs/``."""
    return next((d for d in PRESET_DIRS if d.is_dir()), None)


def preset_names() -> list[str]:
    """The built-in presets, by name."""
    folder = preset_dir()
    return sorted(p.stem for p in folder.glob("*.yaml")) if folder is not None else []


def find_config(name: str, relative_to: Path | None = None) -> Path:
    """A config file. For ``--config`` (``relative_to`` None): ``name`` as a path, ``configs/NAME.yaml`` of the working
    directory, or the built-in preset ``NAME``. For a ``base:`` of the file ``relative_to``: ``name`` (or
    ``NAME.yaml``) beside that file, or the built-in preset. :class:`ConfigError` listing the presets otherwise."""
    folder = preset_dir()
    presets = [folder / f"{name}.yaml", folder / name] if folder is not None else []
    if relative_to is None:
        candidates = [Path(name), Path("configs") / f"{name}.yaml", *presets]
    else:
        candidates = [relative_to.parent / name, relative_to.parent / f"{name}.yaml", *presets]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    where = f"{relative_to}: base: {name}" if relative_to is not None else f"--config {name}"
    raise ConfigError(f"{where}: no such file (built-in configs: {', '.join(preset_names()) or 'none found'})")


def apply_override(data: dict, assignment: str) -> None:
    """Apply one ``key.path=value`` assignment (value parsed as YAML) to plain config data in place."""
    if "=" not in assignment:
        raise ConfigError(f"--set {assignment}: expected key.path=value")
    key, raw = assignment.split("=", 1)
    parts = key.strip().split(".")
    if not all(parts):
        raise ConfigError(f"--set {assignment}: expected key.path=value")
    value = _set_value(key.strip(), raw)
    node: Any = data
    defaults: Any = to_plain(Config())
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        where = ".".join(parts[: i + 1])
        if node is None:  # an optional field that is null here (a range's lr_milestones): nothing to index into
            parent = ".".join(parts[:i])
            raise ConfigError(f"--set {key}: {parent} is null here, with no items or sub-keys; set it whole "
                              f"(--set '{parent}=VALUE')")
        if isinstance(defaults, list) or isinstance(node, list):  # a list by default, or one the config gives
            if not part.isdigit():
                raise ConfigError(f"--set {key}: {where} must be a list index")
            index = int(part)
            if index >= len(node):
                raise ConfigError(f"--set {key}: index {index} out of range (the list has {len(node)} items)")
            if last:
                _refuse_null_mapping(key, value, _item_defaults(parts[:i]), "one item's fields")
                node[index] = value
            else:
                node, defaults = node[index], _item_defaults(parts[:i])  # items share one schema
            continue
        if not isinstance(defaults, dict) or part not in defaults:
            expected = ", ".join(defaults) if isinstance(defaults, dict) else "no sub-keys"
            raise ConfigError(f"--set {key}: unknown key {where} (expected one of: {expected})")
        if last:
            _refuse_null_mapping(key, value, defaults[part], "the section's fields")
            node[part] = value
        else:
            if node.get(part) is None:
                node[part] = copy.deepcopy(defaults[part])
            node, defaults = node[part], defaults[part]


def _set_value(key: str, raw: str) -> Any:
    """The value of ``--set key=raw``: ``raw`` parsed as YAML, or the text itself where it is not YAML (a path with a
    colon); YAML that :class:`GuardedLoader` refuses is a :class:`ConfigError`."""
    if not raw.strip():
        return ""
    try:
        return parse_yaml(raw)
    except YamlRefused as exc:
        raise ConfigError(f"--set {key}: {exc}") from None
    except yaml.YAMLError:
        return raw


def _refuse_null_mapping(key: str, value: Any, defaults: Any, what: str) -> None:
    """:class:`ConfigError` for ``--set key=null`` where the schema has a mapping (a section, a list item): null would
    silently stand for the defaults."""
    if value is None and isinstance(defaults, dict):
        raise ConfigError(f"--set {key}: expected a mapping ({what}), got null")


def _item_defaults(path: list[str]) -> Any:
    """Plain defaults of one item of the list field at ``path`` (field names and list indices from the root), taken
    from the item type, so that a list whose default is empty (``train.pretrain``) still has a schema."""
    kind: Any = Config
    for part in path:
        if part.isdigit():
            continue
        hint = typing.get_type_hints(kind)[part]
        kind = typing.get_args(hint)[0] if typing.get_origin(hint) is tuple else hint
    return to_plain(kind()) if dataclasses.is_dataclass(kind) else None


class _YamlLoader(GuardedLoader):
    """YAML 1.2-style scalars: ``00001`` stays the string "00001" (a sequence name, not octal 1) and
    ``3e-4`` is a float (YAML 1.1 wants a dot); refuses what :class:`GuardedLoader` refuses."""


_YamlLoader.yaml_implicit_resolvers = {
    first: [
        (tag, regexp) for tag, regexp in resolvers if tag not in ("tag:yaml.org,2002:int", "tag:yaml.org,2002:float")
    ]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_YamlLoader.add_implicit_resolver("tag:yaml.org,2002:int", re.compile(r"^[-+]?(0|[1-9][0-9_]*)$"), list("-+0123456789"))
_YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"^[-+]?([0-9][0-9_]*)?\.[0-9_]*([eE][-+]?[0-9]+)?$|^[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+$"
        r"|^[-+]?\.(inf|Inf|INF)$|^\.(nan|NaN|NAN)$"
    ),
    list("-+0123456789."),
)


def parse_yaml(text: str) -> Any:
    """Parse YAML text with calibpipe's scalar rules (see :class:`_YamlLoader`); :class:`YamlRefused` (a
    ``yaml.YAMLError``) for an alias bomb, a recursive alias, nesting too deep or a key given twice."""
    return load_yaml(text, _YamlLoader)


@dataclass(frozen=True)
class Layer:
    """One config file's own keys (without ``base``), as merged over the layers below it."""

    label: str  # "base NAME" or "file PATH", as config show --doc names it
    path: Path  # the file
    data: dict  # its keys


@dataclass
class ConfigSources:
    """What a config was built from: the files' layers, lowest first (the farthest base first, the named file last),
    and the ``--set`` overrides applied on top."""

    layers: list[Layer] = field(default_factory=list)
    overrides: tuple[str, ...] = ()

    def source_of(self, path: str) -> str:
        """Where the value at the dotted ``path`` (``stages.1.epochs``) came from: ``--set``, the label of the layer
        that decides it, or ``default``. A layer decides a path when it gives it, or when it replaced what holds it
        (a list replaces the lower layers' list whole, so a field its items leave out is the default)."""
        parts = path.split(".")
        for assignment in reversed(self.overrides):
            key = assignment.split("=", 1)[0].strip().split(".")
            if parts[: len(key)] == key:  # the override set the path, or replaced a part holding it whole
                return "--set" if _decides(_parsed(assignment.split("=", 1)[1]), parts[len(key):])[1] else "default"
            if key[: len(parts)] == parts:  # it set an item inside the value (lr_milestones.0)
                return "--set"
        for layer in reversed(self.layers):
            decides, gives = _decides(layer.data, parts)
            if decides:
                return layer.label if gives else "default"
        return "default"

    def file_of(self, path: str) -> Path | None:
        """The file whose layer decides the value at ``path`` (None for a default or a ``--set``)."""
        label = self.source_of(path)
        return next((layer.path for layer in self.layers if layer.label == label), None)


def _parsed(raw: str) -> Any:
    try:
        return parse_yaml(raw) if raw.strip() else ""
    except yaml.YAMLError:
        return raw


def _decides(data: Any, parts: list[str]) -> tuple[bool, bool]:
    """``(decides, gives)`` of plain config data for a key path: whether the data settles the value there, and whether
    it gives it. A mapping merges with the layers below, so a key it leaves out is theirs; inside a list (which
    replaced theirs whole) or below a scalar a key left out is the default."""
    node, in_list = data, False
    for part in parts:
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif isinstance(node, list) and part.isdigit() and int(part) < len(node):
            node, in_list = node[int(part)], True
        else:
            return in_list or not (node is None or isinstance(node, dict)), False
    return True, True


def _read_mapping(path: Path) -> dict:
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config file ({exc.strerror})") from exc
    try:
        loaded = parse_yaml(text)
    except YamlRefused as exc:
        raise ConfigError(f"{path}: {exc}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark else ""
        raise ConfigError(f"{path}: not valid YAML{where}") from exc
    if loaded is not None and not isinstance(loaded, dict):
        raise ConfigError(f"{path}: expected a mapping of config sections, got {type(loaded).__name__}")
    return loaded or {}


def read_layers(path: Path, label: str | None = None, chain: tuple[Path, ...] = ()) -> list[Layer]:
    """The layers of the file at ``path``: its bases' (the farthest first), then its own data (without ``base``)."""
    data = _read_mapping(path)
    chain = (*chain, path.resolve())
    layers: list[Layer] = []
    if "base" in data:
        base = data.pop("base")
        if not isinstance(base, str) or not base:
            raise ConfigError(f"{path}: base: expected the name of a preset or a config file, got {preview(base)}")
        base_path = find_config(base, relative_to=path)
        if base_path.resolve() in chain:
            cycle = " -> ".join(p.name for p in (*chain, base_path.resolve()))
            raise ConfigError(f"{path}: base: {base} makes a cycle of bases ({cycle})")
        layers = read_layers(base_path, f"base {base}", chain)
    return [*layers, Layer(label or f"file {path}", path, data)]


def merge(into: dict, data: dict) -> dict:
    """``data`` over ``into`` (in place): mappings merged key by key, anything else (lists too) replaced whole. A
    null where ``into`` holds a mapping (a section whose keys are all commented out) changes nothing."""
    for key, value in data.items():
        if isinstance(into.get(key), dict) and (value is None or isinstance(value, dict)):
            merge(into[key], value or {})
        else:
            into[key] = copy.deepcopy(value)
    return into


def resolve_config(path: str | Path | None = None,
                   overrides: tuple[str, ...] | list[str] = ()) -> tuple[Config, ConfigSources]:
    """The config of the file at ``path`` (with its bases; the built-in defaults when ``path`` is None) with the
    ``--set`` overrides applied, and what it was built from."""
    sources = ConfigSources(read_layers(Path(path)) if path is not None else [], tuple(overrides))
    data: dict = {}
    for layer in sources.layers:
        merge(data, layer.data)
    for assignment in overrides:
        apply_override(data, assignment)
    try:
        return config_from_dict(data), sources
    except ConfigError as exc:  # "key.path: expected ...": name the file that gave the key (none for a --set)
        key = str(exc).split(":", 1)[0]
        where = None if sources.source_of(key) == "--set" else sources.file_of(key) or path
        raise ConfigError(f"{where}: {exc}" if where is not None else str(exc)) from None


def load_config(path: str | Path | None = None, overrides: tuple[str, ...] | list[str] = ()) -> Config:
    """Load a config file (or the built-in defaults when ``path`` is None) with its bases and ``--set`` overrides."""
    return resolve_config(path, overrides)[0]


class _Dumper(yaml.SafeDumper):
    """Block mappings, flow lists of scalars (``distortion: [-0.134313, ...]``)."""


def _represent_list(dumper: yaml.SafeDumper, data: list) -> yaml.Node:
    flow = all(not isinstance(v, (dict, list)) for v in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


_Dumper.add_representer(list, _represent_list)


def dump_yaml(config: Config) -> str:
    """The resolved config as YAML (sections and fields in declaration order)."""
    return yaml.dump(to_plain(config), Dumper=_Dumper, sort_keys=False)
