"""Read ROS 2 parameter files (the rig files in ``config/``) without ROS.

A rig file is ``node_name: {ros__parameters: {...}}`` with ``/**`` for values every node
shares; nested mappings flatten to dotted names, exactly as ``--params-file`` does.

Every problem is one :class:`ConfigError` naming the file: one that cannot be read, is not
UTF-8 text (e.g. a binary file), is larger than :data:`MAX_FILE_BYTES`, holds more than
:data:`MAX_PARAMETERS` parameters, is not YAML, or has something else where a mapping goes
(the message says what was found: ``expected a mapping ..., got a list``). The nodes' own
pre-check of ``--params-file`` (:func:`pneumatic_rig.nodes.common.params_file_error`) uses
the same reader and limits.

Scalars are read as rcl reads them (:func:`rcl_scalar`), not by YAML 1.1's rules, so a value
means the same to ``simulate``, ``run``, the harness and a node started with
``--params-file``: ``7.01325e5`` is a number to all of them.
"""

from __future__ import annotations

import functools
import math
import os
import re
import sys
from collections.abc import Mapping
from decimal import Decimal
from fractions import Fraction
from pathlib import Path
from typing import Any

import yaml
from pneumatic_rig_model.errors import ConfigError
from pneumatic_rig_model.parameter_reader import close_match

from pneumatic_rig.configuration.node_parameters import NODE_PARAMETERS, SHARED_PARAMETERS, names

NODE_NAMES = ('plant_simulator', 'valve_driver', 'controller', 'reference')
#: A section key ``/**/<node>`` is for that node in any namespace (rcl's wildcard), as the
#: shipped rig files key their sections, so ``-r __ns:=/rig1`` keeps them.
ANY_NAMESPACE = '/**/'
#: The largest rig, scenario or parameter file read (1 MiB). A rig file is about 10 kB
#: (``config/laship.yaml`` 9.6 kB, ``ipa.yaml`` 10.5 kB) and the params file of one rig
#: about 4 kB, so this is room for some 250 rigs in one file. Beyond it a file is a mistake
#: (a log, a bag, a generated file gone wrong): a 10 MB params file held a node's start-up
#: for 5 minutes (19 s in the YAML pre-check, the rest in rcl's parser, which does not let
#: SIGINT through), so it is refused with one line before anything parses it.
MAX_FILE_BYTES = 1 << 20
#: The most parameters (leaf values, an array counting as one) one file may set: 10,000.
#: One rig sets about 110 (82 plant, 23 controller, 18 reference, 4 valve-driver
#: parameters in the tables), so this is about 90 rigs in one params file (the many-cylinder
#: benchmark goes to 20). rcl's parameter parser grows faster than linearly with the count
#: (measured on the 2-core machine: 10,000 take 0.12 s in ``rclpy.init``, 30,000 0.9 s; the
#: 10 MB file of 407,000 held start-up for 5 minutes), and holds the GIL, so a SIGINT waits
#: for it: refusing beyond 10,000 keeps start-up short and interruptible.
MAX_PARAMETERS = 10_000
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
            # the real folder (a source checkout's package links to the workspace's config/):
            # the path the messages show is then the one the user knows
            return candidate.resolve()
    return candidates[-1]


def describe(value: Any) -> str:
    """What ``value`` (as YAML gives it) is, for messages: ``a list``, ``a string 'x'``, ..."""
    if value is None:
        return 'nothing (an empty value)'
    if isinstance(value, bool):
        return f'a boolean ({str(value).lower()})'
    if isinstance(value, (int, float)):
        return f'a number ({value!r})'
    if isinstance(value, str):
        shown = value if len(value) <= 40 else value[:37] + '...'
        return f'a string ({shown!r})'
    if isinstance(value, (list, tuple)):
        return 'a list'
    if isinstance(value, Mapping):
        return 'a mapping'
    return f'a {type(value).__name__}'


def expected_mapping(what: str, found: Any) -> str:
    """``expected <what>, got <what found is>``: the text for a value where a mapping goes."""
    return f'expected {what}, got {describe(found)}'


def parameter_groups(node: str) -> frozenset[str]:
    """The parameter groups of ``node`` (``pid``, ``sensors.position``, ...): mappings in a file.

    ``node`` a rig node name: its groups and the shared ones; ``'*'`` (``/**`` and other
    wildcard sections): the groups of every rig node (no name is a group in one node and a
    value in another); any other name: none (a node this package does not know).
    """
    return _groups().get(node, frozenset())


