"""Tokens (CLI, hash only), users, /login with a session cookie, CSRF, logout, revocation."""

from __future__ import annotations

import re
from pathlib import Path

import httpx
import pytest
from sqlalchemy import select

from app.auth.service import create_user, hash_password, verify_password
from app.core.db import make_engine, make_sessionmaker, session_scope
from app.core.errors import Invalid
from app.core.models import ApiToken, AuditEntry, User
from tests.pg import database_url_for
from tests.servers import Service, cli, running_service


def test_token_create_prints_token_once_and_stores_only_hash(tmp_path: Path) -> None:
    data = tmp_path / "data"
    out = cli(data, "token", "create", "--role", "rig", "--name", "rig-07")
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    token = lines[-1]
    assert re.fullmatch(r"bst_[A-Za-z0-9_-]{40,}", token)
    assert sum(token in line for line in lines) == 1  # printed once, alone on its line
    factory = make_sessionmaker(make_engine(database_url_for(data)))
    with session_scope(factory, read_only=True) as s:
        (row,) = s.scalars(select(ApiToken)).all()
        stored = [str(getattr(row, c.key)) for c in ApiToken.__table__.columns]
        stored += [str(tuple(entry)) for entry in s.execute(select(AuditEntry.__table__))]
    assert (row.name, row.role) == ("rig-07", "rig") and len(row.token_hash) == 64
    assert not any(token in value for value in stored)  # not in the row (only its hash), nor audit
    bad = cli(data, "token", "create", "--role", "boss", "--name", "x")
    assert bad.returncode != 0 and "invalid choice" in bad.stderr

    with running_service(data) as svc:
        r = svc.client.get("/api/v1/lots", headers={"Authorization": f"Bearer {token}"})
        assert r.status_code == 200
        r = svc.client.get("/api/v1/lots", headers={"Authorization": f"Bearer {token}x"})
        assert r.status_code == 401 and "unknown or revoked" in r.json()["detail"]


def test_user_create_from_stdin_and_password_hash(tmp_path: Path) -> None:
    data = tmp_path / "data"
    out = cli(
        data,
        "user",
        "create",
        "--name",
        "bob",
        "--role",
        "qa",
        "--password-stdin",
        stdin="s3cret-pass\n",
    )
    assert out.returncode == 0, out.stderr
    factory = make_sessionmaker(make_engine(database_url_for(data)))
    with session_scope(factory, read_only=True) as s:
        stored = s.scalar(select(User.password_hash).where(User.name == "bob"))
    assert stored.startswith("scrypt$") and "s3cret-pass" not in stored
    assert verify_password("s3cret-pass", stored) and not verify_password("wrong", stored)
    assert hash_password("same") != hash_password("same")  # salted
    dup = cli(
        data,
        "user",
        "create",
        "--name",
        "bob",
        "--role",
        "qa",
        "--password-stdin",
        stdin="another-pass\n",
    )
    assert dup.returncode == 2 and "already exists" in dup.stderr
    # The same checks behind the CLI, without another interpreter start-up.
    with pytest.raises(Invalid, match="at least 8"), session_scope(factory) as s:
        create_user(s, name="eve", role="qa", password="short", actor="test")
    with pytest.raises(Invalid, match="role"), session_scope(factory) as s:
        create_user(s, name="eve", role="boss", password="long enough", actor="test")


def login_token(html: str) -> str:
    """The csrf_token of a login page's form."""
    found = re.search(r'name="csrf_token" value="([^"]+)"', html)
    assert found, "the login form has no csrf_token"
    return found.group(1)


