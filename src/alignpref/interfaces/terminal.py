"""Answering queries in the terminal, one key per answer.

Keys: the option's number chooses it, ``u`` withdraws the last answer (its query is
shown again), ``q`` (or Ctrl-D) quits; once the budget is used up the labeler ends. In a
session of weak comparisons ``e`` answers "about equal"; in a session of rankings the
options' numbers are pressed best first, and the ranking is sent once one option is left
(it is ranked last); ``u`` then withdraws the last number pressed of a ranking in progress,
and a number pressed twice is refused. In a
terminal a key press is enough (keys pressed before a query is shown are discarded, so no
query is answered unseen); from a pipe, each line is one key. Every answer is committed to
the database before the next query is computed, so quitting, Ctrl-C or a crash loses
nothing: running the same session again resumes where it stopped. Text from the data is
shown with its control characters escaped (:func:`~alignpref.interfaces.render.terminal_safe`).

A trajectory query saves a plot of the paths (PNG) and prints its path; when a robot moves
along the trajectories (:class:`~alignpref.domains.base.RobotMotion`) it also saves each
option's animation (animated WebP, ``...-option-<n>.webp``) and prints their paths. When no
OpenGL backend can draw them, one notice says so and the labeler goes on with the plots.
"""

from __future__ import annotations

import os
import shutil
import termios
import tty
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import click

from alignpref.domains.base import Problem, TrajectoryDisplay
from alignpref.errors import AlignprefError, InvalidInputError, StateError
from alignpref.interfaces.animation import save_query_animations
from alignpref.interfaces.parsing import parse_whole_number
from alignpref.interfaces.render import query_terminal, trajectory_png
from alignpref.interfaces.session import Labeling, Progress
from alignpref.interfaces.store import AnnotatorRecord, SessionRecord, StaleQueryError
from alignpref.response import ABOUT_EQUAL, Answer, Ranking, ResponseModel, WeakComparison

UNDO_KEY = "u"
QUIT_KEY = "q"
ABOUT_EQUAL_KEY = "e"


def _save_animations(problem: Problem, items: tuple[int, ...], image_dir: Path, stem: str, notices: set[str]) -> None:
    """Save each option's animation beside the plot and print the paths; say once why, if they cannot be drawn."""
    if notices:
        return
    click.echo("Drawing the robot's motion of each option (rendered once, then cached)...")
    try:
        files = save_query_animations(problem.display, items, image_dir, stem)
    except AlignprefError as error:  # no OpenGL backend here, or the renderer failed: the plot is there
        notices.add(str(error))
        click.echo(f"Notice: no animations ({error}); the plot shows the paths.")
        return
    for number, file in enumerate(files, start=1):
        click.echo(f"Animation of option {number}: {file}")


def _show(progress: Progress, problem: Problem, image_dir: Path, width: int, notices: set[str]) -> None:
    session = progress.session
    query = progress.query
    click.echo("")
    if query is None and progress.waiting:
        click.echo(f"Session {session.name!r}: every query out now is with other annotators; run again later.")
        return
    if query is None:
        click.echo(click.style(f"Session {session.name!r}: all {session.budget} answers are in. Thank you!", bold=True))
        return
    title = f"Session {session.name!r}: query {progress.n_answers + 1} of {session.budget}"
    click.echo(click.style(title, bold=True))
    click.echo(query_terminal(problem, query.items, width))
    if isinstance(problem.display, TrajectoryDisplay):
        stem = f"session-{session.id}-query-{query.position}"
        image = image_dir / f"{stem}.png"
        image.write_bytes(trajectory_png(problem.display, query.items))
        click.echo(f"Plot: {image}")
        if problem.display.motion is not None:
            _save_animations(problem, query.items, image_dir, stem, notices)


def _option_number(key: str, n_options: int) -> int | None:
    """The option ``key`` chooses (1-based), or ``None``; only ASCII digits name one (``'²'.isdigit()`` is true)."""
    try:
        return parse_whole_number(key, "key", minimum=1, maximum=n_options)
    except InvalidInputError:
        return None


