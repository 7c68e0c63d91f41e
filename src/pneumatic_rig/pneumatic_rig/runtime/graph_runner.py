"""Run a scenario through the ROS 2 node graph and record it (``pneumatic-rig run``).

Three ways, all over real rclpy/Fast DDS on this host:

* ``in_process=True, realtime=False``: lockstep sim time in one process
  (:mod:`pneumatic_rig.runtime.lockstep`): deterministic, faster than real time.
* ``in_process=True, realtime=True``: the four nodes and the recorder on one executor in
  one process, on the wall clock.
* ``in_process=False`` (default of the CLI): the four console scripts as separate
  processes, as ``ros2 run`` starts them (``--ros-args --params-file <this run's params
  file> -r __ns:=<namespace>``), the recorder in this process; wall clock (a sim-time
  clock across processes cannot be lockstep, so ``realtime`` is implied).

The scenario's faults reach the plant_simulator as its ``faults.*`` parameters; the bag's
metadata (``custom_data``) lists them (``pneumatic_rig.faults``, JSON) and the starts and
ends the plant actually applied (``pneumatic_rig.fault_events``, JSON, plant time [s]: the
recorder keeps what the plant published on ``fault_events``, in every mode).

The bag is ``out_dir/run`` (rosbag2, MCAP); metrics and plots are the caller's.

``python -m pneumatic_rig.runtime.graph_runner NODE@NAMESPACE ... --ros-args --params-file F``
runs several rig nodes in one process on one executor (:func:`compose_main`; a params file
keyed by the fully qualified node names, as :func:`write_params_file` writes).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pneumatic_rig.analysis import topics as tp
from pneumatic_rig.analysis.bag import (
    CUSTOM_AIR,
    CUSTOM_FAULTS,
    CUSTOM_MODE,
    CUSTOM_SCENARIO,
)
from pneumatic_rig.configuration.params_file import node_parameters
from pneumatic_rig.configuration.scenario import Scenario
from pneumatic_rig.runtime.environment import domain_id_or_default
from pneumatic_rig.runtime.progress import progress_bar

__all__ = ['bag_custom_data', 'run_scenario_graph']


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def bag_custom_data(scenario: Scenario) -> dict[str, str]:
    """The bag metadata (``custom_data``) of a run of ``scenario``: name, mode, faults."""
    data = {
        CUSTOM_SCENARIO: scenario.name,
        CUSTOM_MODE: scenario.mode,
    }
    faults = getattr(scenario, 'faults', None) or []
    if faults:
        data[CUSTOM_FAULTS] = json.dumps(
            [
                {
                    'kind': f.kind,
                    'target': f.target,
                    'start_s': f.start_s,
                    'end_s': _finite(f.end_s),
                    'value': f.value,
                }
                for f in faults
            ]
        )
    return data


def _progress(
    enabled: bool, total_s: float, label: str
) -> tuple[Callable[[float], None] | None, Callable[[], None]]:
    """``(update(t_s), close())`` of a run's progress output (:func:`.progress.progress_bar`).

    A tqdm bar on a terminal, a few plain lines elsewhere; ``update`` is None when disabled.
    """
    bar = progress_bar(total_s, label, enabled=enabled)
    return (bar.update if bar.enabled else None), bar.close


def run_scenario_graph(
    scenario: Scenario,
    out_dir: Path,
    *,
    realtime: bool,
    in_process: bool,
    progress: bool = True,
    namespace: str = '',
    executor: str = 'auto',
    domain_id: int | None = None,
    startup_timeout_s: float = 30.0,
) -> Path:
    """Run ``scenario`` through the node graph and record every rig topic.

    Returns the bag, ``out_dir/run``, which must not exist. See the module docstring for
    the three modes. ``executor``: ``'auto'``, ``'events'``, ``'single'`` or ``'lockstep'``
    (in-process runs).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    bag = out_dir / 'run'
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    nodes = node_parameters(scenario)
    if in_process and not realtime:
        from pneumatic_rig.runtime.lockstep import Lockstep

        update, close = _progress(progress, scenario.duration_s, scenario.name)
        kind = 'lockstep' if executor == 'auto' else executor
        try:
            with Lockstep(
                [(namespace, nodes)],
                bag_path=bag,
                domain_id=domain_id,
                executor=kind,
                custom_data=bag_custom_data(scenario),
            ) as lockstep:
                stats = lockstep.run(scenario.duration_s, progress=update)
                air = next(iter(stats.per_rig.values()))['air_consumption_kg']
                for recorder in lockstep.recorders:
                    recorder.set_custom_data(CUSTOM_AIR, repr(float(air)))
        finally:
            close()
        return bag
    if in_process:
        _run_in_process_realtime(
            scenario,
            nodes,
            bag,
            namespace=namespace,
            domain_id=domain_id,
            executor='events' if executor in ('auto', 'lockstep') else executor,
            progress=progress,
        )
        return bag
    from pneumatic_rig.runtime.processes import run_processes

    run_processes(
        nodes,
        bag,
        duration_s=scenario.duration_s,
        log_dir=out_dir / 'logs',
        domain_id=domain_id_or_default(domain_id),
        namespace=namespace,
        custom_data=bag_custom_data(scenario),
        progress=progress,
        label=scenario.name,
        startup_timeout_s=startup_timeout_s,
    )
    return bag


# ---------------------------------------------------------------------- real time, one process


def _run_in_process_realtime(
    scenario: Scenario,
    nodes: dict[str, dict[str, Any]],
    bag: Path,
    *,
    namespace: str,
    domain_id: int | None,
    executor: str,
    progress: bool,
) -> None:
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    from pneumatic_rig.nodes.common import make_executor, reduce_timer_slack
    from pneumatic_rig.runtime.lockstep import NODE_CLASSES, parameter_overrides
    from pneumatic_rig.runtime.recorder import Recorder
    from pneumatic_rig.runtime.run_errors import foreign_publishers, foreign_rig_error

    reduce_timer_slack()
    context = Context()
    rclpy.init(
        context=context,
        domain_id=domain_id_or_default(domain_id),
        signal_handler_options=SignalHandlerOptions.NO,
    )
    made: list[Any] = []
    recorder = None
    try:
        listener = Node('pneumatic_rig_recorder', context=context)
        made.append(listener)
        recorder = Recorder(
            listener, bag, namespace=namespace, custom_data=bag_custom_data(scenario)
        )
        ns = tp.normalize_namespace(namespace) or '/'
        rig = {
            name: cls(
                context=context,
                namespace=ns,
                parameter_overrides=parameter_overrides(nodes[name], use_sim_time=False),
            )
            for name, cls in NODE_CLASSES.items()
        }
        made += list(rig.values())
        ex = make_executor(executor, context=context)
        for node in made:
            ex.add_node(node)
        update, close = _progress(progress, scenario.duration_s, scenario.name)
        start = time.monotonic()
        next_check = 0.0
        try:
            while (elapsed := time.monotonic() - start) < scenario.duration_s:
                ex.spin_once(timeout_sec=0.05)
                if update is not None:
                    update(elapsed)
                if elapsed >= next_check:  # another rig on the rig's topics (run_errors.py)
                    extra = foreign_publishers(made, listener)
                    if extra:
                        raise foreign_rig_error(
                            context.get_domain_id(), extra, f'after {elapsed:.1f} s'
                        )
                    next_check = elapsed + 1.0
        finally:
            close()
        recorder.set_custom_data(CUSTOM_AIR, repr(rig['plant_simulator'].supply_air_mass_kg))
        ex.shutdown()
    finally:
        if recorder is not None:
            recorder.close()
        for node in made:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
