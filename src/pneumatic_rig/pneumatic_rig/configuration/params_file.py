"""ROS 2 parameter files of rig nodes, written from flat rig-file sections (ROS-free).

rcl reads them with ``--params-file``: one ``/<namespace>/<node>: {ros__parameters: ...}``
entry per node, nested keys, no YAML anchors or aliases (rcl's parser refuses them).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from pneumatic_rig.analysis import topics as tp
from pneumatic_rig.configuration.rig_file import NODE_NAMES
from pneumatic_rig.configuration.scenario import Scenario

__all__ = ['node_parameters', 'write_node_params_file', 'write_params_file']


def node_parameters(scenario: Scenario) -> dict[str, dict[str, Any]]:
    """The four nodes' flat parameters of ``scenario`` (open loop: the controller's mode)."""
    nodes = {name: dict(copy.deepcopy(scenario.nodes.get(name, {}))) for name in NODE_NAMES}
    if scenario.mode == 'open_loop':
        nodes['controller']['mode'] = 'open_loop'
    return nodes


class _NoAliasDumper(yaml.SafeDumper):
    """rcl's YAML parser refuses anchors and aliases (a list shared by two nodes would get one)."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def _dump(document: Any) -> str:
    return yaml.dump(document, Dumper=_NoAliasDumper, sort_keys=False)


def _unflatten(flat: Mapping[str, Any]) -> dict[str, Any]:
    tree: dict[str, Any] = {}
    for key, value in flat.items():
        parts = key.split('.')
        node = tree
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = list(value) if isinstance(value, tuple) else value
    return tree


def write_params_file(
    path: Path,
    nodes: Mapping[str, Mapping[str, Any]],
    *,
    namespace: str = '',
    use_sim_time: bool = False,
) -> Path:
    """A ROS 2 parameter file for the nodes ``{name: flat parameters}`` under ``namespace``.

    Its keys are the fully qualified node names.
    """
    ns = tp.normalize_namespace(namespace)
    return write_node_params_file(
        path, {f'{ns}/{name}': flat for name, flat in nodes.items()}, use_sim_time=use_sim_time
    )


def write_node_params_file(
    path: Path, nodes: Mapping[str, Mapping[str, Any]], *, use_sim_time: bool = False
) -> Path:
    """A ROS 2 parameter file for nodes in several namespaces.

    ``nodes``: ``{fully qualified name: flat parameters}``.
    """
    document = {}
    for name, flat in nodes.items():
        values = {k: v for k, v in flat.items() if k != 'use_sim_time'}
        values['use_sim_time'] = use_sim_time
        document['/' + name.strip('/')] = {'ros__parameters': _unflatten(values)}
    path.write_text(_dump(document), encoding='utf-8')
    return path
