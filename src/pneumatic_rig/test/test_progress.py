"""Progress output: a tqdm bar on a terminal only; a file or a pipe gets a few plain lines."""

from __future__ import annotations

import io
import re
import subprocess
import sys
from pathlib import Path

from pneumatic_rig.runtime.progress import progress_bar

MODULE = 'pneumatic_rig.runtime.progress'


class _Terminal(io.StringIO):
    """A stream that says it is a terminal."""

    def isatty(self) -> bool:
        return True


class _FakeClock:
    """Wall time that advances ``step_s`` at every reading."""

    def __init__(self, step_s: float) -> None:
        self.t_s = 0.0
        self.step_s = step_s

    def __call__(self) -> float:
        self.t_s += self.step_s
        return self.t_s


def test_a_file_gets_a_few_plain_lines_over_a_long_run_and_the_last_says_done() -> None:
    stream = io.StringIO()
    clock = _FakeClock(0.01)  # 10 ms of wall time per update: 150 s for the run
    bar = progress_bar(15.0, 'laship_step_10mm', stream=stream, clock=clock)
    assert bar.style == 'lines'
    for k in range(15_001):  # a 1 kHz loop reporting every sample
        bar.update(k * 1e-3)
    bar.close()
    bar.close()  # idempotent
    text = stream.getvalue()
    lines = text.splitlines()  # splits on '\r' too: a redrawn bar would count every redraw
    assert 2 <= len(lines) < 100, text
    assert '\r' not in text and '\x1b' not in text
    progress = re.compile(r'laship_step_10mm: \d+\.\d / 15\.0 s simulated')
    assert all(progress.fullmatch(line) for line in lines[:-1]), text
    assert lines[-1].startswith('laship_step_10mm: done, 15.0 / 15.0 s simulated in ')


def test_plain_lines_come_at_most_once_a_second_whatever_the_interval_asked() -> None:
    stream = io.StringIO()
    bar = progress_bar(100.0, 'x', stream=stream, interval_s=0.0, clock=_FakeClock(0.1))
    for k in range(1000):  # 100 s of wall time
        bar.update(k * 0.1)
    bar.close()
    assert len(stream.getvalue().splitlines()) <= 101


def test_a_run_stopped_early_says_so() -> None:
    stream = io.StringIO()
    with progress_bar(15.0, 'ipa_step', stream=stream, clock=_FakeClock(0.01)) as bar:
        bar.update(6.0)
    assert (
        stream.getvalue()
        .splitlines()[-1]
        .startswith('ipa_step: stopped, 6.0 / 15.0 s simulated in ')
    )


def test_a_wall_clock_run_whose_last_tick_came_says_done() -> None:
    """Its last reading stamped a tick before the end (19.999 of 20 s): shown as 20.0 / 20.0,
    and done, not stopped."""
    stream = io.StringIO()
    with progress_bar(20.0, 'laship_sine_8mm', stream=stream, clock=_FakeClock(0.01)) as bar:
        bar.update(19.999)
    assert stream.getvalue().splitlines()[-1].startswith('laship_sine_8mm: done, 20.0 / 20.0 s')
    stream = io.StringIO()
    with progress_bar(0.04, 'short', stream=stream, clock=_FakeClock(0.01)) as bar:
        bar.update(0.0)  # shown as 0.0 / 0.0, but it never advanced
    # its wall time (a few tens of ms on the fake clock) in ms, not "in 0.0 s"
    last = stream.getvalue().splitlines()[-1]
    assert re.fullmatch(r'short: stopped, 0\.0 / 0\.0 s simulated in [1-9]\d ms', last), last


def test_a_terminal_gets_a_tqdm_bar() -> None:
    stream = _Terminal()
    bar = progress_bar(15.0, 'laship_step_10mm', stream=stream)
    assert bar.style == 'bar'
    for k in range(1501):
        bar.update(k * 0.01)
    bar.close()
    text = stream.getvalue()
    assert '\r' in text  # redrawn in place
    assert 'laship_step_10mm:' in text and '%|' in text and '/15.0 sim s' in text
    assert 's simulated' not in text  # no plain lines on a terminal


def test_disabled_shows_nothing() -> None:
    for stream in (io.StringIO(), _Terminal()):
        bar = progress_bar(15.0, 'quiet', enabled=False, stream=stream)
        assert bar.style == 'off' and not bar.enabled
        bar.update(7.0)
        bar.close()
        assert stream.getvalue() == ''


def test_simulate_into_a_file_logs_under_100_lines(tmp_path: Path) -> None:
    log = tmp_path / 'simulate.log'
    command = Path(sys.executable).parent / 'pneumatic-rig'
    if not command.exists():  # not in a venv: the module is the same command
        argv = [sys.executable, '-m', 'pneumatic_rig.cli.main']
    else:
        argv = [str(command)]
    with log.open('w') as out:
        result = subprocess.run(
            [*argv, 'simulate', 'laship_step_2mm', '--out', str(tmp_path / 'out'), '--no-plots'],
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            timeout=300,
        )
    text = log.read_text()
    assert result.returncode == 0, text
    lines = text.splitlines()
    assert len(lines) < 100, text
    assert '\r' not in text, 'a tqdm bar was drawn into the file'
    assert any(line.startswith('laship_step_2mm: done, 15.0 / 15.0 s simulated') for line in lines)
    assert (tmp_path / 'out' / 'metrics.json').is_file()
