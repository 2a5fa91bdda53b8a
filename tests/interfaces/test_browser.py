"""End to end in a real browser: create a session, answer, undo, kill the server, restart, resume.

Playwright drives Debian's Chromium (``/usr/bin/chromium``; Playwright cannot download its own
browser here) against ``alignpref serve`` running in a subprocess that the test SIGKILLs.
"""

from __future__ import annotations

import signal
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import tiny_problems
from conftest import running_server
from playwright.sync_api import Page, expect, sync_playwright

from alignpref.interfaces.store import Store
from alignpref.problems import learner_for

DOMAIN = "tiny_problems:text_problem"
OPERATOR_TOKEN = "browser-test-operator-token"
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


@contextmanager
def server(database: Path) -> Iterator[tuple[subprocess.Popen[str], str]]:
    """``alignpref serve`` of the test's domain on a free port: the process and its base URL."""
    with running_server(database, "--domain", DOMAIN, operator_token=OPERATOR_TOKEN) as started:
        yield started


def shown_items(page: Page) -> tuple[int, ...]:
    """The item indices of the options on the annotator page, in their order."""
    return tuple(
        page.locator("form.choose input[name=choice]").evaluate_all("inputs => inputs.map(i => Number(i.value))")
    )


def reference_queries(answers: list[int], learner_seed: int) -> list[tuple[int, ...]]:
    learner = learner_for(tiny_problems.text_problem(0), "mutual_information", n_samples=100, random_state=learner_seed)
    asked = []
    for answer in answers:
        asked.append(tuple(int(i) for i in learner.ask()))
        learner.tell(learner.ask(), answer)
    return [*asked, tuple(int(i) for i in learner.ask())]


def test_answers_survive_a_killed_server_and_the_session_resumes(tmp_path: Path, chromium: str) -> None:
    database = tmp_path / "labels.sqlite"
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=chromium, args=CHROMIUM_FLAGS)
        page = browser.new_page()
        page.set_default_timeout(30_000)
        with server(database) as (process, base):
            page.goto(f"{base}/operator/login?token={OPERATOR_TOKEN}")
            expect(page.locator("h1")).to_have_text("Labeling sessions")
            page.fill("input[name=name]", "e2e")
            page.select_option("select[name=policy]", "mutual_information")
            page.fill("input[name=budget]", "4")
            page.fill("input[name=samples]", "100")
            page.fill("textarea[name=annotators]", "ann")
            page.click("text=Create session and links")
            link = page.locator("code.link-url").inner_text()
            path = link.removeprefix(base)
            assert path.startswith("/label/")

            page.goto(link)
            expect(page.locator(".progress")).to_contain_text("Query 1 of 4")
            first = shown_items(page)
            page.click("text=Choose 1")  # a click
            expect(page.locator(".progress")).to_contain_text("Query 2 of 4")
            second = shown_items(page)
            page.wait_for_load_state()  # the keyboard script of the new page has run
            page.keyboard.press("2")  # a key
            expect(page.locator(".progress")).to_contain_text("Query 3 of 4")
            third = shown_items(page)
            page.click("text=Choose 2")
            expect(page.locator(".progress")).to_contain_text("Query 4 of 4")
            page.wait_for_load_state()
            page.keyboard.press("u")  # undo the third answer: its query again
            expect(page.locator(".progress")).to_contain_text("Query 3 of 4")
            assert shown_items(page) == third

            process.send_signal(signal.SIGKILL)
            process.wait(30)
        with pytest.raises(Exception, match="ERR_CONNECTION_REFUSED"):
            page.goto(link)

        store = Store(database)
        session = store.session_by_name("e2e")
        history = [(a.query.items, a.choice) for a in store.state(session.id).answers]
        assert history == [(first, first[0]), (second, second[1])]
        reference = reference_queries([choice for _, choice in history], session.learner_seed)
        assert [first, second, third] == reference

        with server(database) as (process, base):
            page.goto(base + path)
            expect(page.locator(".progress")).to_contain_text("Query 3 of 4")
            assert shown_items(page) == third
            page.click("text=Choose 1")
            expect(page.locator(".progress")).to_contain_text("Query 4 of 4")
            fourth = shown_items(page)
            assert fourth == reference_queries([first[0], second[1], third[0]], session.learner_seed)[3]
            page.wait_for_load_state()
            page.keyboard.press("1")
            expect(page.locator("h1")).to_have_text("All 4 answers are in. Thank you!")

            page.goto(f"{base}/operator")  # the operator cookie outlived the server
            page.click("text=e2e")
            expect(page.locator("dl.settings")).to_contain_text("4 of 4")
            expect(page.locator("svg.chart circle")).to_have_count(3)
            expect(page.locator("table.list tbody tr")).to_have_count(5)  # four in force, one undone
            expect(page.locator("table.list tr.undone")).to_have_count(1)
        browser.close()
