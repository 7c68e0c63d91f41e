"""Read ROS 2 parameter files (the rig files in ``config/``) without ROS.

A rig file is ``node_name: {ros__parameters: {...}}`` with ``/**`` for values every node
shares; nested mappings flatten to dotted names, exactly as ``--params-file`` does.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml
from pneumatic_rig_model.errors import ConfigError

NODE_NAMES = ('plant_simulator', 'valve_driver', 'controller', 'reference')
#: Parameters every rclpy node has; the rig file may set them for any node.
STANDARD_PARAMETERS = frozenset(
    {'use_sim_time', 'qos_overrides', 'start_type_description_service'}
)


def config_directory() -> Path:
    """Where the shipped rig files live.

    ``$PNEUMATIC_RIG_CONFIG_DIR``, the source tree, or the install share.
    """
    override = os.environ.get('PNEUMATIC_RIG_CONFIG_DIR')
    if override:
        return Path(override)
    here = Path(__file__).resolve()
    candidates = [
        here.parents[2] / 'config',
        here.parents[4] / 'config',
        Path(sys.prefix) / 'share' / 'pneumatic_rig' / 'config',
    ]
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.insert(0, Path(get_package_share_directory('pneumatic_rig')) / 'config')
    except Exception:  # noqa: BLE001 - no ament index: not installed with colcon
        pass
    for candidate in candidates:
        if (candidate / 'laship.yaml').is_file():
            return candidate
    return candidates[-1]


def flatten(tree: Mapping[str, Any], *, source: str, prefix: str = '') -> dict[str, Any]:
    """Nested mappings to dotted keys (``{'a': {'b': 1}}`` -> ``{'a.b': 1}``)."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        if not isinstance(key, str):
            raise ConfigError(source, prefix + str(key), 'parameter names must be strings')
        if isinstance(value, Mapping):
            flat.update(flatten(value, source=source, prefix=f'{prefix}{key}.'))
        else:
            flat[prefix + key] = value
    return flat


def parse_parameter_tree(document: Any, *, source: str) -> dict[str, dict[str, Any]]:
    """A loaded parameter file -> ``{node_name: flat parameters}``, ``/**`` merged into each."""
    if not isinstance(document, Mapping):
        raise ConfigError(
            source, '<top level>', 'expected a mapping of node names to {ros__parameters: ...}'
        )
    sections: dict[str, dict[str, Any]] = {}
    for node, body in document.items():
        if (
            not isinstance(body, Mapping)
            or set(body) != {'ros__parameters'}
            or not isinstance(body['ros__parameters'], Mapping)
        ):
            raise ConfigError(
                source, str(node), 'expected exactly one key, ros__parameters, holding a mapping'
            )
        sections[str(node)] = flatten(body['ros__parameters'], source=source)
    shared = sections.pop('/**', {})
    merged = {}
    for node in set(NODE_NAMES) | set(sections):
        merged[node] = {**shared, **sections.get(node, {})}
    return merged


def load_rig_file(path: str | os.PathLike[str]) -> dict[str, dict[str, Any]]:
    """Read a rig file; ``{node_name: flat parameters}`` for every node (``/**`` merged in)."""
    path = Path(path)
    return parse_parameter_tree(read_yaml_file(path), source=str(path))


def read_yaml_file(path: Path) -> Any:
    """A YAML file's data; an unreadable file or a syntax error is one :class:`ConfigError`."""
    source = str(path)
    try:
        text = path.read_text(encoding='utf-8')
    except OSError as error:
        raise ConfigError(source, '<file>', f'cannot read: {error.strerror}') from None
    return parse_yaml(text, source=source)


def parse_yaml(text: str, *, source: str) -> Any:
    """YAML text -> data; a syntax error is one :class:`ConfigError` with its line and problem."""
    try:
        return yaml.load(text, Loader=getattr(yaml, 'CSafeLoader', yaml.SafeLoader))
    except yaml.YAMLError as error:
        mark = getattr(error, 'problem_mark', None)
        where = f'line {mark.line + 1}' if mark is not None else '<yaml>'
        raise ConfigError(
            source, where, f'cannot read as YAML: {getattr(error, "problem", error)}'
        ) from None


def find_config_file(name_or_path: str, directory: Path) -> Path | None:
    """An existing path as it is, else ``name`` or ``name.yaml`` in ``directory``; else None."""
    candidate = Path(name_or_path)
    if candidate.is_file():
        return candidate
    stem = name_or_path[:-5] if name_or_path.endswith('.yaml') else name_or_path
    shipped = directory / f'{stem}.yaml'
    return shipped if shipped.is_file() else None


def resolve_rig_file(name_or_path: str) -> Path:
    """``laship`` or ``laship.yaml`` -> the shipped file; an existing path -> itself."""
    found = find_config_file(name_or_path, config_directory())
    if found is None:
        raise ConfigError(
            name_or_path, '<file>', f'no such rig file (looked in {config_directory()})'
        )
    return found
