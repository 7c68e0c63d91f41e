"""Run every benchmark in bench/ (bench_*.py) one after another; each prints its own figures.

The 10-minute soak (bench_soak.py) runs only with ``--soak``.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def main() -> int:
    status = 0
    for script in sorted(Path(__file__).parent.glob('bench_*.py')):
        if script.name == 'bench_soak.py' and '--soak' not in sys.argv[1:]:
            continue
        print(f'== {script.name}', flush=True)
        status |= subprocess.run([sys.executable, str(script)]).returncode
    return status


if __name__ == '__main__':
    sys.exit(main())
