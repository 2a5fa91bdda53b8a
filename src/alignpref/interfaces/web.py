"""The browser app: annotator pages behind per-annotator links, an operator page behind the operator token.

Server-rendered Flask pages; one small script adds keyboard shortcuts. Tokens come
from :func:`secrets.token_urlsafe`, are stored as SHA-256 hashes only and compared
in constant time. Any request without a valid token, or touching a query of
another session, gets the same bare 403 page.

The operator logs in with the operator token once; the cookie then holds a new random
session id, never the token. The database keeps only the id's hash and its expiry
(:data:`~alignpref.interfaces.limits.OPERATOR_SESSION_LIFETIME`); logout deletes it, and
a new operator token ends every login. The cookie is ``HttpOnly``, ``SameSite=Strict``,
limited to ``/operator``, and ``Secure`` when the request came over https (behind a
TLS-terminating proxy the WSGI server must be told so, e.g. waitress' ``url_scheme``).

Malformed input is a 4xx, never a 500: every number a form or URL carries goes through
:func:`~alignpref.interfaces.parsing.parse_whole_number` (ids in URLs through the ``<id:...>``
converter: 404 beyond 2**63 - 1), a body over
:data:`~alignpref.interfaces.limits.MAX_REQUEST_BYTES` is answered 413 before any token or
database is read, and the operator's settings are bounded (:mod:`~alignpref.interfaces.limits`).

Annotator (``/label/<token>``): the query waiting for an answer, progress, answer
with a click or a number key, undo with ``u``. An answer names its query and an undo the
answer it withdraws, so a duplicated or retried request changes nothing more (409). Operator (``/operator``, after
``/operator/login?token=...``): the sessions, a form to create one with annotator
links, each session's answers and current estimate, CSV and JSON-lines exports. In the CSV,
a text cell that starts with ``=``, ``+``, ``-``, ``@``, a tab or a carriage return gets a
leading ``'`` so that no spreadsheet runs it as a formula; the JSON lines keep every value as it is.

A robot's trajectories (a display with a :class:`~alignpref.domains.base.RobotMotion`) play
as animations side by side, started together by ``static/animation.js`` and replayed with
``r``, above the static views. Each is an animated WebP
(``/label/<token>/queries/<id>/option-<n>.webp``, behind the same token check as the static
views), rendered once and cached (:func:`~alignpref.interfaces.animation.item_animation_file`).
Rendering takes seconds, so it runs in background threads (two at a time, the newest
request first; it starts when the page is shown): until the file is ready the route answers
202 and the page asks again a second later, and no request thread waits, so answers are
never held up by drawing. Where nothing can render the route answers 503 and the page keeps
the static views with a one-line notice.
"""

from __future__ import annotations

import csv
import hashlib
import hmac
import io
import json
import queue
import secrets
import threading
from collections.abc import Callable
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path
from typing import Any

from flask import Flask, Response, abort, make_response, redirect, render_template, request, send_file, url_for
from werkzeug.routing import BaseConverter, ValidationError
from werkzeug.wrappers.response import Response as BaseResponse

from alignpref.acquisition import POLICY_NAMES
from alignpref.domains.base import FeatureDisplay, TextDisplay, TrajectoryDisplay
from alignpref.errors import AlignprefError, InvalidInputError, StateError
from alignpref.interfaces.animation import item_animation_file
from alignpref.interfaces.limits import (
    MAX_BUDGET,
    MAX_NEW_ANNOTATORS,
    MAX_REQUEST_BYTES,
    MAX_SAMPLES,
    MAX_SEED,
    OPERATOR_SESSION_LIFETIME,
)
from alignpref.interfaces.parsing import MAX_ID, parse_whole_number
from alignpref.interfaces.render import feature_rows, option_color, parameter_ranges, text_query, trajectory_png
from alignpref.interfaces.session import Estimate, Labeling, Progress, check_name
from alignpref.interfaces.store import AnnotatorRecord, QueryRecord, SessionRecord, StaleQueryError, Store, items_json

OPERATOR_COOKIE = "alignpref_operator"
OPERATOR_TOKEN_SETTING = "operator_token_sha256"
_IMAGE_CACHE_SIZE = 64
_ANIMATION_WORKERS = 2


