"""Run every benchmark in bench/ (bench_*.py) one after another; each prints its own figures.

The 10-minute soak (bench_soak.py) runs only with ``--soak``. ``--only NAME ...`` runs those
scripts only (``bench_lockstep`` or ``bench_lockstep.py``).

``--json FILE``: every script also writes its own JSON (kept beside FILE as
``FILE.d/<script>.json``), and FILE gets the headline figures under stable keys (see
bench/README.md, "Stable keys"), each ratio with the floor figures of the same run, so that
the numbers can be compared across commits. A key whose script did not run (or failed) is
null.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

#: Extra arguments a script gets from run_all (the figures the stable keys need).
EXTRA = {
    'bench_lockstep.py': ['--repeat', '3'],
    'bench_many_cylinders.py': ['--floor'],
}
COUNTS = (1, 5, 10, 20)
WAYS = ('namespaces', 'vectorised')
RATES = {'1khz': '1000', '500hz': '500', '250hz': '250'}


def _get(tree: Any, *path: Any) -> Any:
    for key in path:
        if not isinstance(tree, dict) or key not in tree:
            return None
        tree = tree[key]
    return tree


def stable_keys(results: dict[str, Any]) -> dict[str, Any]:
    """The headline figures of the scripts' JSON under the keys bench/README.md lists."""
    out: dict[str, Any] = {}
    lockstep = _get(results, 'bench_lockstep', 'summary') or {}
    for label, rate in RATES.items():
        entry = lockstep.get(rate, {})
        prefix = f'lockstep_{label}'
        out[f'{prefix}_recorded_us_per_tick'] = _get(entry, 'recorded', 'us_per_tick', 'median')
        out[f'{prefix}_unrecorded_us_per_tick'] = _get(
            entry, 'unrecorded', 'us_per_tick', 'median'
        )
        out[f'{prefix}_recorded_cpu_us_per_tick'] = _get(
            entry, 'recorded', 'cpu_us_per_tick', 'median'
        )
        out[f'{prefix}_unrecorded_cpu_us_per_tick'] = _get(
            entry, 'unrecorded', 'cpu_us_per_tick', 'median'
        )
        out[f'{prefix}_floor_us_per_tick'] = _get(entry, 'floor', 'us_per_tick')
        out[f'{prefix}_recorded_floor_us_per_tick'] = _get(entry, 'floor', 'recorded_us_per_tick')
        out[f'{prefix}_unrecorded_floor_ratio'] = _get(entry, 'unrecorded', 'floor_ratio', 'wall')
        out[f'{prefix}_recorded_floor_ratio'] = _get(entry, 'recorded', 'floor_ratio', 'wall')
        out[f'{prefix}_recorded_over_unrecorded'] = _get(
            entry, 'recorded_over_unrecorded', 'wall', 'of_medians'
        )
    recorder = results.get('bench_recorder') or {}
    out['recorder_us_per_message'] = recorder.get('recorder_us_per_message')
    out['recorder_floor_us_per_message'] = recorder.get('recorder_floor_us_per_message')
    out['recorder_floor_ratio'] = recorder.get('recorder_floor_ratio')
    out['recorder_lost_messages'] = recorder.get('lost')
    cylinders = _get(results, 'bench_many_cylinders', 'summary', 'highest_rate_holding_real_time')
    cylinders = cylinders or {}
    # the graph's CPU per message against the floor: the highest rate held by the most
    # cylinders, vectorised (else namespaces)
    headline = None
    for way in ('vectorised', 'namespaces'):
        for count in sorted(COUNTS, reverse=True):
            best = _get(cylinders, way, str(count))
            if best and headline is None:
                headline = (way, count, best)
    out['many_cylinders_us_per_message'] = (
        headline[2].get('cpu_us_per_message') if headline else None
    )
    out['floor_us_per_message'] = headline[2].get('floor_us_per_message') if headline else None
    out['many_cylinders_floor_ratio'] = headline[2].get('floor_ratio') if headline else None
    out['many_cylinders_headline'] = (
        f'{headline[0]}, N = {headline[1]} at {headline[2]["rate_hz"]:g} Hz' if headline else None
    )
    for way in WAYS:
        for count in COUNTS:
            best = _get(cylinders, way, str(count))
            out[f'many_cylinders_{way}_n{count}_rate_hz'] = best.get('rate_hz') if best else None
    floor = results.get('bench_message_floor') or {}
    for kind in ('Bool', 'Float64', 'JointState'):
        for what in ('publish_us', 'take_us'):
            out[f'floor_{kind.lower()}_{what}'] = _get(floor, 'costs', kind, what)
    out['floor_timer_callback_us'] = _get(floor, 'costs', 'timer', 'callback_us')
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--soak', action='store_true', help='also the 10-minute soak')
    parser.add_argument('--only', nargs='+', help='run these scripts only')
    parser.add_argument('--json', type=Path, help='the stable keys there (and each script JSON)')
    args = parser.parse_args(argv)
    only = {name.removesuffix('.py') for name in args.only or ()}
    status = 0
    results: dict[str, Any] = {}
    out_dir = args.json.with_name(args.json.name + '.d') if args.json else None
    if out_dir:
        out_dir.mkdir(parents=True, exist_ok=True)
    for script in sorted(Path(__file__).parent.glob('bench_*.py')):
        if script.name == 'bench_soak.py' and not args.soak:
            continue
        if only and script.stem not in only:
            continue
        print(f'== {script.name}', flush=True)
        command = [sys.executable, str(script), *EXTRA.get(script.name, [])]
        if out_dir:
            command += ['--json', str(out_dir / f'{script.stem}.json')]
        code = subprocess.run(command).returncode
        status |= code
        if out_dir and code == 0 and (out_dir / f'{script.stem}.json').is_file():
            results[script.stem] = json.loads((out_dir / f'{script.stem}.json').read_text())
    if args.json:
        keys = stable_keys(results)
        keys['loadavg'] = os.getloadavg()
        keys['cpus'] = os.cpu_count()
        keys['time'] = time.time()
        keys['scripts'] = sorted(results)
        args.json.write_text(json.dumps(keys, indent=2))
        print(json.dumps(keys, indent=2))
    return status


if __name__ == '__main__':
    sys.exit(main())
