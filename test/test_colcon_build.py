"""The ROS path: the workspace builds with colcon, and a node starts from the install space.

From install/<pkg>/lib/<pkg>, what ros2 run runs.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pneumatic_rig.nodes.common import stamp_ns
from pneumatic_rig.nodes.qos import rig_qos
from sensor_msgs.msg import JointState

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_colcon_build_and_start_a_node_from_the_install_space(tmp_path: Path, ros) -> None:  # noqa: ANN001
    colcon = Path(sys.executable).parent / 'colcon'
    if not colcon.is_file():
        pytest.skip('colcon-common-extensions is not installed in this environment')
    work = tmp_path / 'ws'
    shutil.copytree(
        ROOT / 'src',
        work / 'src',
        ignore=shutil.ignore_patterns('*.egg-info', '__pycache__', '*.nbi', '*.nbc'),
    )
    shutil.copy(ROOT / 'colcon.meta', work / 'colcon.meta')
    env = {**os.environ, 'PATH': f'{colcon.parent}{os.pathsep}{os.environ.get("PATH", "")}'}
    build = subprocess.run(
        [
            str(colcon),
            '--log-base',
            'log',
            'build',
            '--symlink-install',
            '--base-paths',
            'src',
            '--build-base',
            'build',
            '--install-base',
            'install',
        ],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    executable = work / 'install' / 'pneumatic_rig' / 'lib' / 'pneumatic_rig' / 'plant_simulator'
    assert executable.is_file()
    for name in ('valve_driver', 'controller', 'reference'):
        assert (executable.parent / name).is_file()
    # every shipped config file is installed (a scenario's rig under config/examples/ was not:
    # `ros2 run pneumatic_rig pneumatic-rig simulate dsnu_25_200_step_20mm` failed)
    share = work / 'install' / 'pneumatic_rig' / 'share' / 'pneumatic_rig'
    shipped = {p.relative_to(ROOT) for p in (ROOT / 'config').rglob('*.yaml')}
    installed = {p.relative_to(share) for p in (share / 'config').rglob('*.yaml')}
    assert shipped <= installed, sorted(shipped - installed)

    harness = ros()
    got: list[JointState] = []
    encoder = harness.probe.create_subscription(
        JointState, 'encoder/position', got.append, rig_qos(100)
    )
    # Sim time: the plant advances only with the /clock we publish, so what it reports after
    # 50 samples does not depend on how long the node took to start (with its valves
    # de-energised LASHIP's chambers vent and the piston creeps ~3 mm a second in real time).
    script = (
        f'source install/setup.bash && exec {executable} --ros-args '
        f'--params-file {ROOT / "config" / "laship.yaml"} -p use_sim_time:=true'
    )
    node_env = {**env, 'ROS_DOMAIN_ID': str(harness.domain_id)}
    proc = subprocess.Popen(
        ['bash', '-c', script],
        cwd=work,
        env=node_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        harness.publish_clock(0)
        assert harness.spin_until(
            lambda: (
                encoder.get_publisher_count() >= 1
                and harness.probe.count_subscribers('/clock') >= 1
            ),
            timeout_s=60.0,
        ), 'the installed node did not come up (no encoder/position publisher, no /clock reader)'
        for k in range(1, 51):
            # the same /clock again until the sample is there (a clock sent while the match
            # was still being made in the other direction is not received; resending is idempotent)
            deadline = time.monotonic() + 30.0
            while _stamp_ns(got) < k * 1_000_000:
                assert time.monotonic() < deadline, (
                    f'no encoder/position stamped {k} ms from the installed node'
                )
                harness.publish_clock(k * 1_000_000)
                harness.spin_until(lambda k=k: _stamp_ns(got) >= k * 1_000_000, timeout_s=0.5)
    finally:
        os.kill(proc.pid, signal.SIGINT)
        try:
            output, _ = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            output, _ = proc.communicate()
    assert proc.returncode == 0, output.decode(errors='replace')[-2000:]
    assert list(got[-1].name) == ['piston']
    # the params file's initial position, 50 ms in: the node read laship.yaml
    assert got[-1].position[0] == pytest.approx(0.070, abs=2e-4)


def _stamp_ns(messages: list[JointState]) -> int:
    """The stamp of the last message [ns], -1 before the first."""
    return stamp_ns(messages[-1].header.stamp) if messages else -1