@functools.cache
def _groups() -> dict[str, frozenset[str]]:
    def prefixes(keys: frozenset[str]) -> frozenset[str]:
        return frozenset(
            '.'.join(key.split('.')[:k]) for key in keys for k in range(1, key.count('.') + 1)
        )

    shared = names(SHARED_PARAMETERS)
    table = {node: prefixes(names(specs) | shared) for node, specs in NODE_PARAMETERS.items()}
    table['*'] = frozenset().union(*table.values())
    return table


def section_node(section: str) -> str:
    """The node a parameter file's section is for: ``/rig1/controller`` -> ``controller``.

    ``/**``, ``/rig1/*`` and other wildcard sections -> ``'*'``.
    """
    last = section.rstrip('/').rsplit('/', 1)[-1] if section.strip('/') else section
    return '*' if '*' in last else last


def check_groups(flat: Mapping[str, Any], node: str, *, source: str, where: str = '') -> None:
    """Refuse a value where one of ``node``'s parameter groups goes (``load: [1, 2]``).

    Without this, the node finds none of the group's parameters and reports the first one
    as missing; ``where`` prefixes the key in the message (``'plant_simulator.'``).
    """
    groups = parameter_groups(node)
    for key, value in flat.items():
        if key in groups:
            raise ConfigError(
                source,
                where + key,
                expected_mapping(f'a mapping of the {key}.* parameters', value),
            )


def count_parameters(tree: Any) -> int:
    """The leaf values of a loaded parameter file (an array is one parameter)."""
    if isinstance(tree, Mapping):
        return sum(count_parameters(value) for value in tree.values())
    return 1


def too_many_parameters(count: int) -> str:
    """The refusal of a file with ``count`` > :data:`MAX_PARAMETERS` parameters."""
    return (
        f'{count} parameters, more than the {MAX_PARAMETERS} a parameter file may hold '
        '(one rig has about 110)'
    )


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
            source,
            '<top level>',
            expected_mapping('a mapping of node names to {ros__parameters: ...}', document),
        )
    count = count_parameters(document)
    if count > MAX_PARAMETERS:
        raise ConfigError(source, '<file>', too_many_parameters(count))
    sections: dict[str, dict[str, Any]] = {}
    for node, body in document.items():
        if not isinstance(body, Mapping):
            raise ConfigError(
                source,
                str(node),
                expected_mapping('a mapping with one key, ros__parameters', body),
            )
        if set(body) != {'ros__parameters'}:
            raise ConfigError(
                source, str(node), 'expected exactly one key, ros__parameters, holding a mapping'
            )
        parameters = body['ros__parameters']
        if not isinstance(parameters, Mapping):
            raise ConfigError(
                source,
                f'{node}.ros__parameters',
                expected_mapping('a mapping of parameters', parameters),
            )
        flat = flatten(parameters, source=source)
        check_groups(flat, section_node(str(node)), source=source, where=f'{node}.')
        # `/**/controller` (the controller in any namespace) is the controller's section
        name = str(node).removeprefix(ANY_NAMESPACE)
        if name in sections:
            raise ConfigError(
                source, str(node), f'a second section for {name} (give one of {name}, /**/{name})'
            )
        sections[name] = flat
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
    """A YAML file's data; an unreadable, binary or too large file, or a syntax error, is one
    :class:`ConfigError`."""
    return parse_yaml(read_text_file(path), source=str(path))


def read_text_file(path: str | os.PathLike[str]) -> str:
    """The UTF-8 text of a rig, scenario or parameter file of at most :data:`MAX_FILE_BYTES`.

    Raises one :class:`ConfigError` (key ``<file>``) for a file that cannot be read, is larger
    (only that much is read, so a huge file or a device costs nothing), or is not UTF-8 text.
    """
    source = os.fspath(path)
    try:
        with open(path, 'rb') as handle:
            data = handle.read(MAX_FILE_BYTES + 1)
            if len(data) > MAX_FILE_BYTES:
                raise ConfigError(source, '<file>', _too_large(handle))
    except OSError as error:
        raise ConfigError(source, '<file>', f'cannot read: {error.strerror or error}') from None
    try:
        return data.decode('utf-8')
    except UnicodeDecodeError as error:
        raise ConfigError(
            source,
            '<file>',
            f'not a text file: byte 0x{data[error.start]:02x} at offset {error.start} is not '
            'UTF-8 (a YAML file is UTF-8 text; is this a binary file?)',
        ) from None


