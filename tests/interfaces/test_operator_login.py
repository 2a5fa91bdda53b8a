"""Operator login: a random server-side session id in the cookie (stored hashed, expiring, revoked at logout)."""

from __future__ import annotations

import hashlib
from datetime import UTC, datetime
from http.cookies import SimpleCookie

import pytest
from flask.testing import FlaskClient
from sites import OPERATOR_TOKEN, Site
from sqlalchemy import select, update

from alignpref.interfaces.limits import OPERATOR_SESSION_LIFETIME
from alignpref.interfaces.store import operator_sessions
from alignpref.interfaces.web import OPERATOR_COOKIE, set_operator_token


@pytest.fixture
def site(database: str) -> Site:
    return Site(database)


def log_in(site: Site, base_url: str = "http://localhost") -> tuple[FlaskClient, SimpleCookie]:
    client = site.app.test_client()
    response = client.get(f"/operator/login?token={OPERATOR_TOKEN}", base_url=base_url)
    assert response.status_code == 303
    return client, SimpleCookie(response.headers["Set-Cookie"])


def with_cookie(site: Site, value: str) -> FlaskClient:
    client = site.app.test_client()
    client.set_cookie(OPERATOR_COOKIE, value, path="/operator")
    return client


def stored_sessions(site: Site) -> list[tuple[str, datetime, datetime]]:
    with site.store.engine.connect() as conn:
        rows = conn.execute(select(operator_sessions)).all()
    return [(row.id_hash, row.created_at, row.expires_at) for row in rows]


def test_the_cookie_holds_a_random_session_id_stored_only_as_its_hash(site: Site) -> None:
    client, cookie = log_in(site)
    session_id = cookie[OPERATOR_COOKIE].value
    assert OPERATOR_TOKEN not in session_id
    assert len(session_id) >= 43
    assert client.get("/operator").status_code == 200
    [(id_hash, _, _)] = stored_sessions(site)
    assert id_hash == hashlib.sha256(session_id.encode()).hexdigest()
    assert session_id not in id_hash
    _, second = log_in(site)
    assert second[OPERATOR_COOKIE].value != session_id
    assert len(stored_sessions(site)) == 2
    assert with_cookie(site, OPERATOR_TOKEN).get("/operator").status_code == 403  # the token itself is no session
    assert with_cookie(site, id_hash).get("/operator").status_code == 403  # nor is the stored hash


def test_the_session_expires_and_its_cookie_says_when(site: Site) -> None:
    client, cookie = log_in(site)
    morsel = cookie[OPERATOR_COOKIE]
    assert int(morsel["max-age"]) == OPERATOR_SESSION_LIFETIME.total_seconds()
    assert morsel["httponly"]
    assert morsel["samesite"] == "Strict"
    assert morsel["path"] == "/operator"
    assert not morsel["secure"]  # served over http
    [(_, created_at, expires_at)] = stored_sessions(site)
    assert expires_at - created_at == OPERATOR_SESSION_LIFETIME
    with site.store.engine.begin() as conn:  # the session outlives its lifetime
        conn.execute(update(operator_sessions).values(expires_at=datetime(2000, 1, 1, tzinfo=UTC)))
    assert client.get("/operator").status_code == 403


def test_the_cookie_is_secure_when_served_over_https(site: Site) -> None:
    client, cookie = log_in(site, base_url="https://localhost")
    assert cookie[OPERATOR_COOKIE]["secure"]
    assert client.get("/operator", base_url="https://localhost").status_code == 200


def test_logout_revokes_the_session_on_the_server(site: Site) -> None:
    client, cookie = log_in(site)
    _, other = log_in(site)  # another browser of the operator
    logout = client.post("/operator/logout")
    assert logout.status_code == 303
    assert f"{OPERATOR_COOKIE}=;" in logout.headers["Set-Cookie"]
    assert with_cookie(site, cookie[OPERATOR_COOKIE].value).get("/operator").status_code == 403  # a kept copy
    assert with_cookie(site, other[OPERATOR_COOKIE].value).get("/operator").status_code == 200
    assert len(stored_sessions(site)) == 1
    assert site.app.test_client().post("/operator/logout").status_code == 303  # logged out already: harmless


def test_a_new_operator_token_ends_every_session(site: Site) -> None:
    client, _ = log_in(site)
    set_operator_token(site.store, OPERATOR_TOKEN)  # the same token again (a restart): sessions kept
    assert client.get("/operator").status_code == 200
    set_operator_token(site.store, "a-new-operator-token")
    assert client.get("/operator").status_code == 403
    assert stored_sessions(site) == []
    assert site.app.test_client().get(f"/operator/login?token={OPERATOR_TOKEN}").status_code == 403


def test_expired_sessions_are_deleted_at_the_next_login(site: Site) -> None:
    log_in(site)
    with site.store.engine.begin() as conn:
        conn.execute(update(operator_sessions).values(expires_at=datetime(2000, 1, 1, tzinfo=UTC)))
    log_in(site)
    [(_, _, expires_at)] = stored_sessions(site)
    assert expires_at.year > 2000
