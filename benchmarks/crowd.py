"""Labeling with a crowd (issue 23): request latency and answer rate for 20 and 50 annotators who read each query.

Two campaigns on the synthetic domain (pi^MI, 500 posterior samples, one session whose pool holds one
query per annotator), each annotator a thread with its own HTTP connection that opens its page (at a time drawn within
the first think time), reads the query for a think time drawn uniformly within 50% of ``--think``
seconds, answers, and goes on with the page the answer returns, until the
budget is used up:

- 20 annotators, one ``alignpref serve`` (24 request threads) on SQLite;
- 50 annotators, two ``alignpref serve`` processes (30 threads each) on one PostgreSQL database
  (``--postgres URL``; its tables are emptied first), each annotator on one of the two.

It prints, per campaign: answers stored and per second, the answer POST's and the page GET's median
and 95th percentile latency (the GETs that found a query ready, and the waiting pages apart), 5xx and
409 answers, how long an annotator waited for a query after answering (the learner choosing the next
one), and a check that every acknowledged answer is stored exactly once. Then, with ``--rho``, pi^rho on
the feeding domain (the heaviest learner), without HTTP: the time from an answer to its effect on the
pool (the top-up chosen given it), by the number of queries pending. The machine and the load average
(``uptime``'s 1-minute figure) before and after each part are printed beside it. With ``--learner``, only
the crowd's learner in this process: per answer, the answer with its catch-up, the learner's readings of the
log and the top-ups' writes. Nothing here is a test.

    python benchmarks/crowd.py --postgres postgresql+psycopg://alignpref:alignpref@127.0.0.1:5432/DBNAME --rho
"""

from __future__ import annotations

import argparse
import http.client
import os
import random
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import urllib.parse
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import create_engine, text

from alignpref.experiments.provenance import cpu_model
from alignpref.interfaces.session import Labeling
from alignpref.interfaces.store import Store, metadata
from alignpref.interfaces.web import new_token, token_hash
from alignpref.interfaces.web.annotator import WAITING_REFRESH_SECONDS

DOMAIN = "synthetic"
QUERY_ID = re.compile(r'name="query_id" value="(\d+)"')
CHOICE = re.compile(r'name="choice" value="(\d+)"')


@dataclass
class Campaign:
    """One campaign's settings."""

    name: str
    annotators: int
    servers: int
    threads: int
    budget: int


@dataclass(eq=False)
class Annotator(threading.Thread):
    """Opens its page, reads the query for ``think`` seconds, answers; the answer's response is its next page."""

    base: str
    token: str
    think: float
    poll: float
    seed: int
    latency: dict[str, list[float]] = field(default_factory=lambda: {"GET": [], "GET waiting": [], "POST": []})
    statuses: list[int] = field(default_factory=list)
    acknowledged: list[int] = field(default_factory=list)
    waits: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        super().__init__(daemon=True)
        address = urllib.parse.urlsplit(self.base)
        self.connection = http.client.HTTPConnection(address.hostname or "", address.port, timeout=300)
        self.rng = random.Random(self.seed)

    def request(self, method: str, path: str, body: str | None = None) -> tuple[int, str, float]:
        headers = {"Content-Type": "application/x-www-form-urlencoded"} if body is not None else {}
        start = time.perf_counter()
        self.connection.request(method, path, body=body, headers=headers)
        response = self.connection.getresponse()
        page = response.read().decode()
        elapsed = time.perf_counter() - start
        self.statuses.append(response.status)
        return response.status, page, elapsed

    def reading(self) -> float:
        """One think time: uniform within 50% of ``think`` (people do not all answer in step)."""
        return self.think * self.rng.uniform(0.5, 1.5)

    def run(self) -> None:
        time.sleep(self.rng.uniform(0.0, self.think))  # people open their links over one think time, not at once
        status, page, elapsed = self.request("GET", f"/label/{self.token}")
        waiting_since: float | None = None
        while status == 200:
            found = QUERY_ID.search(page)
            if found is None:
                if "answers are in" in page:
                    break
                waiting_since = waiting_since or time.perf_counter()
                time.sleep(self.poll)  # the waiting page asks again after its refresh, as a browser does
                status, page, elapsed = self.request("GET", f"/label/{self.token}")
                self.latency["GET waiting" if QUERY_ID.search(page) is None else "GET"].append(elapsed)
                continue
            if waiting_since is not None:
                self.waits.append(time.perf_counter() - waiting_since)
                waiting_since = None
            time.sleep(self.reading())  # reading the query
            item = CHOICE.findall(page)[-1]
            body = f"query_id={found.group(1)}&choice={item}"
            status, page, elapsed = self.request("POST", f"/label/{self.token}/answer", body)
            self.latency["POST"].append(elapsed)
            if status == 200:
                self.acknowledged.append(int(found.group(1)))
                if QUERY_ID.search(page) is None and "answers are in" not in page:
                    waiting_since = time.perf_counter()
            elif status == 409:  # not taken: the page shows the current query
                status = 200
        self.connection.close()