def _too_large(handle: Any) -> str:
    try:
        size = os.fstat(handle.fileno()).st_size
    except OSError:  # pragma: no cover - fstat of an open file
        size = 0
    known = f'{size} bytes, ' if size > MAX_FILE_BYTES else ''  # not a pipe or a device
    return f'{known}larger than the 1 MiB a rig, scenario or parameter file may be'


def yaml_problem(error: yaml.YAMLError) -> tuple[int | None, str]:
    """The line (1-based, or None) and the one-line problem of a YAML error."""
    mark = getattr(error, 'problem_mark', None)
    problem = getattr(error, 'problem', None) or str(error).splitlines()[0]
    return (mark.line + 1 if mark is not None else None), problem


# --------------------------------------------------------------------------- rcl's scalars

_RCL_TRUE = frozenset('Y y yes Yes YES true True TRUE on On ON'.split())
_RCL_FALSE = frozenset('N n no No NO false False FALSE off Off OFF'.split())
# rcl's own spellings of YAML's infinities and NaN (no others: ``+.nan`` and ``.Nan`` are text)
_RCL_NAN = frozenset({'.nan', '.NaN', '.NAN'})
_RCL_INF = frozenset(f'{sign}{inf}' for sign in ('', '+', '-') for inf in ('.inf', '.Inf', '.INF'))
# what strtol(text, &end, 0) consumes whole: a sign, then hex (0x), octal (a leading 0), decimal
_STRTOL = re.compile(r'([+-]?)(?:0[xX]([0-9a-fA-F]+)|(0[0-7]*)|([1-9][0-9]*))')
# what strtod consumes whole: decimal, C99 hexadecimal, inf/infinity, nan[(chars)]
_STRTOD_DECIMAL = re.compile(r'[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?')
_STRTOD_HEX = re.compile(r'([+-]?)0[xX]([0-9a-fA-F]*)(?:\.([0-9a-fA-F]*))?(?:[pP]([+-]?[0-9]+))?')
_STRTOD_INF = re.compile(r'[+-]?(?:inf|infinity)', re.IGNORECASE)
_STRTOD_NAN = re.compile(r'[+-]?nan(?:\([0-9A-Za-z_]*\))?', re.IGNORECASE)
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1
_DBL_MIN = 2.2250738585072014e-308  # the smallest normal double
#: YAML's nulls, kept as ``None`` (see :func:`rcl_scalar`).
YAML_NULLS = frozenset({'', '~', 'null', 'Null', 'NULL'})


def _strtol(text: str) -> int | None:
    match = _STRTOL.fullmatch(text)
    if match is None:
        return None
    sign, hexadecimal, octal, decimal = match.groups()
    if hexadecimal is not None:
        value = int(hexadecimal, 16)
    elif octal is not None:
        value = int(octal, 8)
    else:
        value = int(decimal)
    value = -value if sign == '-' else value
    return value if _INT64_MIN <= value <= _INT64_MAX else None  # beyond: ERANGE


def _rounded(exact: Fraction, negative: bool) -> float | None:
    """The double nearest ``exact`` (>= 0), or None where strtod sets ``ERANGE``."""
    try:
        value = float(exact)
    except OverflowError:
        return None
    if math.isinf(value):
        return None  # overflow
    if exact and value < _DBL_MIN and Fraction(value) != exact:
        return None  # underflow: an inexact subnormal or zero result
    return -value if negative else value


def _strtod(text: str) -> float | None:
    negative = text.startswith('-')
    if _STRTOD_DECIMAL.fullmatch(text):
        return _rounded(abs(Fraction(Decimal(text))), negative)
    match = _STRTOD_HEX.fullmatch(text)
    if match is not None:
        _, whole, fraction, exponent = match.groups()
        digits = whole + (fraction or '')
        if not digits:
            return None  # ``0x.`` or ``0xp1``: strtod takes the ``0`` only
        exact = Fraction(int(digits, 16), 16 ** len(fraction or '')) * Fraction(2) ** int(
            exponent or 0
        )
        return _rounded(exact, negative)
    if _STRTOD_INF.fullmatch(text):
        return -math.inf if negative else math.inf
    if _STRTOD_NAN.fullmatch(text):
        return math.copysign(math.nan, -1.0 if negative else 1.0)
    return None