def test_login_form_needs_its_csrf_token(tmp_path: Path) -> None:
    """Login CSRF: a browser's login form posted without the token of its own GET /login,
    or from another site, is refused with a 403 that says why; with it, it works."""
    with running_service(tmp_path / "data") as svc:
        c = svc.client
        creds = {"username": "alice", "password": "correct horse", "next": "/lots"}
        host = httpx.URL(str(c.base_url)).netloc.decode()
        browser_like = [
            {"Origin": "https://evil.example"},  # another site's page
            {"Origin": "null"},  # an opaque origin (sandboxed frame, no-referrer)
            {"Sec-Fetch-Site": "cross-site"},
            {"Origin": f"http://{host}"},  # our own origin, but no token: not our form
            {"Sec-Fetch-Site": "same-origin"},
        ]
        for headers in browser_like:
            r = c.post("/login", data=creds, headers=headers, follow_redirects=False)
            assert r.status_code == 403, headers
            assert "csrf_token" in r.text and "was missing" in r.text
            assert "bearing_screen_session" not in c.cookies
            c.cookies.clear()
        page = c.get("/login")
        cookie = page.headers["set-cookie"].lower()
        assert "bearing_screen_login_csrf=" in cookie and "httponly" in cookie
        assert "samesite=strict" in cookie and "path=/login" in cookie
        token = login_token(page.text)
        # From a browser, the cookie alone is not enough (a cross-site form cannot know the
        # token) ...
        r = c.post(
            "/login", data=creds, headers={"Origin": f"http://{host}"}, follow_redirects=False
        )
        assert r.status_code == 403 and "bearing_screen_session" not in c.cookies
        # ... nor a token without its cookie, nor a token that is not the cookie's.
        r = c.post("/login", data=creds | {"csrf_token": "guessed"}, follow_redirects=False)
        assert r.status_code == 403
        jar = dict(c.cookies)
        c.cookies.clear()
        r = c.post("/login", data=creds | {"csrf_token": token}, follow_redirects=False)
        assert r.status_code == 403 and "bearing_screen_session" not in c.cookies
        c.cookies.clear()
        c.cookies.set("bearing_screen_login_csrf", "forged.cookie.value")
        assert (
            c.post("/login", data=creds | {"csrf_token": token}, follow_redirects=False).status_code
            == 403
        )
        c.cookies.clear()
        for name, value in jar.items():
            c.cookies.set(name, value)
        ok = c.post("/login", data=creds | {"csrf_token": token}, follow_redirects=False)
        assert ok.status_code == 303 and ok.headers["location"] == "/lots"
        assert "bearing_screen_session" in c.cookies
        session_cookie = next(
            v for v in ok.headers.get_list("set-cookie") if v.startswith("bearing_screen_session=")
        )
        assert "samesite=lax" in session_cookie.lower() and "httponly" in session_cookie.lower()
        # The token is used up with the login: the cookie is deleted.
        deleted = next(
            v
            for v in ok.headers.get_list("set-cookie")
            if v.startswith("bearing_screen_login_csrf=")
        )
        assert "max-age=0" in deleted.lower() and "path=/login" in deleted.lower()
        # A client that is not a browser (no Origin, no Sec-Fetch-Site, no form token) may
        # post just the contract's username and password, also again after a wrong password
        # left the login form's cookie in its jar.
        c.cookies.clear()
        wrong = c.post("/login", data={"username": "alice", "password": "nope"})
        assert wrong.status_code == 401 and "bearing_screen_login_csrf" in c.cookies
        r = c.post("/login", data={"username": "alice", "password": "correct horse"})
        assert r.status_code == 200 and "bearing_screen_session" in c.cookies  # followed to /lots
        # A bearer-token REST request needs no CSRF token at all.
        c.cookies.clear()
        assert (
            c.post("/api/v1/lots", json={"code": "BEARER-1"}, headers=svc.headers["qa"]).status_code
            == 201
        )