def new_token() -> str:
    """An unguessable link token (256 bits)."""
    return secrets.token_urlsafe(32)


def token_hash(token: str) -> str:
    """The SHA-256 hex digest stored in place of a token."""
    return hashlib.sha256(token.encode("utf-8", "surrogatepass")).hexdigest()


def set_operator_token(store: Store, token: str) -> None:
    """Make ``token`` the operator token (its hash is stored); a token other than the stored one ends every login."""
    digest = token_hash(token)
    if store.get_setting(OPERATOR_TOKEN_SETTING) != digest:
        store.set_setting(OPERATOR_TOKEN_SETTING, digest)
        store.revoke_all_operator_sessions()


def create_operator_token(store: Store) -> str | None:
    """A new operator token if the store has none (its hash is stored), else ``None``.

    Two servers starting at once on a new database cannot both make one: only the first is stored.
    """
    token = new_token()
    return token if store.add_setting(OPERATOR_TOKEN_SETTING, token_hash(token)) else None


def is_operator_token(store: Store, token: str) -> bool:
    """Whether ``token`` is the operator token (compared by hash, in constant time)."""
    stored = store.get_setting(OPERATOR_TOKEN_SETTING)
    return bool(stored and token and hmac.compare_digest(token_hash(token), stored))


def start_operator_session(store: Store, lifetime: timedelta) -> str:
    """A new random operator session id, stored by its hash; it is valid for ``lifetime``."""
    session_id = new_token()
    store.add_operator_session(token_hash(session_id), lifetime)
    return session_id


def is_operator_session(store: Store, session_id: str) -> bool:
    """Whether ``session_id`` (from the cookie) names an operator login that has not expired or been revoked."""
    if not session_id:
        return False
    digest = token_hash(session_id)
    found = store.operator_session(digest)
    return found is not None and hmac.compare_digest(found[0], digest)


@dataclass(frozen=True)
class AnnotatorLink:
    """A new annotator and the link to give them (its token is not stored, so it is shown once)."""

    annotator: AnnotatorRecord
    url: str


@dataclass(frozen=True)
class ChartRow:
    """One parameter of the estimate chart, in SVG coordinates of a 0..1 scale."""

    name: str
    mean: float
    std: float
    low: float
    high: float
    x_mean: float
    x_low: float
    x_high: float
    x_zero: float | None


def chart_rows(estimate: Estimate, ranges: list[tuple[float, float]]) -> list[ChartRow]:
    """Place each parameter's mean and mean +- sd on its own range, as fractions of the chart width."""
    rows = []
    for name, mean, std, (low, high) in zip(estimate.names, estimate.mean, estimate.std, ranges, strict=True):

        def place(value: float, low: float = low, high: float = high) -> float:
            return min(max((value - low) / (high - low), 0.0), 1.0)

        rows.append(
            ChartRow(
                name,
                float(mean),
                float(std),
                low,
                high,
                place(mean),
                place(mean - std),
                place(mean + std),
                place(0.0) if low < 0.0 < high else None,
            )
        )
    return rows


class IdConverter(BaseConverter):
    """A row id in a URL (``<id:name>``): ASCII digits up to :data:`~alignpref.interfaces.parsing.MAX_ID`, else 404."""

    regex = "[0-9]{1,19}"

    def to_python(self, value: str) -> int:
        try:
            return parse_whole_number(value, "id")
        except InvalidInputError:
            raise ValidationError() from None

    def to_url(self, value: int) -> str:
        return str(int(value))


class _ImageCache:
    """PNG bytes of recently shown trajectory queries."""

    def __init__(self, render: Callable[[SessionRecord, tuple[int, ...]], bytes]) -> None:
        self._render = render
        self._images: dict[tuple[int, tuple[int, ...]], bytes] = {}
        self._lock = threading.Lock()

    def get(self, session: SessionRecord, items: tuple[int, ...]) -> bytes:
        key = (session.id, items)
        with self._lock:
            image = self._images.get(key)
        if image is None:
            image = self._render(session, items)
            with self._lock:
                if len(self._images) >= _IMAGE_CACHE_SIZE:
                    self._images.pop(next(iter(self._images)))
                self._images[key] = image
        return image


