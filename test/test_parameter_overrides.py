"""Issue 14: what a user types is what a node runs with, and numbers mean the same everywhere.

* A plain ``-p pid.p:=500.0`` beside ``--params-file config/laship.yaml`` (whose ``controller``
  section sets ``pid.p``) is the node's ``pid.p``: ROS 2 alone lets the node-named section win
  and runs silently with the file's 1000.0. Checked on a controller process started as
  ``ros2 run`` starts it, by asking its parameter service.
* The ROS-less reader reads scalars as rcl's parameter parser does
  (:func:`pneumatic_rig.configuration.rig_file.rcl_scalar`): checked value by value against
  rclpy reading the same text from a ``--params-file`` and from ``-p``.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pneumatic_rig.configuration.rig_file import load_rig_file, load_yaml, rcl_scalar
from pneumatic_rig.nodes.common import (
    ParameterRule,
    command_line_overrides,
    override_not_applied,
    parameter_rules,
)

ROOT = Path(__file__).resolve().parents[1]
LASHIP = ROOT / 'config' / 'laship.yaml'
WAIT_S = 60.0  # generous: a loaded 2-core machine; nothing here measures time

# text -> (rcl's type, value) as rclpy (Jazzy) reads it from a params file: the rule's examples
RCL_READS: dict[str, Any] = {
    '7.01325e5': 701325.0,
    '1e5': 100000.0,
    '1.0e+5': 100000.0,
    '1E5': 100000.0,
    '.5': 0.5,
    '+.5': 0.5,
    '1.': 1.0,
    '-0.0': -0.0,
    '+1': 1,
    '-0': 0,
    '010': 8,
    '0x10': 16,
    '-0x10': -16,
    '08': 8.0,
    '09.5': 9.5,
    '0x1p3': 8.0,
    '0x1.8': 1.5,
    '.inf': math.inf,
    '-.inf': -math.inf,
    'inf': math.inf,
    'Infinity': math.inf,
    '.NaN': math.nan,
    'nan': math.nan,
    '99999999999999999999': 1e20,
    '9223372036854775807': 2**63 - 1,
    '9223372036854775808': 9223372036854775808.0,
    '1e308': 1e308,
    '2.2250738585072014e-308': 2.2250738585072014e-308,
    '0x1p-1074': 5e-324,
    '0e-400': 0.0,
    'y': True,
    'Yes': True,
    'on': True,
    'N': False,
    'off': False,
    '1_000': '1_000',
    '0b101': '0b101',
    '0o17': '0o17',
    '1:30': '1:30',
    '1e': '1e',
    '0x': '0x',
    '.e5': '.e5',
    '+.nan': '+.nan',
    '.Nan': '.Nan',
    'tRue': 'tRue',
    '1e400': '1e400',
    '1.8e308': '1.8e308',
    '1e-400': '1e-400',
    '1e-310': '1e-310',
    '"1.5"': '1.5',
}


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)
    return type(a) is type(b) and a == b


def test_the_rig_reader_reads_numbers_as_rcl_does_by_the_documented_rule() -> None:
    for text, value in RCL_READS.items():
        read = load_yaml(f'x: {text}')['x']
        assert _same(read, value), (text, read, value)
        if not text.startswith('"'):
            assert _same(rcl_scalar(text), value), text
    # a mapping key is its text, as rcl takes it (YAML 1.1 would make these True and 1)
    assert load_yaml('on: 1\n1: 2.0\n') == {'on': 1, '1': 2.0}


def test_rclpy_reads_every_example_of_the_rule_as_the_rig_reader_does(
    tmp_path: Path, ros: Callable[..., Any]
) -> None:
    from rclpy.node import Node

    texts = list(RCL_READS)
    params = tmp_path / 'numbers.yaml'
    lines = ['numbers:', '  ros__parameters:']
    lines += [f'    p{k}: {text}' for k, text in enumerate(texts)]
    params.write_text('\n'.join(lines) + '\n')
    cli = ['--ros-args'] + [arg for k in (0, 1, 10, 22) for arg in ('-p', f'q{k}:={texts[k]}')]
    harness = ros(args=['--ros-args', '--params-file', str(params)])
    node = harness.add(
        Node(
            'numbers',
            context=harness.context,
            cli_args=cli,
            automatically_declare_parameters_from_overrides=True,
        )
    )
    for k, text in enumerate(texts):
        got = node.get_parameter(f'p{k}').value
        assert _same(got, RCL_READS[text]), (text, got)
    # a -p value is read by the same rule (rcl's -p goes through the same parser)
    rules = {rule.name: rule.value for rule in parameter_rules(cli)}
    for k in (0, 1, 10, 22):
        assert _same(node.get_parameter(f'q{k}').value, rules[f'q{k}']), texts[k]


def test_a_scenario_or_rig_value_without_a_dot_is_the_number_the_nodes_read(
    tmp_path: Path,
) -> None:
    # 7.01325e5 (no dot) was a string to YAML 1.1, refused by simulate/run with no reason
    rig = tmp_path / 'laship.yaml'
    rig.write_text(
        LASHIP.read_text().replace('supply_pressure_pa: 7.0e+5', 'supply_pressure_pa: 7.01325e5')
    )
    assert load_rig_file(rig)['plant_simulator']['supply_pressure_pa'] == 701325.0
    scenario = tmp_path / 'scenario.yaml'
    scenario.write_text(
        'scenario:\n'
        f'  rig: {rig}\n'
        '  duration_s: 1e1\n'
        '  mode: position\n'
        '  reference: {kind: step, initial_value: 7e-2, final_value: 8e-2, step_time_s: 3e0}\n'
    )
    from pneumatic_rig.cli.main import main

    status = main(['simulate', str(scenario), '--out', str(tmp_path / 'out'), '--quiet'])
    assert status == 0
    assert (tmp_path / 'out' / 'metrics.json').is_file()


# --------------------------------------------------------------------------- -p over a file


def _controller_parameters(
    argv: list[str], names: list[str], domain: int, ros: Callable[..., Any], node: str
) -> tuple[list[Any], int, str]:
    """Start the controller with ``argv`` after ``--ros-args``, read ``names`` from its
    parameter service, stop it with SIGINT; (values, exit status, output)."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    proc = subprocess.Popen(
        [sys.executable, '-m', 'pneumatic_rig.nodes.controller', '--ros-args', *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        text=True,
        env={**os.environ, 'ROS_DOMAIN_ID': str(domain)},
    )
    try:
        harness = ros()
        client = harness.probe.create_client(GetParameters, f'{node}/get_parameters')
        ready = harness.spin_until(
            lambda: client.service_is_ready() or proc.poll() is not None, WAIT_S
        )
        assert ready and proc.poll() is None, proc.communicate(timeout=WAIT_S)[0]
        answer = harness.call(client, GetParameters.Request(names=names), WAIT_S)
        values = [parameter_value_to_python(v) for v in answer.values]
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        output = proc.communicate(timeout=WAIT_S)[0]
    return values, proc.returncode, output


