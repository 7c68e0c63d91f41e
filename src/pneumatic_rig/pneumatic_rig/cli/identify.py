"""``pneumatic-rig identify BAG --rig RIG --fit KEY ... --out DIR``: fit rig values to a bag."""

from __future__ import annotations

import argparse
import time

from pneumatic_rig.cli.replay import add_bag_arguments, load_recording

HELP = 'fit rig parameters to a bag by least squares on the replay residuals'
DESCRIPTION = (
    "Fit the listed plant parameters so that the replay of the bag's gate edges matches its "
    'readings (position and both chamber pressures, each scaled by its sensor noise; '
    'scipy.optimize.least_squares). Writes DIR/rig.yaml (the rig file with the fitted values, '
    'each commented), DIR/identification.json, DIR/report.md and plots (docs/CALIBRATION.md).'
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_bag_arguments(parser)
    parser.add_argument(
        '--fit',
        action='append',
        required=True,
        metavar='KEY',
        help='a dotted plant parameter of the rig file, e.g. '
        'plant_simulator.friction.static_positive_n (a list element: KEY[1]); repeat it',
    )
    parser.add_argument(
        '--bounds',
        action='append',
        default=[],
        metavar='KEY=LO:HI',
        help='bounds of a fitted value (default: a decade either way of a positive value, '
        'ratios within (0, 1))',
    )
    parser.add_argument(
        '--max-evaluations',
        type=int,
        default=60,
        metavar='N',
        help='residual evaluations of the fit at most (default 60)',
    )
    parser.add_argument('--quiet', action='store_true', help='no progress output')


def main(args: argparse.Namespace) -> int:
    from pneumatic_rig.analysis.identification import (
        fit_keys,
        identify,
        parse_bounds,
        write_json,
    )
    from pneumatic_rig.analysis.identification_report import fit_table, plot_fit, report_markdown
    from pneumatic_rig.analysis.rig_edit import FittedValue, write_fitted_values
    from pneumatic_rig.configuration.rig_file import load_rig_file, read_text_file

    start = time.perf_counter()
    recording, plant, source, rig_path = load_recording(args)
    keys = fit_keys(args.fit, plant, source=source, bounds=parse_bounds(args.bounds))
    text = read_text_file(rig_path)
    result = identify(
        recording,
        plant,
        keys,
        source=source,
        max_evaluations=args.max_evaluations,
        progress=None if args.quiet else print,
    )
    values = [
        FittedValue(
            k.flat,
            k.index,
            float(result.fitted[i]),
            float(result.std[i]),
            '' if result.determined[i] else ' NOT DETERMINED',
        )
        for i, k in enumerate(keys)
    ]
    args.out.mkdir(parents=True, exist_ok=True)
    written = write_fitted_values(text, values, bag=recording.name, source=source)
    (args.out / 'rig.yaml').write_text(written)
    load_rig_file(args.out / 'rig.yaml')  # what was written reads back (else: one line, exit 2)
    data = result.as_json()
    data['rig'] = source
    data['wall_time_s_total'] = time.perf_counter() - start
    write_json(args.out / 'identification.json', data)
    plots = [] if args.no_plots else plot_fit(result, args.out)
    (args.out / 'report.md').write_text(report_markdown(result, rig=source, plots=plots))
    for line in fit_table(result):
        print(line)
    print(
        f'normalised residual RMS {result.normalised_rms_before:.4g} -> '
        f'{result.normalised_rms_after:.4g} ({result.iterations} iterations, '
        f'{result.wall_time_s:.1f} s)'
    )
    print(f'rig:    {args.out / "rig.yaml"}')
    print(f'report: {args.out / "report.md"}')
    return 0