class _AnimationQueue:
    """Renders robot animations in the background, the newest request first, ``workers`` at a time.

    A request never waits for a render (which takes seconds), so answers keep flowing while
    animations are drawn: :meth:`get` gives the cached file, or ``None`` after queueing the
    render. A failure (no OpenGL backend, a failed render) is kept and logged once.
    """

    def __init__(self, app: Flask, workers: int = _ANIMATION_WORKERS) -> None:
        self._app = app
        self._workers = workers
        self._jobs: queue.LifoQueue[tuple[tuple[int, int], TrajectoryDisplay, int]] = queue.LifoQueue()
        self._results: dict[tuple[int, int], Path | AlignprefError | None] = {}
        self._lock = threading.Lock()
        self._threads: list[threading.Thread] = []
        self._logged: set[str] = set()

    def get(self, session_id: int, display: TrajectoryDisplay, item: int) -> Path | None:
        """The animation file of ``item``, or ``None`` while it is being drawn; raises the failure if it failed."""
        key = (session_id, item)
        with self._lock:
            result = self._results.get(key, False)
        if isinstance(result, AlignprefError):
            raise result
        if isinstance(result, Path) or result is None:
            return result
        cached = item_animation_file(display, item, "webp", cached_only=True)
        with self._lock:
            if cached is not None:
                self._results[key] = cached
            elif key not in self._results:
                self._results[key] = None
                self._jobs.put((key, display, item))
                if len(self._threads) < self._workers:
                    thread = threading.Thread(target=self._work, name="alignpref-animations", daemon=True)
                    self._threads.append(thread)
                    thread.start()
        return cached

    def _work(self) -> None:
        while True:
            key, display, item = self._jobs.get()
            result: Path | AlignprefError | None
            try:
                result = item_animation_file(display, item, "webp")
            except AlignprefError as error:  # no OpenGL backend here, or the renderer failed
                result = error
                with self._lock:
                    first = str(error) not in self._logged
                    self._logged.add(str(error))
                if first:
                    self._app.logger.error("robot animations are unavailable, pages show the static views: %s", error)
            with self._lock:
                self._results[key] = result


