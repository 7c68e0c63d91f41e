"""``pneumatic-rig rig new | info``: a rig file from a cylinder's datasheet, and its figures."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "a rig file from a datasheet (rig new), a rig's derived figures (rig info)"
DESCRIPTION = (
    'rig new OUT.yaml --like laship|ipa --bore D --rod d --stroke L --mass M --supply-gauge P '
    'writes a complete, commented rig file (SI units: m, kg, Pa, N, m^3); rig info FILE prints '
    'its areas, volumes, forces, speeds, stiffness, natural frequency, filling time, PWM '
    'period and friction share, in SI and datasheet units, with warnings. See '
    'docs/YOUR_CYLINDER.md.'
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest='rig_command', required=True, metavar='SUBCOMMAND')
    new = sub.add_parser(
        'new',
        help='write a rig file from datasheet values (SI units)',
        description='Write a complete, commented rig file for a cylinder given by its '
        'datasheet, with the valves, sensors and controller structure of the rig it is like; '
        'every value says given, derived: or assumed: and its rule.',
    )
    new.add_argument('out', type=Path, metavar='OUT.yaml', help='the rig file to write')
    new.add_argument(
        '--like',
        required=True,
        choices=('laship', 'ipa'),
        help='the shipped rig whose valves, sensors and controller are copied',
    )
    new.add_argument('--bore', type=float, required=True, help='bore (piston diameter) [m]')
    new.add_argument('--rod', type=float, required=True, help='rod diameter [m] (0: rodless)')
    new.add_argument('--stroke', type=float, required=True, help='stroke [m]')
    new.add_argument(
        '--mass', type=float, required=True, help='moving mass: piston, rod and load [kg]'
    )
    new.add_argument(
        '--supply-gauge',
        type=float,
        required=True,
        help='supply pressure, GAUGE [Pa] (6 bar: 6.0e5)',
    )
    new.add_argument(
        '--second-rod',
        type=float,
        default=0.0,
        help='double-rod cylinder: diameter of the rod in the other chamber [m] (default 0)',
    )
    new.add_argument(
        '--rod-side',
        choices=('a', 'b'),
        default='b',
        help='the chamber the rod passes through (default b: x = 0 retracted, x > 0 extends)',
    )
    new.add_argument(
        '--end-volume-a',
        type=float,
        default=None,
        help='volume left in chamber a at x = 0 inside the cylinder [m^3] '
        "(default: A_a x the like-rig's dead volume per area)",
    )
    new.add_argument(
        '--end-volume-b',
        type=float,
        default=None,
        help='volume left in chamber b at x = L [m^3] (default: as --end-volume-a)',
    )
    new.add_argument(
        '--tube-inner-diameter',
        type=float,
        default=None,
        help='inner diameter of the tubes from the valves to the ports [m] '
        '(default 0.004: a 6 x 1 mm tube)',
    )
    new.add_argument(
        '--tube-length',
        type=float,
        default=None,
        help='length of each tube from valve to port [m] (default 0.3)',
    )
    new.add_argument(
        '--external-force',
        type=float,
        default=0.0,
        help='constant load force against +x [N] (default 0)',
    )
    new.add_argument(
        '--position',
        type=float,
        default=None,
        help='initial piston position [m] (default: mid-stroke)',
    )
    new.add_argument(
        '--static-friction',
        type=float,
        default=None,
        help="measured breakaway force [N] (default: the like-rig's scaled with "
        'the seal perimeter)',
    )
    new.add_argument(
        '--description', default='', help="one line naming the cylinder, for the file's header"
    )
    new.add_argument('--force', action='store_true', help='overwrite OUT.yaml if it exists')
    info = sub.add_parser(
        'info',
        help="print a rig's derived figures and warnings",
        description='Print the figures of a rig file (a path or a shipped rig name) in SI '
        'and datasheet units, each with its rule, then the warnings.',
    )
    info.add_argument('rig', help='rig file path or shipped rig name (laship, ipa)')


def main(args: argparse.Namespace) -> int:
    from pneumatic_rig_model.errors import ConfigError

    from pneumatic_rig.configuration.datasheet import (
        Datasheet,
        format_figures,
        new_rig_text,
        rig_figures,
    )
    from pneumatic_rig.configuration.rig_check import check_rig
    from pneumatic_rig.configuration.rig_file import load_rig_file, resolve_rig_file

    if args.rig_command == 'info':
        path = resolve_rig_file(args.rig)
        nodes = load_rig_file(path)
        check_rig(nodes, source=str(path))
        print(format_figures(rig_figures(nodes, source=str(path)), f'{path}:'))
        return 0
    if args.out.exists() and not args.force:
        raise ConfigError(str(args.out), '', 'exists; give --force to overwrite it')
    sheet = Datasheet(
        like=args.like,
        bore_m=args.bore,
        rod_diameter_m=args.rod,
        stroke_m=args.stroke,
        moving_mass_kg=args.mass,
        supply_gauge_pa=args.supply_gauge,
        second_rod_diameter_m=args.second_rod,
        rod_side=args.rod_side,
        end_volume_a_m3=args.end_volume_a,
        end_volume_b_m3=args.end_volume_b,
        tube_inner_diameter_m=args.tube_inner_diameter,
        tube_length_m=args.tube_length,
        external_force_n=args.external_force,
        position_m=args.position,
        static_friction_n=args.static_friction,
        description=args.description,
    )
    text = new_rig_text(sheet)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text, encoding='utf-8')
    nodes = load_rig_file(args.out)  # what was written reads back and passes the rig check
    check_rig(nodes, source=str(args.out))
    print(f'wrote {args.out}', file=sys.stderr)
    print(format_figures(rig_figures(nodes, source=str(args.out)), f'{args.out}:'))
    return 0