def rcl_scalar(text: str) -> bool | int | float | str | None:
    """A plain (unquoted) YAML scalar as rcl's parameter parser reads it.

    rcl_yaml_param_parser (its ``get_value``, which both ``--params-file`` and
    ``-p name:=value`` go through) tries, in this order, on the text of an unquoted scalar:

    1. a bool: exactly ``Y y yes Yes YES true True TRUE on On ON`` (true) or ``N n no No NO
       false False FALSE off Off OFF`` (false); ``tRue`` is text;
    2. an integer (int64): C ``strtol(text, &end, 0)`` consuming the whole text without
       ``ERANGE``: an optional sign, then ``0x``/``0X`` and hex digits (``0x10`` is 16), or a
       leading ``0`` and octal digits (``010`` is 8), or decimal digits (``+1``, ``-0``);
    3. a double: ``.nan .NaN .NAN`` and ``.inf .Inf .INF`` with an optional sign, or C
       ``strtod`` consuming the whole text without ``ERANGE``: decimal with or without a dot
       or an exponent (``1e5``, ``7.01325e5``, ``1.0e+5``, ``.5``, ``1.``, and ``08``,
       ``09.5``, which are not octal), C99 hexadecimal (``0x1p3``, ``0x1.8``), ``inf``,
       ``infinity``, ``nan`` in any case. A value that overflows (``1e400``) or underflows to
       an inexact subnormal or zero (``1e-310``, ``1e-400``) is not a double; an integer
       beyond int64 (``9223372036854775808``) is one;
    4. anything else is text: ``1_000``, ``0b101``, ``0o17``, ``1:30``, ``1e``, ``+.nan``,
       ``.Nan``. A quoted scalar is always text.

    Checked against rclpy (Jazzy) reading a ``--params-file`` on this project's machine:
    every example above has the type and value stated (``test/test_parameter_overrides.py``
    keeps the two readers equal). Where this differs from YAML 1.1 (PyYAML's own rules):
    ``1e5``, ``7.0e5``, ``1.0e5`` are numbers (YAML 1.1: text), ``y``/``n`` are bools,
    ``1_000`` and ``1:30`` are text (YAML 1.1: 1000 and 90), ``inf`` and ``nan`` are numbers.
    One choice of ours: YAML's nulls (an empty value, ``~``, ``null``) stay ``None`` (rcl
    refuses an empty value and reads ``~``/``null`` as text): every parameter that takes a
    number, a bool or a mapping refuses both readings, and ours says "nothing (an empty
    value)". Block scalars (``|``, ``>``) are text here.
    """
    if text in YAML_NULLS:
        return None
    if text in _RCL_TRUE:
        return True
    if text in _RCL_FALSE:
        return False
    integer = _strtol(text)
    if integer is not None:
        return integer
    if text in _RCL_NAN:
        return math.nan
    if text in _RCL_INF:
        return -math.inf if text.startswith('-') else math.inf
    number = _strtod(text)
    return text if number is None else number


_RCL_TAG = 'tag:pneumatic-rig,2025:rcl-scalar'
_STR_TAG = 'tag:yaml.org,2002:str'


class _RclLoader(getattr(yaml, 'CSafeLoader', yaml.SafeLoader)):  # type: ignore[misc]
    """The safe loader with rcl's reading of plain scalars (:func:`rcl_scalar`); a mapping
    key is its text, as rcl takes it (``on:`` is the key ``'on'``, not true)."""

    def resolve(self, kind: Any, value: Any, implicit: Any) -> Any:
        if kind is yaml.ScalarNode and implicit[0]:
            return _RCL_TAG
        return super().resolve(kind, value, implicit)

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if isinstance(node, yaml.MappingNode):
            for key_node, _ in node.value:
                if key_node.tag == _RCL_TAG:
                    key_node.tag = _STR_TAG
        return super().construct_mapping(node, deep=deep)


_RclLoader.add_constructor(_RCL_TAG, lambda loader, node: rcl_scalar(node.value))


def load_yaml(text: str) -> Any:
    """YAML text -> data: libyaml's safe loader (where PyYAML has it), with scalars as rcl
    reads them (:func:`rcl_scalar`)."""
    return yaml.load(text, Loader=_RclLoader)


def parse_yaml(text: str, *, source: str) -> Any:
    """YAML text -> data; a syntax error is one :class:`ConfigError` with its line and problem."""
    try:
        return load_yaml(text)
    except yaml.YAMLError as error:
        line, problem = yaml_problem(error)
        where = f'line {line}' if line is not None else '<yaml>'
        raise ConfigError(source, where, f'cannot read as YAML: {problem}') from None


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
        known = sorted(path.stem for path in config_directory().glob('*.yaml'))
        raise ConfigError(
            name_or_path,
            '',
            f'no such rig file or name{close_match(name_or_path, known)} (known: '
            f'{", ".join(known)} in {config_directory()}, or a path)',
        )
    return found
