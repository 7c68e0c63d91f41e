"""What the benchmark scripts share: the start of their command line, their JSON report.

Not a benchmark itself (``run_all.py`` runs ``bench_*.py`` only); the scripts import it as
``_common``, their own folder being the first on ``sys.path``.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any


def bench_parser(description: str, domain_id: int) -> argparse.ArgumentParser:
    """A parser showing ``description`` (the script's docstring) as written.

    With ``--domain-id`` (the ROS domain the benchmark runs in; default ``$BENCH_DOMAIN_ID``,
    else ``domain_id``, one per script so that two benchmarks do not meet) and ``--json``
    (a file to write the results to).
    """
    parser = argparse.ArgumentParser(
        description=description, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        '--domain-id', type=int, default=int(os.environ.get('BENCH_DOMAIN_ID', str(domain_id)))
    )
    parser.add_argument('--json', type=Path, help='write the results there')
    return parser


def write_json(result: dict[str, Any], json_path: Path | None) -> None:
    """Write ``result`` as indented JSON to ``json_path`` if given (the ``--json`` file)."""
    if json_path:
        json_path.write_text(json.dumps(result, indent=2))


def report(result: dict[str, Any], json_path: Path | None) -> None:
    """Print ``result`` as indented JSON, and write it to ``json_path`` if given."""
    print(json.dumps(result, indent=2))
    write_json(result, json_path)
