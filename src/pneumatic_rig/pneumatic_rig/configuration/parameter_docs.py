"""``docs/PARAMETERS.md``, generated from the node parameter tables (ROS-free).

``python -m pneumatic_rig.configuration.parameter_docs > docs/PARAMETERS.md`` writes it; a test
compares the committed file with :func:`parameters_markdown`, so the two cannot drift.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable
from typing import Any

from pneumatic_rig.configuration.node_parameters import (
    NODE_PARAMETERS,
    SHARED_PARAMETERS,
    ParameterSpec,
    names,
)

COMMAND = 'python -m pneumatic_rig.configuration.parameter_docs > docs/PARAMETERS.md'

_INTRO = f"""\
# Node parameters

Generated from the tables of `src/pneumatic_rig/pneumatic_rig/configuration/node_parameters.py`:
`{COMMAND}`.
Do not edit by hand: a test compares this file with the tables.

Every parameter is a ROS 2 parameter of its node, named by the flat key of the rig files
(`config/laship.yaml`: `pid.p` is `pid: {{p: ...}}` in the node's section). The keys marked
*shared* usually sit under `/**`. *Default* "unset": declared by type only, so the rig file
gives it (the core names a required one that is missing). *Range* is inclusive, as ROS 2
checks it. Where the core needs a value > 0 the range starts at 0 (the core refuses 0
itself), and the core checks the bounds that depend on other values (for example
`initial.position_m` <= `cylinder.stroke_m`). *Read-only* parameters are structural, set at
start-up; the others change at run time, validated by the node.
"""


#: Defaults the node computes when it declares (the table has none).
COMPUTED_DEFAULTS = {'cylinder_namespaces': "`rig1` .. `rigN` for N cylinders (one: `['']`)"}


def _code(text: str) -> str:
    return f'`{text}`'


def _value_text(value: Any) -> str:
    if value is None:
        return 'unset'
    if isinstance(value, bool):
        return _code('true' if value else 'false')
    if isinstance(value, (list, tuple)):
        return _code('[' + ', '.join(_plain_value(v) for v in value) + ']')
    if isinstance(value, str):
        return _code(repr(value)) if value == '' else _code(value)
    return _code(repr(value))


def _plain_value(value: Any) -> str:
    return repr(value) if isinstance(value, str) else str(value)


def _range_text(spec: ParameterSpec) -> str:
    if spec.choices:
        return ', '.join(_code(choice) for choice in spec.choices)
    if spec.has_range:
        return _code(spec.range_text())
    return ''


def _cell(text: str) -> str:
    return text.replace('|', '\\|')


def _table(specs: Iterable[ParameterSpec], shared: frozenset[str]) -> list[str]:
    lines = [
        '| Name | Type | Default | Range / choices | Read-only | Description |',
        '| --- | --- | --- | --- | --- | --- |',
    ]
    for spec in specs:
        name = _code(spec.name) + (' (*shared*)' if spec.name in shared else '')
        cells = (
            name,
            spec.type_name,
            COMPUTED_DEFAULTS.get(spec.name) or _value_text(spec.default),
            _range_text(spec),
            'yes' if spec.read_only else 'no',
            spec.description,
        )
        lines.append('| ' + ' | '.join(_cell(c) for c in cells) + ' |')
    return lines


def parameters_markdown() -> str:
    """The text of ``docs/PARAMETERS.md``: one table per node, in the order it declares."""
    shared = names(SHARED_PARAMETERS)
    lines = [_INTRO.rstrip('\n')]
    for node, specs in NODE_PARAMETERS.items():
        lines += ['', f'## {node}', '', *_table(specs, shared)]
    return '\n'.join(lines) + '\n'


def main() -> int:
    sys.stdout.write(parameters_markdown())
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