def _empty_postgres(url: str) -> None:
    engine = create_engine(url)
    metadata.drop_all(engine)
    with engine.begin() as connection:
        connection.execute(text("DROP TABLE IF EXISTS alembic_version"))
    engine.dispose()


def _percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.array(values) * 1000, q)) if values else float("nan")


def run(url: str, campaign: Campaign, think: float, poll: float, log: Path) -> dict[str, float]:
    """One campaign on the empty database ``url``."""
    store = Store(url)
    session = Labeling(store).create_session(
        campaign.name,
        DOMAIN,
        "mutual_information",
        campaign.budget,
        learner_seed=0,
        n_samples=500,
        pool_size=campaign.annotators,
    )
    tokens = [new_token() for _ in range(campaign.annotators)]
    for n, token in enumerate(tokens):
        store.sessions.add_annotator(session.id, f"annotator-{n}", token_hash(token))
    executable = str(Path(sys.executable).with_name("alignpref"))
    command = [executable, "serve", "--port", "0", "--db", url, "--domain", DOMAIN, "--threads", str(campaign.threads)]
    servers, bases = [], []
    with log.open("a") as errors:
        for _ in range(campaign.servers):
            server = subprocess.Popen(
                command,
                env=os.environ | {"ALIGNPREF_OPERATOR_TOKEN": new_token()},
                stdout=subprocess.PIPE,
                stderr=errors,
                text=True,
            )
            assert server.stdout is not None
            found = re.search(r"on (http://127\.0\.0\.1:\d+) from", server.stdout.readline())
            if found is None:
                raise SystemExit(f"a server did not start; see {log}")
            servers.append(server)
            bases.append(found.group(1))
    try:
        start = time.perf_counter()
        while len(store.log.state(session.id).pool(datetime.now(UTC))) < campaign.annotators:
            time.sleep(0.1)  # the operator sends the links once the first pool is chosen
        first_pool = time.perf_counter() - start
        annotators = [Annotator(bases[n % len(bases)], token, think, poll, seed=n) for n, token in enumerate(tokens)]
        start = time.perf_counter()
        for annotator in annotators:
            annotator.start()
        for annotator in annotators:
            annotator.join()
        elapsed = time.perf_counter() - start
    finally:
        stopping = time.perf_counter()
        for server in servers:
            server.terminate()
        for server in servers:
            try:
                server.wait(120)
            except subprocess.TimeoutExpired:
                server.kill()
                server.wait()
        stop_seconds = time.perf_counter() - stopping
    state = store.log.state(session.id)
    stored = [answer.query.id for answer in state.answers]
    top_ups = sorted(query.added_at for query in state.pool_queries)[campaign.annotators :]  # after the first pool
    learner_rate = (len(top_ups) - 1) / (top_ups[-1] - top_ups[0]).total_seconds() if len(top_ups) > 1 else np.nan
    acknowledged = sorted(query_id for a in annotators for query_id in a.acknowledged)
    store.close()
    statuses = [status for a in annotators for status in a.statuses]
    gets = [t for a in annotators for t in a.latency["GET"]]
    waiting = [t for a in annotators for t in a.latency["GET waiting"]]
    posts = [t for a in annotators for t in a.latency["POST"]]
    waits = [t for a in annotators for t in a.waits]
    return {
        "answers": len(stored),
        "answers_per_second": len(acknowledged) / elapsed,
        "server_errors": sum(status >= 500 for status in statuses),
        "refused": statuses.count(409),
        "stored_once": float(acknowledged == sorted(stored) and len(set(stored)) == len(stored)),
        "post_p50": _percentile(posts, 50),
        "post_p95": _percentile(posts, 95),
        "get_p50": _percentile(gets, 50),
        "get_p95": _percentile(gets, 95),
        "waiting_pages": len(waiting),
        "waiting_get_p95": _percentile(waiting, 95),
        "wait_p50": _percentile(waits, 50) / 1000,
        "wait_p95": _percentile(waits, 95) / 1000,
        "waits": len(waits),
        "first_pool": first_pool,
        "stop_seconds": stop_seconds,
        "people_rate": campaign.annotators / think,
        "learner_rate": learner_rate,
    }


