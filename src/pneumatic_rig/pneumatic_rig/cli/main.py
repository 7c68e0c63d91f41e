"""``pneumatic-rig``: simulate, run, record, measure and plot pneumatic servo rigs.

Every subcommand has ``--help``. Bad scenario or rig files end with one line naming the file
and the key, and exit status 2; a run of the node processes that fails (a node exited, the rig
did not come up, nothing commanded after the start) with the reason and its logs, status 1.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import signal
import sys
import threading
from collections.abc import Iterator, Sequence

from pneumatic_rig_model.errors import ConfigError

__all__ = ['EXIT_CONFIG', 'EXIT_RUN', 'VERBS', 'build_parser', 'main']

EXIT_CONFIG = 2
EXIT_RUN = 1

#: the subcommands, in the order ``--help`` lists them; each one a module of this package
#: with ``HELP`` (and optionally ``DESCRIPTION``), ``add_arguments(parser)`` and ``main(args)``
VERBS = (
    'simulate',
    'run',
    'metrics',
    'plot',
    'compare',
    'validate',
    'demo',
    'record',
    'rig',
    'replay',
    'identify',
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='pneumatic-rig', description=__doc__.split('\n\n')[0])
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    for verb in VERBS:
        module = importlib.import_module(f'pneumatic_rig.cli.{verb}')
        description = getattr(module, 'DESCRIPTION', module.HELP)
        p = sub.add_parser(verb, help=module.HELP, description=description)
        module.add_arguments(p)
        p.set_defaults(func=module.main, parser=p)
    return parser


@contextlib.contextmanager
def _sigterm_as_exit() -> Iterator[None]:
    """SIGTERM ends a verb as SIGINT does, through its clean-up (a run stops the node
    processes it started, a recording closes its bag), exit status 143; the default handler
    ended the process at once and left a run's nodes running. Main thread only (a verb that
    installs its own handler, as ``record``, replaces this one for its time)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def terminated(signum: int, frame: object) -> None:
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def main(argv: Sequence[str] | None = None) -> int:
    from pneumatic_rig.analysis.bag import BagError
    from pneumatic_rig.runtime.run_errors import RigRunError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with _sigterm_as_exit():
            return int(args.func(args) or 0)
    except (ConfigError, BagError, OSError) as error:
        print(f'error: {error}', file=sys.stderr)
        return EXIT_CONFIG
    except RigRunError as error:  # the first line: what and where the logs are
        print(f'error: the run failed: {str(error).splitlines()[0]}', file=sys.stderr)
        return EXIT_RUN
    except KeyboardInterrupt:
        print('interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