def test_login_cookie_csrf_logout(tmp_path: Path) -> None:
    with running_service(tmp_path / "data") as svc:
        c = svc.client
        page = c.get("/login")
        assert page.status_code == 200
        assert 'name="username"' in page.text and 'name="password"' in page.text
        token = login_token(page.text)
        bad = c.post(
            "/login",
            data={"username": "alice", "password": "nope", "csrf_token": token},
            follow_redirects=False,
        )
        assert bad.status_code == 401 and "Wrong user name or password" in bad.text
        assert "bearing_screen_session" not in c.cookies
        assert login_token(bad.text) == token  # the same form token again
        ok = c.post(
            "/login",
            data={
                "username": "alice",
                "password": "correct horse",
                "next": "/lots",
                "csrf_token": token,
            },
            follow_redirects=False,
        )
        assert ok.status_code == 303 and ok.headers["location"] == "/lots"
        assert "httponly" in ok.headers["set-cookie"].lower()
        me = c.get("/api/v1/auth/me").json()
        assert me["name"] == "alice" and me["role"] == "qa" and me["csrf_token"]
        # A cookie-authenticated write without the CSRF token is refused ...
        r = c.post("/api/v1/lots", json={"code": "CSRF-1"})
        assert r.status_code == 403 and "X-CSRF-Token" in r.json()["detail"]
        r = c.post("/api/v1/lots", json={"code": "CSRF-1"}, headers={"X-CSRF-Token": "wrong"})
        assert r.status_code == 403
        # ... and accepted with it.
        r = c.post(
            "/api/v1/lots", json={"code": "CSRF-1"}, headers={"X-CSRF-Token": me["csrf_token"]}
        )
        assert r.status_code == 201 and r.json()["created_by"] == "user:alice"
        # An open redirect is not followed: next must be a local path.
        token = login_token(c.get("/login").text)
        ok2 = c.post(
            "/login",
            data={
                "username": "alice",
                "password": "correct horse",
                "next": "//evil.example",
                "csrf_token": token,
            },
            follow_redirects=False,
        )
        assert ok2.headers["location"] == "/lots"
        me = c.get("/api/v1/auth/me").json()
        # Logout is a form post carrying csrf_token (without it: 403 saying so, still logged in);
        # afterwards the cookie is worthless.
        cookie = c.cookies.get("bearing_screen_session")
        refused = c.post("/logout", data={}, follow_redirects=False)
        assert refused.status_code == 403 and "csrf_token form field" in refused.json()["detail"]
        assert c.get("/api/v1/auth/me").status_code == 200
        # Every page's posting form carries the token (the logout form of the page frame).
        page = c.get("/lots").text
        assert f'name="csrf_token" value="{me["csrf_token"]}"' in page
        out = c.post("/logout", data={"csrf_token": me["csrf_token"]}, follow_redirects=False)
        assert out.status_code == 303
        c.cookies.set("bearing_screen_session", cookie)
        assert c.get("/api/v1/lots").status_code == 401
        c.cookies.clear()
        # A forged cookie is refused.
        c.cookies.set("bearing_screen_session", "forged.value.sig")
        assert c.get("/api/v1/lots").status_code == 401
        c.cookies.clear()


def test_token_routes_and_revocation(service: Service) -> None:
    c, h = service.client, service.headers
    r = c.post("/api/v1/tokens", json={"name": "rig-99", "role": "rig"}, headers=h["admin"])
    assert r.status_code == 201
    token, token_id = r.json()["token"], r.json()["id"]
    rig = {"Authorization": f"Bearer {token}"}
    assert c.get("/api/v1/lots", headers=rig).status_code == 200
    listed = c.get("/api/v1/tokens", headers=h["admin"]).json()
    assert all("token" not in t and "token_hash" not in t for t in listed)
    assert c.delete(f"/api/v1/tokens/{token_id}", headers=h["admin"]).status_code == 204
    assert c.get("/api/v1/lots", headers=rig).status_code == 401
    r = c.delete(f"/api/v1/tokens/{2**63}", headers=h["admin"])  # past SQLite's INTEGER: not a 500
    assert r.status_code == 422 and "token_id" in r.json()["detail"], r.text


@pytest.mark.parametrize("header", ["Basic abc", "Bearer", "Bearer    "])
def test_malformed_authorization(service: Service, header: str) -> None:
    r = service.client.get("/api/v1/lots", headers={"Authorization": header})
    assert r.status_code == 401 and "Bearer" in r.json()["detail"]


def test_every_posting_html_form_carries_the_csrf_token() -> None:
    """A form that posts with the session cookie (or logs in) must carry csrf_token; forms the
    pages' script sends (data-api-form) send the X-CSRF-Token header instead."""

    root = Path(__file__).resolve().parents[3] / "app"
    forms = []
    for template in sorted(root.glob("**/templates/*.html")):
        text = template.read_text()
        for m in re.finditer(r"<form\b([^>]*)>(.*?)</form>", text, flags=re.S | re.I):
            attrs, body = m.group(1), m.group(2)
            if re.search(r'method\s*=\s*"post"', attrs, flags=re.I):
                forms.append(template.name)
                assert 'name="csrf_token"' in body, f"{template}: a posting form without csrf_token"
    assert {"login.html", "base.html"} <= set(forms)
