"""The learner off the request path: a background worker that keeps every session's learner and pool up to date.

:class:`LearnerWorker` is the loop: a write (an answer, an undo, an assignment that found the pool
empty) notifies it; it also polls the sessions' revisions, so writes of other processes, and work left
pending by a server that was killed, are picked up. For each session that changed it calls
:meth:`~alignpref.interfaces.session.Labeling.catch_up`: the answers are told to the learner (the
posterior update) and the pool is topped up, one session at a time, one worker per session across
processes (the learner lock), in the order of the session's revisions. A worker keeps the learner lock of
a session it caught up until the session has been idle for :data:`LEASE_IDLE_SECONDS` (at most
:data:`MAX_KEPT_LOCKS` at once): servers on one database would otherwise take turns at a session, and each
turn replays (asks again) the top-ups the other chose, doubling the learner's work; the worker that keeps
it sees the other servers' answers at its next poll. The cost: while that worker is busy with another
session's step, the session waits for it (other servers' workers are refused, and try again after
:data:`REFUSED_RETRY_SECONDS`, however often their own server writes meanwhile).

``alignpref serve`` runs that loop in a child process (:class:`LearnerProcess`, ``python -m
alignpref.interfaces.worker``), not in a thread of the server: the learner's work is numpy calls
between stretches of Python that hold the GIL, and in a thread those stretches held every request of
the server back (``docs/labeling.md`` gives the measurements). The requests only read the pool and
write an answer; the child reads its database URL from the first line of its standard input, then one
session id per line (a notification); it writes ``SESSION_ID ITEMS_JSON`` per query it adds to a pool,
so the server draws its animations ahead. It runs at a lower priority than the server
(:data:`LEARNER_NICENESS`), so that on a busy machine the requests get the CPU first, and its OpenBLAS
threads sleep soon between products instead of spinning (:data:`LEARNER_BLAS_THREAD_TIMEOUT`). It ends when
its standard input ends: when the server stops it, and when the server dies however it died (the pipe
closes), so it never outlives the server.
A child that died is started again at the next notification; its work is in the database, so a new
one goes on where it stopped.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable

from alignpref.interfaces.session import Labeling

_logger = logging.getLogger(__name__)

POLL_SECONDS = 0.25
"""How often the worker looks for sessions that changed without telling it (other processes, a restart)."""

LEASE_IDLE_SECONDS = 30.0
"""How long a worker keeps the learner lock of a session that has not changed (then another process may take it)."""

MAX_KEPT_LOCKS = 8
"""The most sessions whose learner locks one worker keeps at once (each a PostgreSQL connection of its own)."""

REFUSED_RETRY_SECONDS = 1.0
"""How long a worker refused a session's learner lock (another process keeps it) waits before it tries again."""


