"""Write fitted values into a copy of a rig file, every other byte of it unchanged.

The edit is a minimal text edit at positions a YAML parser gives: the file is composed (not
re-emitted) with PyYAML, the scalar node of each fitted key gives the exact span of its value
text, and only that span and the end-of-line comment of its line are replaced. So the layout,
the number formats, the order and every other comment stay as written (a round-trip emitter
would re-emit the whole document), and no dependency is added. A value is located the way
the rig loader flattens the file: nested or dotted keys, in the ``plant_simulator`` section,
else in ``/**`` (where the shared cylinder and supply values are written).

The comment of an edited line becomes ``# identified from <bag>: <value> +- <std>`` followed
by what the line said before (``was <old value>: <old comment>``), so the provenance stays.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import yaml
from pneumatic_rig_model.errors import ConfigError

__all__ = ['FittedValue', 'format_float', 'write_fitted_values']

#: the sections a plant key is looked for in, in the loader's order of precedence
SECTIONS = ('/**/plant_simulator', 'plant_simulator', '/**')


@dataclass(frozen=True)
class FittedValue:
    """``flat`` (plant key), ``index`` of a list element or None, the value and its std."""

    flat: str
    index: int | None
    value: float
    std: float | None
    note: str = ''


def format_float(value: float, digits: int = 6) -> str:
    """A float as rcl reads a double back: ``85.0``, ``2.2399e-09`` (never ``85`` = an int)."""
    if not math.isfinite(value):
        raise ValueError(f'not a finite value: {value!r}')
    text = f'{value:.{digits}g}'
    mantissa, e, exponent = text.partition('e')
    if '.' not in mantissa:
        mantissa += '.0'
    return mantissa + (e + exponent if e else '')


def _find(node: yaml.Node, path: Sequence[str]) -> yaml.Node | None:
    """The value node at ``path`` below ``node``, keys nested or dotted (``a.b: 1``)."""
    if not path:
        return node
    if not isinstance(node, yaml.MappingNode):
        return None
    for key_node, value_node in node.value:
        if not isinstance(key_node, yaml.ScalarNode):
            continue
        parts = str(key_node.value).split('.')
        if list(path[: len(parts)]) == parts:
            found = _find(value_node, path[len(parts) :])
            if found is not None:
                return found
    return None


def _locate(root: yaml.Node, fitted: FittedValue, source: str) -> yaml.ScalarNode:
    for section in SECTIONS:
        body = _find(root, [section])
        params = _find(body, ['ros__parameters']) if body is not None else None
        if params is None:
            continue
        node = _find(params, fitted.flat.split('.'))
        if node is None:
            continue
        if fitted.index is not None:
            if not isinstance(node, yaml.SequenceNode) or fitted.index >= len(node.value):
                raise ConfigError(source, fitted.flat, f'no element {fitted.index} to write')
            node = node.value[fitted.index]
        if not isinstance(node, yaml.ScalarNode):
            raise ConfigError(source, fitted.flat, 'not a scalar value; cannot write it')
        return node
    raise ConfigError(
        source, fitted.flat, f'not written in any of the sections {", ".join(SECTIONS)}'
    )


def _split_comment(rest: str) -> tuple[str, str]:
    """``rest`` of a line after a value -> (text before its comment, the comment or '')."""
    match = re.search(r'(^|\s)#', rest)
    if match is None:
        return rest, ''
    start = match.start() + len(match.group(1))
    return rest[:start], rest[start + 1 :].strip()


def write_fitted_values(text: str, values: Sequence[FittedValue], *, bag: str, source: str) -> str:
    """``text`` of a rig file with ``values`` written in and commented."""
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as error:
        raise ConfigError(source, '<yaml>', f'cannot read as YAML: {error}') from None
    if root is None:
        raise ConfigError(source, '<top level>', 'empty file')
    lines = text.splitlines(keepends=True)
    edits: dict[int, list[tuple[int, int, str, str]]] = {}
    for fitted in values:
        node = _locate(root, fitted, source)
        start, end = node.start_mark, node.end_mark
        if start.line != end.line or node.style not in (None, ''):
            raise ConfigError(source, fitted.flat, 'a quoted or multi-line value; write it plain')
        new = format_float(fitted.value)
        std = '?' if fitted.std is None or not math.isfinite(fitted.std) else f'{fitted.std:.2g}'
        what = f'{format_float(fitted.value, 5)} +- {std}{fitted.note}'
        if fitted.index is not None:
            what = f'[{fitted.index}] {what}'
        edits.setdefault(start.line, []).append((start.column, end.column, new, what))
    for number, line_edits in edits.items():
        line = lines[number]
        ending = line[len(line.rstrip('\r\n')) :]
        body = line[: len(line) - len(ending)]
        line_edits.sort()
        last_end = line_edits[-1][1]
        before_comment, old_comment = _split_comment(body[last_end:])
        old_values = []
        for column, end_column, new, _ in reversed(line_edits):
            old_values.append(body[column:end_column])
            body = body[:column] + new + body[end_column:]
        old_values.reverse()
        shift = sum(len(new) - (end - col) for col, end, new, _ in line_edits)
        head = body[: last_end + shift] + before_comment.rstrip()
        was = ', '.join(old_values)
        comment = f'# identified from {bag}: ' + '; '.join(e[3] for e in line_edits)
        comment += f' (was {was}' + (f': {old_comment})' if old_comment else ')')
        lines[number] = f'{head}  {comment}{ending}'
    return ''.join(lines)
