"""The learner of ``alignpref serve`` works in a child process (issue 23.4): the requests never wait on its GIL.

The server process only reads pools and writes answers; the child tops the pools up and tells the
server each new query (to draw it ahead); it ends with its server however the server ends, and one
that died is started again, going on from the database.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from labeling_helpers import HERE, process_alive

from alignpref.interfaces.session import Labeling
from alignpref.interfaces.store import Store
from alignpref.interfaces.worker import LEARNER_BLAS_THREAD_TIMEOUT, LearnerProcess

DOMAIN = "tiny_problems:feature_problem"
PATIENCE = 180.0  # seconds: a bound on waiting (a loaded machine), never a claim about speed


@pytest.fixture(autouse=True)
def _children_import_tiny_problems(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(HERE), os.environ.get("PYTHONPATH")])))


def _session(store: Store, people: int, budget: int = 6) -> tuple[int, list[int]]:
    session = Labeling(store).create_session(
        "served", DOMAIN, "mutual_information", budget, learner_seed=3, n_samples=100, pool_size=2
    )
    return session.id, [store.sessions.add_annotator(session.id, f"p{n}", None).id for n in range(people)]


def _until(condition, what: str):  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + PATIENCE
    while time.monotonic() < deadline:
        found = condition()
        if found:
            return found
        time.sleep(0.05)
    raise AssertionError(f"gave up waiting for {what}")


def test_the_servers_learner_works_in_a_child_process_that_tells_it_each_new_query(database: str) -> None:
    store = Store(database)
    session_id, (ann,) = _session(store, 1)
    told: list[tuple[int, tuple[int, ...]]] = []
    labeling = Labeling(store, background=True, on_new_query=lambda session, items: told.append((session.id, items)))
    try:
        worker = labeling.worker
        assert isinstance(worker, LearnerProcess)
        assert worker.pid is not None
        assert worker.pid != os.getpid()
        query = _until(lambda: labeling.progress_for(session_id, ann).query, "the first pool")
        labeling.answer(session_id, ann, query.id, query.items[0])
        _until(lambda: len(store.log.state(session_id).pool_queries) == 3, "the top-up after the answer")
        pool = store.log.state(session_id).pool_queries
        _until(lambda: len(told) == 3, "the server to hear of the three queries")
        assert sorted(told) == sorted((session_id, q.items) for q in pool)
        assert labeling._learned == {}  # no learner was built in the server's process
    finally:
        labeling.close()
    assert worker._child is not None
    assert worker._child.poll() is not None
    replayed = Labeling(Store(database)).learner(session_id)  # replay (no worker) asks the stored top-ups again
    pool = store.log.state(session_id).pool(labeling.clock())
    assert [tuple(q) for q in replayed.pending_] == [entry.query.items for entry in pool]


def test_the_learner_process_ends_when_its_server_is_killed(tmp_path: Path) -> None:
    database = tmp_path / "labels.sqlite"
    Store(database).close()
    script = (
        "import sys, time\n"
        "from alignpref.interfaces.session import Labeling\n"
        "from alignpref.interfaces.store import Store\n"
        f"labeling = Labeling(Store({str(database)!r}), background=True)\n"
        "print(labeling.worker.pid, flush=True)\n"
        "time.sleep(600)\n"
    )
    server = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert server.stdout is not None
    child = int(server.stdout.readline())
    assert process_alive(child)
    server.send_signal(signal.SIGKILL)
    server.wait(30)
    _until(lambda: not process_alive(child), "the learner process to end with its server")


def test_a_learner_process_that_died_is_started_again_and_goes_on_from_the_database(tmp_path: Path) -> None:
    store = Store(tmp_path / "labels.sqlite")
    session_id, (ann,) = _session(store, 1)
    labeling = Labeling(store, background=True)
    try:
        worker = labeling.worker
        assert isinstance(worker, LearnerProcess)
        query = _until(lambda: labeling.progress_for(session_id, ann).query, "the first pool")
        first = worker.pid
        assert first is not None
        os.kill(first, signal.SIGKILL)
        _until(lambda: worker._child is not None and worker._child.poll() is not None, "the learner process to die")
        labeling.answer(session_id, ann, query.id, query.items[0])  # its notification starts another
        _until(lambda: len(store.log.state(session_id).pool_queries) == 3, "the top-up after the answer")
        assert worker.pid not in (None, first)
    finally:
        labeling.close()


@pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="reads the child's environment in /proc")
@pytest.mark.parametrize("set_by_user", [None, "12"])
def test_the_learner_process_sleeps_its_openblas_threads_soon_unless_told_otherwise(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, set_by_user: str | None
) -> None:
    if set_by_user is None:
        monkeypatch.delenv("OPENBLAS_THREAD_TIMEOUT", raising=False)
    else:
        monkeypatch.setenv("OPENBLAS_THREAD_TIMEOUT", set_by_user)
    database = tmp_path / "labels.sqlite"
    Store(database).close()
    worker = LearnerProcess(f"sqlite:///{database}", lambda session_id, items: None)
    worker.start()
    try:
        assert worker.pid is not None
        environment = dict(
            entry.split("=", 1) for entry in Path(f"/proc/{worker.pid}/environ").read_text().split("\0") if "=" in entry
        )
    finally:
        worker.stop()
    assert environment["OPENBLAS_THREAD_TIMEOUT"] == (set_by_user or LEARNER_BLAS_THREAD_TIMEOUT)


_LEARNER_BITS = """
import hashlib
import numpy as np
import alignpref as ap
rng = np.random.default_rng(0)
items = rng.standard_normal((40, 15))
truth = ap.UnitSpherePrior(15).sample(1, rng)[0]
learner = ap.Learner(ap.LinearReward(), items, prior=ap.UnitSpherePrior(15), beta=5.0, n_samples=500, random_state=3)
person = ap.SimulatedHuman(items @ truth, 5.0, random_state=1)
digest = hashlib.sha256()
for _ in range(6):
    batch = learner.ask(3)
    learner.tell(batch[0], person.answer(batch[0]))
    digest.update(batch.tobytes())
for shape in (((500, 15), (15, 81)), ((1000, 500), (500, 32))):
    digest.update((rng.random(shape[0]) @ rng.random(shape[1])).tobytes())
digest.update(learner.belief().samples.tobytes())
print(digest.hexdigest())
"""


def test_the_sleeping_openblas_threads_leave_the_learners_bits_alone() -> None:
    """The timeout changes how OpenBLAS's threads wait, not how many there are: the same products, to the bit."""

    def bits(environment: dict[str, str]) -> str:
        done = subprocess.run(
            [sys.executable, "-c", _LEARNER_BITS], env=environment, capture_output=True, text=True, check=True
        )
        return done.stdout.strip()

    base = {key: value for key, value in os.environ.items() if not key.startswith(("OPENBLAS_", "OMP_"))}
    assert bits(base) == bits(base | {"OPENBLAS_THREAD_TIMEOUT": LEARNER_BLAS_THREAD_TIMEOUT})