class LearnerWorker:
    """Brings the learners of changed sessions up to date in a background thread (see the module doc).

    Args:
        labeling: the sessions.
        poll_seconds: the time between two looks at the sessions' revisions.
    """

    def __init__(
        self, labeling: Labeling, poll_seconds: float = POLL_SECONDS, lease_idle_seconds: float = LEASE_IDLE_SECONDS
    ) -> None:
        self.labeling = labeling
        self.poll_seconds = poll_seconds
        self.lease_idle_seconds = lease_idle_seconds
        self._wanted: set[int] = set()
        self._done: dict[int, int] = {}  # session id -> revision its learner was brought up to date at
        self._kept: dict[int, float] = {}  # session id -> when (monotonic) it was last caught up, its lock kept
        self._refused: dict[int, float] = {}  # session id -> when (monotonic) its poll may try the lock again
        self._condition = threading.Condition()
        self._stopping = False
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        """Start the thread (once)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="alignpref-learner", daemon=True)
            self._thread.start()

    def stop(self, timeout: float = 30.0) -> None:
        """Ask the thread to stop and wait for its current step to end."""
        with self._condition:
            self._stopping = True
            self._condition.notify_all()
        if self._thread is not None:
            self._thread.join(timeout)

    def notify(self, session_id: int) -> None:
        """Tell the worker that ``session_id`` changed."""
        with self._condition:
            self._wanted.add(session_id)
            self._condition.notify_all()

    def _run(self) -> None:
        while True:
            with self._condition:
                if not self._wanted and not self._stopping:
                    self._condition.wait(self.poll_seconds)
                if self._stopping:
                    self._release(list(self._kept), block=True)
                    return
                wanted, self._wanted = self._wanted, set()
            idle_since = time.monotonic() - self.lease_idle_seconds
            self._release([session_id for session_id, last in self._kept.items() if last < idle_since])
            try:
                revisions = self.labeling.store.log.revisions()
            except Exception:
                _logger.exception("the learner worker could not read the sessions")
                continue
            now = time.monotonic()
            changed = sorted(
                session_id
                for session_id, revision in revisions.items()
                if (session_id in wanted or self._done.get(session_id) != revision)
                and self._refused.get(session_id, 0.0) <= now
            )
            for session_id in changed:
                self._step(session_id, revisions[session_id])

    def _step(self, session_id: int, revision: int) -> None:
        keep = session_id in self._kept or len(self._kept) < MAX_KEPT_LOCKS
        try:
            if self.labeling.catch_up(session_id, block=False, keep_lock=keep):
                self._done[session_id] = revision
                self._refused.pop(session_id, None)
                if keep:
                    self._kept[session_id] = time.monotonic()
            else:
                self._refused[session_id] = time.monotonic() + REFUSED_RETRY_SECONDS
        except Exception:
            _logger.exception("the learner of session %s cannot continue", session_id)
            self._done[session_id] = revision  # tried again when the session changes

    def _release(self, session_ids: list[int], *, block: bool = False) -> None:
        """Give up the learner locks of ``session_ids`` (idle sessions; all of them when stopping).

        A lock a thread of this process is using now (``block`` false) is given up at a later look.
        """
        for session_id in session_ids:
            try:
                if self.labeling.release_learner_lock(session_id, block=block):
                    self._kept.pop(session_id, None)
            except Exception:
                self._kept.pop(session_id, None)
                _logger.exception("the learner lock of session %s could not be released", session_id)


_STOP_SECONDS = 2.0  # how long a stopping child lets its current step go on before it exits

LEARNER_NICENESS = 10
"""How much lower than its server the learner process runs (``nice``): requests take the CPU first."""

LEARNER_BLAS_THREAD_TIMEOUT = "4"
"""``OPENBLAS_THREAD_TIMEOUT`` of the learner process (unless set already): its OpenBLAS threads busy-wait
``2^4`` cycles for the next product before they sleep, not OpenBLAS's default ``2^28`` (a tenth of a second).
Between a learner's small products the second thread otherwise spins on a core the requests need: on 2
loaded cores the crowd's learner took 155 ms a step with the default, 61 ms with this (docs/labeling.md).
The thread count is OpenBLAS's own, so the products, and the learner's bits, are the same."""

NewQueryCallback = Callable[[int, tuple[int, ...]], None]
"""Called in the server with a session id and the items of each query the child added to its pool."""


class LearnerProcess:
    """The worker in a child process (see the module doc), with the interface of :class:`LearnerWorker`.

    Args:
        url: the database URL (sent on the child's standard input, never on its command line).
        on_new_query: called with each query the child adds to a pool.
        poll_seconds: the child's time between two looks at the sessions' revisions.
    """

    def __init__(self, url: str, on_new_query: NewQueryCallback, poll_seconds: float = POLL_SECONDS) -> None:
        self.url = url
        self.on_new_query = on_new_query
        self.poll_seconds = poll_seconds
        self._lock = threading.Lock()
        self._child: subprocess.Popen[str] | None = None
        self._stopping = False

    @property
    def pid(self) -> int | None:
        """The child's process id (``None`` before it started)."""
        return None if self._child is None else self._child.pid

    def start(self) -> None:
        """Start the child (again, if it died)."""
        with self._lock:
            if self._stopping or (self._child is not None and self._child.poll() is None):
                return
            if self._child is not None:
                _logger.warning("the learner process ended (code %s); starting another", self._child.returncode)
            child = subprocess.Popen(
                [sys.executable, "-m", "alignpref.interfaces.worker", str(self.poll_seconds)],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                text=True,
                bufsize=1,
                env={"OPENBLAS_THREAD_TIMEOUT": LEARNER_BLAS_THREAD_TIMEOUT} | os.environ | {"PYTHONUNBUFFERED": "1"},
            )
            assert child.stdin is not None
            child.stdin.write(self.url + "\n")
            child.stdin.flush()
            self._child = child
            threading.Thread(target=self._read, args=(child,), name="alignpref-learner-queries", daemon=True).start()

    def notify(self, session_id: int) -> None:
        """Tell the child that ``session_id`` changed (a child that died is started again first)."""
        self.start()
        with self._lock:
            child = self._child
            if child is None or child.stdin is None or self._stopping:
                return
            try:
                child.stdin.write(f"{int(session_id)}\n")
                child.stdin.flush()
            except (BrokenPipeError, ValueError):  # it died meanwhile: the next notification starts another
                _logger.warning("the learner process could not be told of session %s", session_id)

    def stop(self, timeout: float = 30.0) -> None:
        """End the child: its standard input closes, its current step ends, then it exits."""
        with self._lock:
            self._stopping = True
            child = self._child
        if child is None:
            return
        if child.stdin is not None:
            with contextlib.suppress(BrokenPipeError):
                child.stdin.close()
        try:
            child.wait(timeout)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()

    def _read(self, child: subprocess.Popen[str]) -> None:
        assert child.stdout is not None
        for line in child.stdout:
            try:
                session_id, items = line.split(" ", 1)
                self.on_new_query(int(session_id), tuple(int(i) for i in json.loads(items)))
            except Exception:
                _logger.exception("a new query from the learner process could not be handled: %r", line)


def _child_main(poll_seconds: float) -> None:
    """The child of :class:`LearnerProcess`: the worker loop on the database named by the first line of stdin."""
    from alignpref.interfaces.store import Store

    logging.basicConfig(level=logging.WARNING, format="%(asctime)s learner %(levelname)s %(message)s")
    if hasattr(os, "nice"):
        os.nice(LEARNER_NICENESS)  # the people's pages first: the learner takes the CPU the requests leave
    url = sys.stdin.readline().strip()
    if not url:
        return
    store = Store(url)
    output = threading.Lock()

    def tell_server(session_id: int, items: tuple[int, ...]) -> None:
        with output:
            sys.stdout.write(f"{session_id} {json.dumps(list(items))}\n")
            sys.stdout.flush()

    labeling = Labeling(store, on_new_query=lambda session, items: tell_server(session.id, items))
    worker = LearnerWorker(labeling, poll_seconds)
    worker.start()
    try:
        for line in sys.stdin:  # ends when the server closes the pipe or dies
            if line.strip():
                worker.notify(int(line))
    finally:  # every write is its own transaction: a step cut short loses nothing, the next worker redoes it
        worker.stop(timeout=_STOP_SECONDS)
        store.close()


if __name__ == "__main__":
    _child_main(float(sys.argv[1]) if len(sys.argv) > 1 else POLL_SECONDS)