def _bound(result: dict[str, float]) -> str:
    """What held the answer rate: the learner when annotators were left without a query, else the people."""
    return "the learner" if result["waits"] else "the people (think time)"


def rho_latency(n_answers: int, pool_size: int) -> list[tuple[int, float]]:
    """pi^rho on the feeding domain, in process: per answer, the seconds until the pool holds a query chosen given it.

    One annotator per pool query answers in turn (no HTTP); the learner works in its background worker as
    in ``alignpref serve``. Returns ``(queries pending when the answer came, seconds)`` per answer.
    """
    folder = Path(tempfile.mkdtemp(prefix="alignpref-rho-"))
    try:
        store = Store(folder / "labels.sqlite")
        labeling = Labeling(store, background=True)
        session = labeling.create_session(
            "rho", "feeding", "rho", n_answers + pool_size, learner_seed=0, n_samples=500, pool_size=pool_size
        )  # room for a top-up after each of the n_answers timed answers
        people = [labeling.add_annotator(session.id, f"p{n}", link=False)[0] for n in range(pool_size)]
        timings: list[tuple[int, float]] = []
        turn = 0
        while len(timings) < n_answers:
            person = people[turn % pool_size]
            turn += 1
            progress = labeling.progress_for(session.id, person.id)
            while progress.query is None and not progress.complete:
                time.sleep(0.02)
                progress = labeling.progress_for(session.id, person.id)
            if progress.complete or progress.query is None:
                break
            pending = len(store.log.state(session.id).pool(labeling.clock()))
            start = time.perf_counter()
            answered = labeling.answer(session.id, person.id, progress.query.id, progress.query.items[0])
            revision = answered.last_answer.revision if answered.last_answer is not None else 0
            while True:
                state = store.log.state(session.id)
                if any(q.given_revision >= (revision or 0) for q in state.pool_queries):
                    timings.append((pending, time.perf_counter() - start))
                    break
                if state.complete or not state.has_room():
                    n_answers = len(timings)  # no top-up can follow this answer: the end
                    break
                time.sleep(0.005)
        labeling.close()
        store.close()
        return timings
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def learner_cycle(url: str, n_answers: int = 190) -> dict[str, list[float]]:
    """The crowd's learner in this process, without HTTP: 20 annotators answer in turn (pi^MI, 500 samples, pool
    20), each answer followed by its catch-up. Returns the seconds of each answer with its catch-up, of each of
    the learner's readings of the log, and of each top-up's write (which holds the session's lock)."""
    store = Store(url)
    labeling = Labeling(store)
    session = labeling.create_session("learner", DOMAIN, "mutual_information", n_answers + 10, learner_seed=0,
                                      n_samples=500, pool_size=20)  # fmt: skip
    people = [labeling.add_annotator(session.id, f"p{n}", link=False)[0] for n in range(20)]
    labeling.catch_up(session.id)
    spent: dict[str, list[float]] = {"answer and catch-up": [], "reading the log": [], "top-up write": []}

    def timed(name: str, method: Any) -> Any:
        def call(*args: Any, **kwargs: Any) -> Any:
            began = time.perf_counter()
            try:
                return method(*args, **kwargs)
            finally:
                spent[name].append(time.perf_counter() - began)

        return call

    store.log.learner_log = timed("reading the log", store.log.learner_log)  # type: ignore[method-assign]
    store.log.add_top_ups = timed("top-up write", store.log.add_top_ups)  # type: ignore[method-assign]
    rng = np.random.default_rng(0)
    for n in range(n_answers):
        query = labeling.progress_for(session.id, people[n % 20].id).query
        assert query is not None, "the learner left the pool empty"
        began = time.perf_counter()
        labeling.answer(session.id, people[n % 20].id, query.id, query.items[int(rng.integers(2))])
        spent["answer and catch-up"].append(time.perf_counter() - began)
    labeling.close()
    store.close()
    return spent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--postgres", help="a PostgreSQL URL for the 50-annotator campaign (its tables are emptied)")
    parser.add_argument("--think", type=float, default=5.0, help="seconds each annotator reads a query [5]")
    parser.add_argument(
        "--poll", type=float, default=WAITING_REFRESH_SECONDS, help="seconds a waiting page waits to ask again [2]"
    )
    parser.add_argument("--rho", action="store_true", help="also time pi^rho's top-ups on the feeding domain")
    parser.add_argument("--rho-answers", type=int, default=24, help="answers of the pi^rho part [24]")
    parser.add_argument("--only", choices=["sqlite", "postgres"], help="run one campaign only")
    parser.add_argument("--budget", type=int, help="answers per campaign [120 on SQLite, 200 on PostgreSQL]")
    parser.add_argument(
        "--learner", action="store_true", help="only time the learner in this process, on --postgres or SQLite"
    )
    args = parser.parse_args()
    if args.learner:
        print_learner_cycle(args.postgres)
        return
    folder = Path(tempfile.mkdtemp(prefix="alignpref-crowd-"))
    campaigns = []
    if args.only in (None, "sqlite"):
        campaigns.append(
            ("SQLite", f"sqlite:///{folder / 'crowd.sqlite'}", Campaign("sqlite-20", 20, 1, 24, args.budget or 120))
        )
    if args.postgres and args.only in (None, "postgres"):
        campaigns.append(("PostgreSQL", args.postgres, Campaign("postgres-50", 50, 2, 30, args.budget or 200)))
    rows = []
    try:
        for name, url, campaign in campaigns:
            if name == "PostgreSQL":
                _empty_postgres(url)
            before = os.getloadavg()[0]
            result = run(url, campaign, args.think, args.poll, folder / "server.log")
            rows.append((name, campaign, result, before, os.getloadavg()[0]))
            print(f"{name}: {result} (load {before:.1f}, {os.getloadavg()[0]:.1f})", file=sys.stderr, flush=True)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    print(
        f"synthetic domain, pi^MI, 500 samples, pool = annotators, think time {args.think:g} s +- 50% per answer, "
        f"a waiting page asks again after {args.poll:g} s"
    )
    print()
    print(
        "| database | annotators (servers) | answers | answers/s | 5xx | 409 | stored once | POST p50 / p95 (ms) "
        "| GET p50 / p95 (ms), query ready | answers left without a next query | wait for a query p50 / p95 (s) "
        "| people's pace, learner's top-ups (per s) | bound by | first pool (s) | load before, after |"
    )
    print("|---|---|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---|---:|---|")
    for name, campaign, r, before, after in rows:
        print(
            f"| {name} | {campaign.annotators} ({campaign.servers}) | {r['answers']:.0f} | "
            f"{r['answers_per_second']:.2f} | {r['server_errors']:.0f} | {r['refused']:.0f} | "
            f"{'yes' if r['stored_once'] else 'NO'} | {r['post_p50']:.0f} / {r['post_p95']:.0f} | "
            f"{r['get_p50']:.0f} / {r['get_p95']:.0f} | {r['waits']:.0f} | "
            f"{r['wait_p50']:.2f} / {r['wait_p95']:.2f} | {r['people_rate']:.1f}, {r['learner_rate']:.1f} | "
            f"{_bound(r)} | {r['first_pool']:.0f} | {before:.1f}, {after:.1f} |"
        )
    if args.rho:
        before = os.getloadavg()[0]
        timings = rho_latency(n_answers=args.rho_answers, pool_size=4)
        after = os.getloadavg()[0]
        print()
        print("pi^rho, feeding domain, 500 samples, pool of 4: seconds from an answer to a top-up chosen given it")
        print()
        print("| queries pending at the answer | answers | median (s) | p95 (s) | max (s) |")
        print("|---:|---:|---:|---:|---:|")
        for pending in sorted({p for p, _ in timings}):
            seconds = np.array([t for p, t in timings if p == pending])
            print(
                f"| {pending} | {len(seconds)} | {np.median(seconds):.2f} | {np.percentile(seconds, 95):.2f} | "
                f"{seconds.max():.2f} |"
            )
        print()
        print(f"load average (1 min) {before:.1f} before, {after:.1f} after")
    print()
    print(f"CPU: {cpu_model()}, {os.cpu_count()} CPUs")


def print_learner_cycle(postgres: str | None) -> None:
    """:func:`learner_cycle` on ``postgres`` (emptied first) or a temporary SQLite file, as a table of medians."""
    folder = Path(tempfile.mkdtemp(prefix="alignpref-learner-"))
    try:
        if postgres:
            _empty_postgres(postgres)
        spent = learner_cycle(postgres or f"sqlite:///{folder / 'learner.sqlite'}")
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    print(f"the crowd's learner in one process on {'PostgreSQL' if postgres else 'SQLite'}: 20 annotators in turn, "
          "pi^MI, 500 samples, pool 20")  # fmt: skip
    print()
    print("| step | calls | median (ms) | mean (ms) | mean of the last 50 (ms) |")
    print("|---|---:|---:|---:|---:|")
    for name, seconds in spent.items():
        values = 1e3 * np.array(seconds)
        print(f"| {name} | {len(values)} | {np.median(values):.1f} | {values.mean():.1f} | {values[-50:].mean():.1f} |")
    print()
    print(f"CPU: {cpu_model()}, {os.cpu_count()} CPUs")


if __name__ == "__main__":
    main()