@dataclass
class _Keys:
    """Turns the key presses of one query into an answer of the session's response model.

    Attributes:
        model: the session's response model.
        items: the query's items, in the order shown.
        ranked: the option numbers (1-based) of a ranking in progress, best first.
    """

    model: ResponseModel
    items: tuple[int, ...]
    ranked: list[int] = field(default_factory=list)

    @property
    def ranking(self) -> bool:
        return isinstance(self.model, Ranking)

    def prompt(self) -> str:
        numbers = "/".join(str(n) for n in range(1, len(self.items) + 1))
        if self.ranking:
            so_far = f" (so far: {', '.join(map(str, self.ranked))})" if self.ranked else ""
            return f"{numbers} rank best first{so_far}, {UNDO_KEY} undo, {QUIT_KEY} quit > "
        equal = f", {ABOUT_EQUAL_KEY} about equal" if isinstance(self.model, WeakComparison) else ""
        return f"{numbers} choose{equal}, {UNDO_KEY} undo, {QUIT_KEY} quit > "

    def press(self, key: str) -> tuple[Answer | None, str | None]:
        """The answer ``key`` completes (or ``None``), and what to tell the person (or ``None``)."""
        if key == ABOUT_EQUAL_KEY and isinstance(self.model, WeakComparison):
            return ABOUT_EQUAL, None
        number = _option_number(key, len(self.items))
        if number is None:
            return None, f"Unknown key {key!r}."
        if not self.ranking:
            return self.items[number - 1], None
        if number in self.ranked:
            return None, f"Option {number} is ranked already; press another, or {UNDO_KEY} to take back the last."
        self.ranked.append(number)
        if len(self.ranked) < len(self.items) - 1:
            return None, None
        last = [n for n in range(1, len(self.items) + 1) if n not in self.ranked]
        order = self.ranked + last
        self.ranked = []
        return tuple(self.items[n - 1] for n in order), f"Ranking sent: {' > '.join(map(str, order))}."

    def take_back(self) -> bool:
        """Withdraw the last number of a ranking in progress; ``False`` when there is none."""
        if not self.ranked:
            return False
        self.ranked.pop()
        return True


_END_OF_INPUT = ("", "\x04")  # end of file, or Ctrl-D read without line editing


def _discard_typed_ahead(stdin: TextIO) -> None:
    """Forget keys pressed while the next query was being computed."""
    if stdin.isatty():
        termios.tcflush(stdin.fileno(), termios.TCIFLUSH)


def _read_key(stdin: TextIO) -> str | None:
    """One key press from a terminal, or one line from a pipe; ``None`` at the end of input.

    The terminal is put in cbreak mode without flushing its input, so a key pressed
    after the prompt appeared is never lost; Ctrl-C still raises ``KeyboardInterrupt``.
    """
    if not stdin.isatty():
        line = stdin.readline()
        return line.strip().lower() if line else None
    descriptor = stdin.fileno()
    settings = termios.tcgetattr(descriptor)
    try:
        tty.setcbreak(descriptor, termios.TCSANOW)
        key = os.read(descriptor, 8).decode(stdin.encoding or "utf-8", "replace")
    finally:
        termios.tcsetattr(descriptor, termios.TCSADRAIN, settings)
    if key in _END_OF_INPUT:
        return None
    click.echo(key if key.isprintable() else "")
    return key.strip().lower()


def run_terminal(
    labeling: Labeling, session: SessionRecord, annotator: AnnotatorRecord, image_dir: Path, stdin: TextIO
) -> Progress:
    """Ask the session's queries until the budget is used up or the person quits; return the progress then."""
    problem = labeling.problem(session)
    width = min(shutil.get_terminal_size((100, 24)).columns, 140)
    image_dir.mkdir(parents=True, exist_ok=True)
    progress = labeling.progress_for(session.id, annotator.id)
    notices: set[str] = set()  # why animations cannot be drawn, once known
    model = session.response_model
    _discard_typed_ahead(stdin)
    _show(progress, problem, image_dir, width, notices)
    keys = _Keys(model, progress.query.items if progress.query is not None else ())
    while (query := progress.query) is not None:
        if keys.items != query.items:
            keys = _Keys(model, query.items)
        click.echo(keys.prompt(), nl=False)
        key = _read_key(stdin)
        if key is None:
            click.echo("")
            return progress
        if key == QUIT_KEY:
            return progress
        if not key:
            continue
        if key == UNDO_KEY and keys.take_back():
            click.echo("Last number of the ranking taken back.")
            continue
        if key == UNDO_KEY:
            if progress.last_answer is None:
                click.echo("Nothing undone: there is no answer to undo.")
                continue
            try:
                progress = labeling.undo(session.id, annotator.id, progress.last_answer.id)
            except StateError as error:
                click.echo(f"Nothing undone: {error}.")
                continue
            click.echo("Last answer withdrawn; its query again:")
        else:
            answer, message = keys.press(key)
            if message is not None:
                click.echo(message)
            if answer is None:
                continue
            try:
                progress = labeling.answer(session.id, annotator.id, query.id, answer)
            except StaleQueryError:
                progress = labeling.progress_for(session.id, annotator.id)
                click.echo("Someone else answered this query meanwhile; here is the current one:")
        keys = _Keys(model, progress.query.items if progress.query is not None else ())
        _discard_typed_ahead(stdin)
        _show(progress, problem, image_dir, width, notices)
    return progress