def create_app(
    labeling: Labeling, domains: tuple[str, ...], operator_session_lifetime: timedelta = OPERATOR_SESSION_LIFETIME
) -> Flask:
    """The Flask app over ``labeling``; the operator token's hash must be in the store's settings.

    Args:
        labeling: the sessions.
        domains: the domains the operator may create sessions with.
        operator_session_lifetime: how long an operator login lasts.
    """
    app = Flask(__name__)
    app.config["MAX_CONTENT_LENGTH"] = MAX_REQUEST_BYTES
    app.url_map.converters["id"] = IdConverter
    store = labeling.store

    def render_image(session: SessionRecord, items: tuple[int, ...]) -> bytes:
        display = labeling.problem(session).display
        assert isinstance(display, TrajectoryDisplay)
        return trajectory_png(display, items)

    images = _ImageCache(render_image)
    animations = _AnimationQueue(app)

    app.before_request(refuse_large_bodies)

    @app.after_request
    def _headers(response: Response) -> Response:
        response.headers["Referrer-Policy"] = "no-referrer"
        response.headers["X-Frame-Options"] = "DENY"
        response.headers["X-Content-Type-Options"] = "nosniff"
        response.headers["Content-Security-Policy"] = (
            "default-src 'self'; style-src 'self' 'unsafe-inline'; frame-ancestors 'none'; form-action 'self'"
        )
        response.headers.setdefault("Cache-Control", "no-store")
        return response

    @app.errorhandler(403)
    def _forbidden(_error: Exception) -> tuple[str, int]:
        return render_template("forbidden.html"), 403

    @app.errorhandler(AlignprefError)
    def _cannot_continue(error: AlignprefError) -> tuple[str, int]:
        app.logger.error("session cannot continue: %s", error)
        message = "This session cannot continue right now; every answer given is saved. Please tell the operator."
        return render_template("message.html", title="Session unavailable", message=message), 500

    @app.errorhandler(413)
    def _too_large(_error: Exception) -> tuple[str, int]:
        message = f"The request is too large: at most {MAX_REQUEST_BYTES // 1024} KiB."
        return render_template("message.html", title="Too large", message=message), 413

    @app.errorhandler(404)
    def _not_found(_error: Exception) -> tuple[str, int]:
        return render_template("message.html", title="Not found", message="There is nothing here."), 404

    # --------------------------------------------------------------- annotator
    def annotator_for(token: str) -> AnnotatorRecord:
        digest = token_hash(token)
        found = store.annotator_by_token_hash(digest)
        if found is None or not hmac.compare_digest(found[1], digest):
            abort(403)
        return found[0]

    def annotator_page(
        token: str, annotator: AnnotatorRecord, notice: str | None = None, status: int = 200
    ) -> tuple[str, int]:
        progress = labeling.progress(annotator.session_id)
        return render_template("annotator.html", **query_context(token, annotator, progress), notice=notice), status

    def query_context(token: str, annotator: AnnotatorRecord, progress: Progress) -> dict[str, Any]:
        problem = labeling.problem(progress.session)
        display = problem.display
        context: dict[str, Any] = {
            "token": token,
            "annotator": annotator,
            "progress": progress,
            "can_undo": progress.last_answer is not None and progress.last_answer.annotator_id == annotator.id,
            "kind": None,
        }
        if progress.query is None:
            return context
        items = progress.query.items
        context["options"] = [{"number": n + 1, "item": item, "color": option_color(n)} for n, item in enumerate(items)]
        if isinstance(display, TextDisplay):
            context.update(kind="text", text=text_query(display, items))
        elif isinstance(display, FeatureDisplay):
            context.update(kind="features", rows=feature_rows(display, items))
        else:
            context.update(
                kind="trajectory", animated=isinstance(display, TrajectoryDisplay) and display.motion is not None
            )
        return context

    @app.get("/label/<token>")
    def annotator_home(token: str) -> tuple[str, int]:
        return annotator_page(token, annotator_for(token))

    @app.post("/label/<token>/answer")
    def annotator_answer(token: str) -> BaseResponse | tuple[str, int]:
        annotator = annotator_for(token)
        query_id = _form_number("query_id")
        choice = _form_number("choice")
        if query_id is None or choice is None:
            return annotator_page(token, annotator, "The answer was not understood; choose again.", 400)
        query = store.query(query_id)
        if query is None or query.session_id != annotator.session_id:
            abort(403)
        try:
            labeling.answer(annotator.session_id, annotator.id, query_id, choice)
        except StaleQueryError:
            return annotator_page(token, annotator, "That query was already answered; here is the current one.", 409)
        except InvalidInputError:
            return annotator_page(
                token, annotator, f"Item {choice} is not one of the options shown; choose again.", 400
            )
        return redirect(url_for("annotator_home", token=token), code=303)

    @app.post("/label/<token>/undo")
    def annotator_undo(token: str) -> BaseResponse | tuple[str, int]:
        annotator = annotator_for(token)
        answer_id = _form_number("answer_id")
        if answer_id is None:
            return annotator_page(token, annotator, "The undo was not understood; nothing was undone.", 400)
        try:
            labeling.undo(annotator.session_id, annotator.id, answer_id)
        except StateError as error:
            return annotator_page(token, annotator, f"Nothing undone: {error}.", 409)
        return redirect(url_for("annotator_home", token=token), code=303)

    def trajectory_query(token: str, query_id: int) -> tuple[SessionRecord, QueryRecord, TrajectoryDisplay]:
        """The annotator's session, its query ``query_id`` and its trajectory display; 403 or 404 otherwise."""
        annotator = annotator_for(token)
        query = store.query(query_id)
        if query is None or query.session_id != annotator.session_id:
            abort(403)
        session = store.session(annotator.session_id)
        assert session is not None
        display = labeling.problem(session).display
        if not isinstance(display, TrajectoryDisplay):
            abort(404)
        return session, query, display

    @app.get("/label/<token>/queries/<id:query_id>.png")
    def annotator_image(token: str, query_id: int) -> Response:
        session, query, _ = trajectory_query(token, query_id)
        response = make_response(images.get(session, query.items))
        response.headers["Content-Type"] = "image/png"
        response.headers["Cache-Control"] = "private, max-age=3600"
        return response

    @app.get("/label/<token>/queries/<id:query_id>/option-<int:number>.webp")
    def annotator_animation(token: str, query_id: int, number: int) -> Response | tuple[str, int, dict[str, str]]:
        session, query, display = trajectory_query(token, query_id)
        if display.motion is None or not 1 <= number <= len(query.items):
            abort(404)
        try:
            path = animations.get(session.id, display, query.items[number - 1])
        except AlignprefError:
            return "The robot's motion cannot be drawn here.", 503, {}
        if path is None:
            return "The robot's motion is being drawn.", 202, {"Retry-After": "1"}
        response = send_file(path, mimetype="image/webp", conditional=True)
        response.headers["Cache-Control"] = "private, max-age=3600"
        return response

    # ---------------------------------------------------------------- operator
    def require_operator() -> None:
        if not is_operator_session(store, request.cookies.get(OPERATOR_COOKIE, "")):
            abort(403)

    def session_or_404(session_id: int) -> SessionRecord:
        session = store.session(session_id)
        if session is None:
            abort(404)
        return session

    def new_links(session: SessionRecord, names: list[str]) -> list[AnnotatorLink]:
        links = []
        for name in names:
            token = new_token()
            annotator = store.add_annotator(session.id, name, token_hash(token))
            links.append(AnnotatorLink(annotator, url_for("annotator_home", token=token, _external=True)))
        return links

    def sessions_page(
        error: str | None = None, status: int = 200, form: dict[str, str] | None = None
    ) -> tuple[str, int]:
        return (
            render_template(
                "operator_sessions.html",
                summaries=store.summaries(),
                domains=domains,
                policies=POLICY_NAMES,
                error=error,
                form=form or {},
            ),
            status,
        )

    @app.route("/operator/login", methods=["GET", "POST"])
    def operator_login() -> BaseResponse | tuple[str, int]:
        token = request.values.get("token", "")
        if not token:
            return render_template("operator_login.html"), 200
        if not is_operator_token(store, token):
            abort(403)
        response = redirect(url_for("operator_home"), code=303)
        response.set_cookie(
            OPERATOR_COOKIE,
            start_operator_session(store, operator_session_lifetime),
            max_age=int(operator_session_lifetime.total_seconds()),
            httponly=True,
            samesite="Strict",
            secure=request.is_secure,
            path="/operator",
        )
        return response

    @app.post("/operator/logout")
    def operator_logout() -> BaseResponse:
        session_id = request.cookies.get(OPERATOR_COOKIE, "")
        if session_id:
            store.revoke_operator_session(token_hash(session_id))
        response = redirect(url_for("operator_login"), code=303)
        response.delete_cookie(
            OPERATOR_COOKIE, path="/operator", httponly=True, samesite="Strict", secure=request.is_secure
        )
        return response

    @app.get("/operator")
    def operator_home() -> tuple[str, int]:
        require_operator()
        return sessions_page()

    @app.post("/operator/sessions")
    def operator_create() -> tuple[str, int]:
        require_operator()
        form = {
            key: request.form.get(key, "")
            for key in ("name", "domain", "policy", "budget", "seed", "samples", "annotators")
        }
        try:
            names = annotator_names(form["annotators"])
            session = labeling.create_session(
                form["name"],
                form["domain"],
                form["policy"],
                parse_whole_number(form["budget"], "budget", minimum=1, maximum=MAX_BUDGET),
                seed=parse_whole_number(form["seed"] or "0", "seed", maximum=MAX_SEED),
                n_samples=parse_whole_number(form["samples"] or "500", "samples", minimum=2, maximum=MAX_SAMPLES),
            )
        except AlignprefError as error:
            return sessions_page(str(error), 400, form)
        return render_template("operator_links.html", session=session, links=new_links(session, names)), 201

    @app.get("/operator/sessions/<id:session_id>")
    def operator_session(session_id: int) -> tuple[str, int]:
        require_operator()
        session = session_or_404(session_id)
        try:
            estimate = labeling.estimate(session_id)
            rows = chart_rows(estimate, parameter_ranges(labeling.problem(session), estimate.mean, estimate.std))
            estimate_error = None
        except AlignprefError as error:
            estimate, rows, estimate_error = None, [], str(error)
        return (
            render_template(
                "operator_session.html",
                session=session,
                state=store.state(session_id),
                annotators=store.annotators_of(session_id),
                log=store.answer_log(session_id),
                estimate=estimate,
                chart=rows,
                estimate_error=estimate_error,
            ),
            200,
        )

    @app.post("/operator/sessions/<id:session_id>/annotators")
    def operator_add_annotator(session_id: int) -> tuple[str, int]:
        require_operator()
        session = session_or_404(session_id)
        try:
            links = new_links(session, [check_name(request.form.get("name", ""), "annotator")])
        except AlignprefError as error:
            return render_template("message.html", title="Annotator not added", message=str(error)), 400
        return render_template("operator_links.html", session=session, links=links), 201

    @app.get("/operator/sessions/<id:session_id>/answers.csv")
    def operator_export_csv(session_id: int) -> Response:
        require_operator()
        session = session_or_404(session_id)
        buffer = io.StringIO()
        writer = csv.writer(buffer)
        fields = [
            "answer_id",
            "session",
            "query_id",
            "position",
            "step",
            "items",
            "choice",
            "annotator",
            "shown_at",
            "answered_at",
            "undone",
            "undone_at",
        ]
        writer.writerow(fields)
        for row in store.answer_log(session_id):
            record = row.as_json()
            record["items"] = items_json(row.items)
            writer.writerow([spreadsheet_safe(record[field]) for field in fields])
        return _download(buffer.getvalue(), f"{_file_stem(session)}-answers.csv", "text/csv")

    @app.get("/operator/sessions/<id:session_id>/answers.jsonl")
    def operator_export_jsonl(session_id: int) -> Response:
        require_operator()
        session = session_or_404(session_id)
        lines = "".join(json.dumps(row.as_json()) + "\n" for row in store.answer_log(session_id))
        return _download(lines, f"{_file_stem(session)}-answers.jsonl", "application/jsonl")

    @app.get("/")
    def index() -> tuple[str, int]:
        return render_template("message.html", title="alignpref labeling", message="Open the link you were given."), 200

    return app


