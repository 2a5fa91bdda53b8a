"""Fixtures of the experiment tests."""

from __future__ import annotations

import signal
from collections.abc import Callable, Iterator

import pytest
from sweep_processes import Sweep


@pytest.fixture
def start_sweep() -> Iterator[Callable[[list[str]], Sweep]]:
    """Start command-line sweeps; any still running at the end of the test is killed with its group."""
    started: list[Sweep] = []

    def start(arguments: list[str]) -> Sweep:
        sweep = Sweep(arguments)
        started.append(sweep)
        return sweep

    yield start
    for sweep in started:
        if sweep.process.poll() is None:
            sweep.signal_group(signal.SIGKILL)
            sweep.process.communicate()
        else:
            sweep.signal_group(signal.SIGKILL)  # workers left behind by a driver that exited