def test_a_plain_p_wins_over_the_node_section_of_a_params_file(
    ros_domain_id: int, ros: Callable[..., Any]
) -> None:
    file_pid = load_rig_file(LASHIP)['controller']
    assert file_pid['pid.p'] != 500.0 and file_pid['pid.d'] != 0.25  # the file sets both
    values, status, output = _controller_parameters(
        [
            '-p',
            'controller:pid.d:=0.25',  # node-named, before the file: the command line wins too
            '--params-file',
            str(LASHIP),
            '-p',
            'pid.p:=500.0',  # the case: was the file's 1000.0
            '-p',
            'supply_pressure_pa:=7.01325e5',  # a number without a dot, as rcl reads it
        ],
        ['pid.p', 'pid.d', 'pid.i', 'supply_pressure_pa'],
        ros_domain_id,
        ros,
        '/controller',
    )
    assert values == [500.0, 0.25, file_pid['pid.i'], 701325.0], output
    assert status == 0, output


class _Node:
    def __init__(self, values: dict[str, Any]) -> None:
        self.values = values

    def has_parameter(self, name: str) -> bool:
        return name in self.values

    def get_parameter(self, name: str) -> Any:
        return type('P', (), {'value': self.values[name]})()

    def get_fully_qualified_name(self) -> str:
        return '/controller'


def test_a_p_that_did_not_take_effect_is_refused_naming_the_form_that_works() -> None:
    rules = parameter_rules(['x', '--ros-args', '-p', 'controller:pid.p:=500.0', '-p', 'q:=1'])
    assert rules == [
        ParameterRule('controller', 'pid.p', '500.0', 500.0),
        ParameterRule(None, 'q', '1', 1),
    ]
    chosen = command_line_overrides(rules, 'controller', '/')
    problem = override_not_applied(_Node({'pid.p': 1000.0}), chosen)
    assert problem is not None and '\n' not in problem
    assert '-p controller:pid.p:=500.0 does not take effect on /controller' in problem
    assert 'pid.p is 1000.0' in problem and 'plain -p pid.p:=500.0' in problem
    assert override_not_applied(_Node({'pid.p': 500.0}), chosen) is None
    # a node-named rule is for /<name> only (rcl's rule), a plain one for every node
    assert set(command_line_overrides(rules, 'controller', '/rig1')) == {'q'}
    assert set(command_line_overrides(rules, 'reference', '/')) == {'q'}


def test_a_node_named_p_for_a_node_in_a_namespace_stops_it_naming_the_plain_form(
    ros_domain_id: int,
) -> None:
    """rcl applies ``-p controller:pid.p:=...`` to ``/controller`` only: under ``-r __ns:=/rig9``
    it would be ignored, and the node would run with the file's value. It stops instead."""
    proc = subprocess.run(
        [sys.executable, '-m', 'pneumatic_rig.nodes.controller', '--ros-args']
        + ['--params-file', str(LASHIP), '-r', '__ns:=/rig9', '-p', 'controller:pid.p:=500.0'],
        capture_output=True,
        text=True,
        timeout=WAIT_S,
        stdin=subprocess.DEVNULL,
        env={**os.environ, 'ROS_DOMAIN_ID': str(ros_domain_id)},
    )
    output = proc.stdout + proc.stderr
    fatal = [line for line in output.splitlines() if 'FATAL' in line]
    assert proc.returncode == 2 and len(fatal) == 1, output
    assert '-p controller:pid.p:=500.0 does not reach /rig9/controller' in fatal[0]
    assert 'plain -p pid.p:=500.0' in fatal[0]
    assert '[rig9.controller]' in fatal[0]  # the logger of the rig's node, as its other lines


@pytest.mark.parametrize('later', ['plain', 'named'])
def test_of_several_p_for_one_parameter_the_last_wins(later: str) -> None:
    plain, named = ['-p', 'pid.p:=1.0'], ['-p', 'controller:pid.p:=2.0']
    argv = ['--ros-args', *(named + plain if later == 'plain' else plain + named)]
    chosen = command_line_overrides(parameter_rules(argv), 'controller', '/')
    assert chosen['pid.p'].value == (1.0 if later == 'plain' else 2.0)