def refuse_large_bodies() -> None:
    """Answer 413 to a body declared larger than :data:`MAX_REQUEST_BYTES`, before any token or database is read.

    Werkzeug's own check (``MAX_CONTENT_LENGTH``) runs only when the form is parsed, after the
    token was looked up; it still catches a chunked body, which declares no length.
    """
    if request.content_length is not None and request.content_length > MAX_REQUEST_BYTES:
        abort(413)


def _form_number(key: str, maximum: int = MAX_ID) -> int | None:
    """The form field ``key`` as a whole number, or ``None`` when it is missing or anything else."""
    try:
        return parse_whole_number(request.form.get(key, ""), key, maximum=maximum)
    except InvalidInputError:
        return None


def annotator_names(text: str) -> list[str]:
    """The names of a create form's annotators field: one per line or comma, 1 to :data:`MAX_NEW_ANNOTATORS`."""
    given = [name for name in text.replace(",", "\n").splitlines() if name.strip()]
    if not given:
        raise InvalidInputError("annotators", "give at least one annotator name")
    if len(given) > MAX_NEW_ANNOTATORS:
        raise InvalidInputError("annotators", f"at most {MAX_NEW_ANNOTATORS} names at once, got {len(given)}")
    names = [check_name(name, "annotators") for name in given]
    if len(set(names)) != len(names):
        raise InvalidInputError("annotators", "annotator names must differ")
    return names


_FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")


def spreadsheet_safe(value: object) -> object:
    """A CSV cell that no spreadsheet reads as a formula: text starting with ``= + - @``, tab or CR gets a ``'``.

    OWASP's advice against CSV injection; numbers are written as they are, ``None`` as an empty cell.
    """
    if value is None:
        return ""
    if isinstance(value, str) and value.startswith(_FORMULA_STARTS):
        return "'" + value
    return value


def _file_stem(session: SessionRecord) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "-" for c in session.name) or f"session-{session.id}"


def _download(body: str, filename: str, mimetype: str) -> Response:
    response = make_response(body)
    response.headers["Content-Type"] = f"{mimetype}; charset=utf-8"
    response.headers["Content-Disposition"] = f'attachment; filename="{filename}"'
    return response
