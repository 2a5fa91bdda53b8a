"""Feedback the way people give it, on the labeling side: "about equal" and rankings stored, replayed, exported.

Sessions of weak comparisons and rankings run with the stand-in learner of ``feedback_learners.py``
(today's learner models choices only; ``session_learner`` refuses them, which is tested here too).
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest
from feedback_learners import StandInLearners
from labeling_helpers import alignpref_executable, subprocess_env
from sites import OPERATOR_TOKEN
from sqlalchemy import delete

from alignpref.errors import InvalidInputError
from alignpref.interfaces.parsing import parse_decimal
from alignpref.interfaces.session import Labeling
from alignpref.interfaces.store import Store, snapshots
from alignpref.interfaces.terminal import run_terminal
from alignpref.interfaces.web import OPERATOR_TOKEN_SETTING, create_app, new_token, token_hash
from alignpref.response import ABOUT_EQUAL, Choice, Ranking, ResponseModel, WeakComparison

PAIRS = "tiny_problems:text_problem"
THREES = "tiny_problems:ranked_text_problem"
DOMAINS = (PAIRS, THREES)
WEAK = {"model": "weak", "delta": 0.1}


def new_session(store: Store, feedback: ResponseModel, name: str = "s") -> int:
    record = store.create_session(
        name=name,
        domain="tiny",
        policy="random",
        budget=5,
        problem_seed=0,
        learner_seed=1,
        n_samples=10,
        learner_fingerprint="f" * 64,
        feedback=feedback,
    )
    return record.id


@pytest.mark.parametrize(
    ("feedback", "items", "answer", "choice", "ranking", "exported"),
    [
        (Choice(), [3, 7], 7, 7, None, 7),
        (WeakComparison(0.5), [3, 7], 3, 3, None, 3),
        (WeakComparison(0.5), [3, 7], ABOUT_EQUAL, ABOUT_EQUAL, None, -1),
        (Ranking(), [3, 7, 5], (5, 3, 7), 5, (5, 3, 7), [5, 3, 7]),
        (Ranking(), [2, 4, 6, 8], (8, 2, 6, 4), 8, (8, 2, 6, 4), [8, 2, 6, 4]),
    ],
)
def test_each_answer_type_reads_back_as_it_was_given(
    database: str,
    feedback: ResponseModel,
    items: list[int],
    answer: int | tuple[int, ...],
    choice: int,
    ranking: tuple[int, ...] | None,
    exported: int | list[int],
) -> None:
    store = Store(database)
    session_id = new_session(store, feedback)
    alice = store.add_annotator(session_id, "alice", None)
    query = store.record_query(session_id, 0, step=0, items=items)
    store.record_answer(session_id, alice.id, query.id, answer)
    store.close()

    reopened = Store(database)
    session = reopened.session(session_id)
    assert session is not None
    assert session.response_model == feedback
    (stored,) = reopened.state(session_id).answers
    assert (stored.answer_type, stored.choice, stored.ranking, stored.answer) == (
        feedback.name,
        choice,
        ranking,
        answer,
    )
    (row,) = reopened.answer_log(session_id)
    record = row.as_json()
    assert (record["answer_type"], record["answer"], record["items"]) == (feedback.name, exported, items)
    assert record["choice"] == (None if answer == ABOUT_EQUAL else choice)
    reopened.close()


@pytest.mark.parametrize(
    ("feedback", "items", "answer", "message"),
    [
        (Choice(), [3, 7], ABOUT_EQUAL, "choice: item -1 is not in the shown query"),
        (Choice(), [3, 7], (3, 7), r"choice: item \(3, 7\) is not in the shown query"),
        (WeakComparison(0.1), [3, 7], 5, "answer: item 5 is not in the query"),
        (WeakComparison(0.1), [3, 7], (3, 7), "answer: expected the preferred item's index or ABOUT_EQUAL"),
        (Ranking(), [3, 7, 5], 3, "answer: expected a ranking of the query's 3 items"),
        (Ranking(), [3, 7, 5], (3, 7), "answer: expected a ranking of the query's 3 items.*got 2 items"),
        (Ranking(), [3, 7, 5], (3, 3, 7), "answer: ranks item 3 twice"),
        (Ranking(), [3, 7, 5], (3, 7, 9), "answer: item 9 is not in the query"),
    ],
)
def test_an_answer_the_sessions_model_does_not_give_is_refused_and_nothing_is_stored(
    database: str, feedback: ResponseModel, items: list[int], answer: object, message: str
) -> None:
    store = Store(database)
    session_id = new_session(store, feedback)
    alice = store.add_annotator(session_id, "alice", None)
    query = store.record_query(session_id, 0, step=0, items=items)
    with pytest.raises(InvalidInputError, match=message):
        store.record_answer(session_id, alice.id, query.id, answer)  # type: ignore[arg-type]
    assert store.answer_log(session_id) == []
    assert store.state(session_id).pending == query
    store.close()


def test_todays_learner_refuses_sessions_of_other_feedback_by_name(sqlite_database: str) -> None:
    labeling = Labeling(Store(sqlite_database))
    for feedback in ("ranking", {"model": "weak", "delta": 0.3}, WeakComparison(0.0)):
        with pytest.raises(InvalidInputError, match=r"^feedback: '(weak|ranking)' answers need a learner"):
            labeling.create_session(f"s-{feedback}", PAIRS, "random", 3, feedback=feedback)
    with pytest.raises(InvalidInputError, match="feedback: unknown response model 'stars'"):
        labeling.create_session("stars", PAIRS, "random", 3, feedback="stars")
    assert labeling.store.summaries() == []
    session = labeling.create_session("c", PAIRS, "random", 3, feedback="choice")
    assert session.response_model == Choice()


def test_a_model_that_cannot_answer_the_domains_queries_is_refused(sqlite_database: str) -> None:
    labeling = Labeling(Store(sqlite_database), learners=StandInLearners())
    with pytest.raises(
        InvalidInputError, match=r"feedback: weak comparisons answer pairs of items \(k = 2\), got k = 3"
    ):
        labeling.create_session("w", THREES, "random", 3, feedback={"model": "weak", "delta": 0.1})


def test_replay_tells_each_stored_answer_exactly_as_it_was_given(database: str) -> None:
    learners = StandInLearners()
    store = Store(database)
    labeling = Labeling(store, learners=learners)
    weak = labeling.create_session("w", PAIRS, "mutual_information", 6, learner_seed=3, n_samples=50, feedback=WEAK)
    ranked = labeling.create_session(
        "r", THREES, "mutual_information", 4, learner_seed=3, n_samples=50, feedback="ranking"
    )
    alice = store.add_annotator(weak.id, "alice", None)
    bob = store.add_annotator(ranked.id, "bob", None)
    for position in range(5):
        query = labeling.progress(weak.id).query
        assert query is not None
        labeling.answer(weak.id, alice.id, query.id, ABOUT_EQUAL if position % 2 == 0 else query.items[1])
    progress = labeling.undo(weak.id, alice.id, labeling.progress(weak.id).last_answer.id)  # type: ignore[union-attr]
    for turn in range(3):
        query = labeling.progress(ranked.id).query
        assert query is not None
        order = [query.items[(turn + shift) % 3] for shift in range(3)]
        labeling.answer(ranked.id, bob.id, query.id, tuple(reversed(order)) if turn == 1 else tuple(order))

    given = {
        session_id: [(answer.query.items, answer.answer) for answer in store.state(session_id).answers]
        for session_id in (weak.id, ranked.id)
    }
    assert [answer for _, answer in given[weak.id]] == [
        ABOUT_EQUAL if position % 2 == 0 else items[1] for position, (items, _) in enumerate(given[weak.id])
    ]
    assert len(given[weak.id]) == 4  # the fifth was withdrawn
    assert [answer for _, answer in given[ranked.id]] == [
        (items[0], items[1], items[2])
        if turn == 0
        else (items[0], items[2], items[1])
        if turn == 1
        else (items[2], items[0], items[1])
        for turn, (items, _) in enumerate(given[ranked.id])
    ]
    pending = {session_id: labeling.progress(session_id).query for session_id in (weak.id, ranked.id)}
    assert pending[weak.id] == progress.query

    with store.engine.begin() as connection:  # no snapshots: a full replay from the stored answers alone
        connection.execute(delete(snapshots))
    store.close()
    replayed = StandInLearners()
    resumed = Labeling(Store(database), learners=replayed)
    for session_id in (weak.id, ranked.id):
        shown = resumed.progress(session_id).query
        assert shown is not None
        assert pending[session_id] is not None
        assert shown.items == pending[session_id].items  # type: ignore[union-attr]
        assert resumed.estimate(session_id).n_answers == len(given[session_id])  # replays, asking each stored query
        assert replayed.built[-1].told_ == given[session_id]
    resumed.store.close()


def feedback_site(database: str, budget: int = 4) -> tuple[Labeling, object, dict[str, tuple[int, str]]]:
    """An app with a weak session of pairs and a ranking session of threes (stand-in learners); its links."""
    store = Store(database)
    store.set_setting(OPERATOR_TOKEN_SETTING, token_hash(OPERATOR_TOKEN))
    labeling = Labeling(store, allowed_domains=DOMAINS, learners=StandInLearners())
    app = create_app(labeling, DOMAINS)
    links = {}
    for name, domain, feedback in (("weak", PAIRS, {"model": "weak", "delta": 0.25}), ("ranking", THREES, "ranking")):
        session = labeling.create_session(
            name, domain, "random", budget, learner_seed=2, n_samples=30, feedback=feedback
        )
        token = new_token()
        store.add_annotator(session.id, "ann", token_hash(token))
        links[name] = (session.id, token)
    return labeling, app, links


def test_the_page_offers_about_equal_or_ranking_and_the_exports_carry_the_answer_type(sqlite_database: str) -> None:
    labeling, app, links = feedback_site(sqlite_database)
    client = app.test_client()  # type: ignore[attr-defined]
    weak_id, weak_token = links["weak"]
    rank_id, rank_token = links["ranking"]
    page = client.get(f"/label/{weak_token}").get_data(as_text=True)
    assert 'name="equal" value="1"' in page
    assert 'data-key="e"' in page
    page = client.get(f"/label/{rank_token}").get_data(as_text=True)
    assert "Rank the options, best first" in page
    assert 'name="ranking"' in page
    assert "ranking.js" in page
    assert 'name="choice"' not in page

    pair = labeling.progress(weak_id).query
    assert pair is not None
    response = client.post(f"/label/{weak_token}/answer", data={"query_id": str(pair.id), "equal": "1"})
    assert response.status_code == 303
    second = labeling.progress(weak_id).query
    assert second is not None
    assert (
        client.post(
            f"/label/{weak_token}/answer", data={"query_id": str(second.id), "choice": str(second.items[1])}
        ).status_code
        == 303
    )
    three = labeling.progress(rank_id).query
    assert three is not None
    order = (three.items[2], three.items[0], three.items[1])
    response = client.post(
        f"/label/{rank_token}/answer", data={"query_id": str(three.id), "ranking": ",".join(map(str, order))}
    )
    assert response.status_code == 303

    operator = app.test_client()  # type: ignore[attr-defined]
    assert operator.get(f"/operator/login?token={OPERATOR_TOKEN}").status_code == 303
    rows = list(
        csv.DictReader(io.StringIO(operator.get(f"/operator/sessions/{weak_id}/answers.csv").get_data(as_text=True)))
    )
    assert [(row["answer_type"], row["answer"], row["choice"]) for row in rows] == [
        ("weak", "-1", ""),
        ("weak", str(second.items[1]), str(second.items[1])),
    ]
    (row,) = csv.DictReader(
        io.StringIO(operator.get(f"/operator/sessions/{rank_id}/answers.csv").get_data(as_text=True))
    )
    assert (row["answer_type"], json.loads(row["answer"]), row["choice"], json.loads(row["items"])) == (
        "ranking",
        list(order),
        str(order[0]),
        list(three.items),
    )
    lines = operator.get(f"/operator/sessions/{rank_id}/answers.jsonl").get_data(as_text=True).splitlines()
    assert [(json.loads(line)["answer_type"], json.loads(line)["answer"]) for line in lines] == [
        ("ranking", list(order))
    ]
    page = operator.get(f"/operator/sessions/{rank_id}").get_data(as_text=True)
    assert " &gt; ".join(map(str, order)) in page
    assert "ranking" in page
    page = operator.get(f"/operator/sessions/{weak_id}").get_data(as_text=True)
    assert "about equal" in page
    assert "delta 0.25" in page


MALFORMED_WEAK = [
    {"equal": "0"},
    {"equal": "2"},
    {"equal": ""},
    {"equal": "true"},
    {"equal": "1", "choice": "0"},
    {"ranking": "0,1"},
    {},
]
MALFORMED_RANKINGS = [
    "",
    ",",
    "1,,2",
    "1;2;3",
    "٣,1,2",
    "-1,1,2",
    "1,2,3,4,5",
    "9" * 5000,
    ",".join(["1"] * 5000),
]


def test_malformed_weak_or_ranking_answers_are_a_400_and_store_nothing(sqlite_database: str) -> None:
    labeling, app, links = feedback_site(sqlite_database)
    client = app.test_client()  # type: ignore[attr-defined]
    weak_id, weak_token = links["weak"]
    pair = labeling.progress(weak_id).query
    assert pair is not None
    for fields in MALFORMED_WEAK:
        response = client.post(f"/label/{weak_token}/answer", data={"query_id": str(pair.id), **fields})
        assert response.status_code == 400, fields
        assert "choose again" in response.get_data(as_text=True)
    rank_id, rank_token = links["ranking"]
    three = labeling.progress(rank_id).query
    assert three is not None
    a, b, c = (str(item) for item in three.items)
    outside = str(next(item for item in range(7) if item not in three.items))
    rankings = [*MALFORMED_RANKINGS, f"{a},{b}", f"{a},{a},{b}", f"{a},{b},{outside}", f"{a},{b},{c},{a}"]
    for ranking in rankings:
        response = client.post(f"/label/{rank_token}/answer", data={"query_id": str(three.id), "ranking": ranking})
        assert response.status_code == 400, ranking
    for fields in ({"choice": a}, {"equal": "1"}, {"choice": a, "ranking": f"{a},{b},{c}"}):
        assert client.post(f"/label/{rank_token}/answer", data={"query_id": str(three.id), **fields}).status_code == 400
    assert labeling.store.answer_log(weak_id) == []
    assert labeling.store.answer_log(rank_id) == []


def test_the_operator_form_refuses_other_feedback_with_todays_learner(sqlite_database: str) -> None:
    store = Store(sqlite_database)
    store.set_setting(OPERATOR_TOKEN_SETTING, token_hash(OPERATOR_TOKEN))
    app = create_app(Labeling(store, allowed_domains=DOMAINS), DOMAINS)
    operator = app.test_client()
    operator.get(f"/operator/login?token={OPERATOR_TOKEN}")
    form = {
        "name": "x",
        "domain": PAIRS,
        "policy": "random",
        "budget": "3",
        "seed": "0",
        "samples": "50",
        "annotators": "eve",
    }
    for fields, message in [
        ({"feedback": "weak", "delta": "0.2"}, "feedback: &#39;weak&#39; answers need a learner that models them"),
        ({"feedback": "ranking"}, "feedback: &#39;ranking&#39; answers need a learner"),
        ({"feedback": "stars"}, "feedback: unknown feedback &#39;stars&#39;; choose one of choice, weak, ranking"),
        (
            {"feedback": "weak", "delta": "nan"},
            "delta: expected a decimal number &gt;= 0 such as 0.1, got &#39;nan&#39;",
        ),
        ({"feedback": "weak", "delta": "-1"}, "delta: expected a decimal number"),
    ]:
        response = operator.post("/operator/sessions", data=form | fields)
        assert response.status_code == 400, fields
        assert message in response.get_data(as_text=True), fields
    assert store.summaries() == []
    assert operator.post("/operator/sessions", data=form | {"feedback": "choice"}).status_code == 201
    (summary,) = store.summaries()
    assert summary.session.response_model == Choice()


@pytest.mark.parametrize(("text", "value"), [("0", 0.0), ("0.25", 0.25), (" 1.5 ", 1.5), ("12", 12.0)])
def test_a_decimal_is_read_from_ascii_digits_only(text: str, value: float) -> None:
    assert parse_decimal(text, "delta") == value


@pytest.mark.parametrize("text", ["", ".5", "1.", "1e3", "nan", "inf", "1_0", "٣", "-0.1", "0x1", "1" * 13])
def test_anything_else_is_not_a_decimal(text: str) -> None:
    with pytest.raises(InvalidInputError, match=r"^delta: expected a decimal number"):
        parse_decimal(text, "delta")


def run_keys(labeling: Labeling, session_id: int, keys: list[str], tmp_path: Path) -> None:
    session = labeling.store.session(session_id)
    assert session is not None
    person = labeling.store.annotator_by_name(session_id, "terminal") or labeling.store.add_annotator(
        session_id, "terminal", None
    )
    run_terminal(labeling, session, person, tmp_path / "images", io.StringIO("".join(f"{key}\n" for key in keys)))


def test_the_terminal_takes_about_equal_with_its_key(
    sqlite_database: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    labeling = Labeling(Store(sqlite_database), learners=StandInLearners())
    session = labeling.create_session("w", PAIRS, "random", 4, learner_seed=2, n_samples=30, feedback=WEAK)
    first = labeling.progress(session.id).query
    assert first is not None
    run_keys(labeling, session.id, ["e", "x", "3", "2", "u", "e", "q"], tmp_path)
    shown = capsys.readouterr().out
    assert "1/2 choose, e about equal, u undo, q quit > " in shown
    assert "Unknown key 'x'." in shown
    assert "Unknown key '3'." in shown
    assert "Last answer withdrawn" in shown
    answers = labeling.store.state(session.id).answers
    assert [(answer.answer_type, answer.answer) for answer in answers] == [("weak", ABOUT_EQUAL), ("weak", ABOUT_EQUAL)]
    assert answers[0].query.items == first.items


def test_the_terminal_takes_a_ranking_as_number_keys_in_order(
    sqlite_database: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    labeling = Labeling(Store(sqlite_database), learners=StandInLearners())
    session = labeling.create_session("r", THREES, "random", 3, learner_seed=2, n_samples=30, feedback="ranking")
    # 2 twice (refused), e (no key of rankings), u takes the 2 back, then 3 1: the ranking 3 > 1 > 2;
    # then 1 3 (1 > 3 > 2); then 4 (no such option), 2 1 (2 > 1 > 3), the budget is used up.
    run_keys(labeling, session.id, ["2", "2", "e", "u", "3", "1", "1", "3", "4", "2", "1"], tmp_path)
    shown = capsys.readouterr().out
    assert "1/2/3 rank best first, u undo, q quit > " in shown
    assert "1/2/3 rank best first (so far: 2), u undo, q quit > " in shown
    assert "Option 2 is ranked already" in shown
    assert "Unknown key 'e'." in shown
    assert "Unknown key '4'." in shown
    assert "Last number of the ranking taken back." in shown
    assert "Ranking sent: 3 > 1 > 2." in shown
    answers = labeling.store.state(session.id).answers
    orders = [(3, 1, 2), (1, 3, 2), (2, 1, 3)]
    assert [answer.answer for answer in answers] == [
        tuple(answer.query.items[n - 1] for n in order) for answer, order in zip(answers, orders, strict=True)
    ]
    assert all(answer.answer_type == "ranking" for answer in answers)
    assert labeling.progress(session.id).complete


def test_alignpref_label_refuses_other_feedback_in_one_line_and_checks_it_on_resume(tmp_path: Path) -> None:
    import subprocess

    database = tmp_path / "labels.sqlite"
    command = [alignpref_executable(), "label", PAIRS, "--db", str(database), "--session", "mine"]
    refused = subprocess.run(
        [*command, "--feedback", "weak"],
        check=False,
        input="q\n",
        env=subprocess_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert refused.returncode == 1
    assert "Error: feedback: 'weak' answers need a learner that models them" in refused.stderr
    assert "Traceback" not in refused.stderr
    first = subprocess.run(
        command, check=False, input="q\n", env=subprocess_env(), capture_output=True, text=True, timeout=60
    )
    assert first.returncode == 0, first.stderr
    assert "1/2 choose, u undo, q quit > " in first.stdout
    resumed = subprocess.run(
        [*command, "--feedback", "ranking"],
        check=False,
        input="q\n",
        env=subprocess_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert resumed.returncode == 2
    assert "was created with --feedback choice, not ranking" in resumed.stderr
