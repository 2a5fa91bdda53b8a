"""Sweeps run as real processes: start one in its own process group, watch its runs, signal it."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

#: A sweep of 12 runs (4 seeds x 3 policies) of a fraction of a second each, long enough to be interrupted midway.
SWEEP = ["run", "synthetic", "--quick", "--seeds", "4", "--policies", "mi,ll,rho", "--queries", "20", "--no-progress"]
SWEEP_RUNS = 12
#: A grid of 2 cells x 3 seeds x 2 policies = 12 runs like those of SWEEP.
GRID = ["run", "synthetic", "--quick", "--seeds", "3", "--policies", "mi,ll", "--queries", "20", "--no-progress"]
GRID += ["--grid", "agreement=0.8,0.9"]
GRID_CELLS = ("agreement=0.8", "agreement=0.9")
#: Generous bound on any wait for a process; a test never asserts how fast something is.
PATIENCE = 180.0


def cli(*arguments: str) -> list[str]:
    """The ``alignpref`` command line run by this interpreter (the venv's, importing this checkout)."""
    return [sys.executable, "-m", "alignpref.cli", *arguments]


def finished_runs(results: Path) -> list[Path]:
    """The metrics files of the finished runs in ``results`` (a sweep's folder, or a grid's with one per cell)."""
    return sorted([*results.glob("runs/*/*.metrics.parquet"), *results.glob("*/runs/*/*.metrics.parquet")])


def temporary_files(results: Path) -> list[Path]:
    return sorted(results.rglob("*.tmp"))


def group_is_gone(process_group: int) -> bool:
    """Wait until no process of ``process_group`` is left (workers included); False if some stay."""
    deadline = time.monotonic() + PATIENCE
    while time.monotonic() < deadline:
        try:
            os.killpg(process_group, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


class Sweep:
    """A command-line sweep in its own session, as a terminal would run it (Ctrl-C signals the whole group)."""

    def __init__(self, arguments: list[str]) -> None:
        self.process = subprocess.Popen(
            cli(*arguments),
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
            start_new_session=True,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )

    def wait_for_file(self, path: Path) -> None:
        deadline = time.monotonic() + PATIENCE
        while not path.exists():
            assert self.process.poll() is None, f"the sweep ended early: {self.process.communicate()}"
            assert time.monotonic() < deadline, f"{path} did not appear"
            time.sleep(0.02)

    def wait_for_runs(self, results: Path, count: int) -> int:
        """Wait until at least ``count`` runs are stored; returns how many are."""
        deadline = time.monotonic() + PATIENCE
        while len(finished_runs(results)) < count:
            assert self.process.poll() is None, f"the sweep ended early: {self.process.communicate()}"
            assert time.monotonic() < deadline, f"fewer than {count} runs were stored"
            time.sleep(0.02)
        return len(finished_runs(results))

    def signal_group(self, number: signal.Signals) -> None:
        """Send ``number`` to every process of the sweep (driver and workers), as Ctrl-C in a terminal does."""
        with contextlib.suppress(ProcessLookupError):  # every process of the group has already exited
            os.killpg(self.process.pid, number)

    def finish(self) -> tuple[int, str, str]:
        """Wait for the driver to exit: its exit code, stdout and stderr."""
        stdout, stderr = self.process.communicate(timeout=PATIENCE)
        return self.process.returncode, stdout, stderr
