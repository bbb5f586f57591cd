"""Tokens, users, passwords and browser sessions: plain functions the CLI and routers share.

Tokens are 256-bit random strings; only their sha256 is stored (a fast hash is
enough for a secret of that entropy). Passwords are low-entropy, so they get a
salted, memory-hard hash: ``hashlib.scrypt``.
"""

from __future__ import annotations

import base64
import datetime as dt
import functools
import hashlib
import hmac
import secrets
from dataclasses import dataclass
from typing import Literal

from sqlalchemy import Connection, bindparam, select
from sqlalchemy.orm import Session

from app.auth.roles import ADMIN, USER_ROLES
from app.core import audit
from app.core.errors import Conflict, Invalid, NotFound
from app.core.models import ApiToken, User, WebSession, utcnow

TOKEN_PREFIX = "bst_"
_SCRYPT = {"n": 2**14, "r": 8, "p": 1}


@dataclass(frozen=True)
class Principal:
    """Who is making a request: a token, a logged-in user, or the local CLI."""

    kind: Literal["token", "user", "cli"]
    id: int
    name: str
    role: str
    via: Literal["bearer", "cookie", "cli"]
    csrf_token: str | None = None

    @property
    def actor(self) -> str:
        """How the audit trail names this principal, e.g. ``token:rig-07``."""
        return f"{self.kind}:{self.name}"


CLI = Principal(kind="cli", id=0, name="local", role=ADMIN, via="cli")
"""The operator at the server's own shell (``bearing-screen token create`` ...)."""


def _check_user_role(user_role: str) -> str:
    if user_role not in USER_ROLES:
        raise Invalid(f"role: '{user_role}' is not a role; use one of {', '.join(USER_ROLES)}")
    return user_role


def _check_name(name: str, what: str) -> str:
    name = name.strip()
    if not name or len(name) > 100:
        raise Invalid(f"name: a {what} needs a name of 1-100 characters")
    return name


def hash_token(token: str) -> str:
    """The stored form of a token: its sha256, hex."""
    return hashlib.sha256(token.encode()).hexdigest()


def create_token(session: Session, *, role: str, name: str, actor: str) -> tuple[ApiToken, str]:
    """A new token; returns the row and the plaintext, which is never stored nor shown again."""
    _check_user_role(role)
    name = _check_name(name, "token")
    plaintext = TOKEN_PREFIX + secrets.token_urlsafe(32)
    row = ApiToken(
        name=name,
        role=role,
        token_hash=hash_token(plaintext),
        prefix=plaintext[:10],
        created_by=actor,
    )
    session.add(row)
    session.flush()
    audit.record(session, actor, "token.create", f"token:{row.id}", name=name, role=role)
    return row, plaintext


def revoke_token(session: Session, token_id: int, *, actor: str) -> None:
    """Revoke a token at once (its requests get 401 from now on)."""
    row = session.get(ApiToken, token_id)
    if row is None:
        raise NotFound(f"token {token_id} does not exist; GET /api/v1/tokens lists them")
    if row.revoked_at is None:
        row.revoked_at = utcnow()
    audit.record(session, actor, "token.revoke", f"token:{token_id}", name=row.name)


def list_tokens(session: Session) -> list[ApiToken]:
    """Every token, newest first (hashes are not exposed by the routers)."""
    return list(session.scalars(select(ApiToken).order_by(ApiToken.id.desc())))


_TOKEN_LOOKUP = select(ApiToken.id, ApiToken.name, ApiToken.role, ApiToken.revoked_at).where(
    ApiToken.token_hash == bindparam("token_hash")
)
"""Built once: building a select() costs more CPU than SQLite takes to run it."""


def token_principal(session: Session | Connection, token: str) -> Principal | None:
    """The principal of a bearer token, or None when unknown or revoked.

    Every request with a bearer token asks this, so it is one indexed Core query of
    four columns (a Session or a plain Connection will do), no ORM object.
    """
    row = session.execute(_TOKEN_LOOKUP, {"token_hash": hash_token(token)}).first()
    if row is None or row.revoked_at is not None:
        return None
    return Principal(kind="token", id=row.id, name=row.name, role=row.role, via="bearer")


def hash_password(password: str) -> str:
    """``scrypt$n$r$p$salt$hash`` with a fresh 16-byte salt."""
    salt = secrets.token_bytes(16)
    digest = hashlib.scrypt(password.encode(), salt=salt, dklen=32, **_SCRYPT)
    b64 = base64.b64encode
    return "scrypt${n}${r}${p}$".format(**_SCRYPT) + f"{b64(salt).decode()}${b64(digest).decode()}"


def verify_password(password: str, stored: str) -> bool:
    """Constant-time check of ``password`` against :func:`hash_password`'s output."""
    try:
        scheme, n, r, p, salt, digest = stored.split("$")
    except ValueError:
        return False
    if scheme != "scrypt":
        return False
    expected = base64.b64decode(digest)
    got = hashlib.scrypt(
        password.encode(),
        salt=base64.b64decode(salt),
        n=int(n),
        r=int(r),
        p=int(p),
        dklen=len(expected),
    )
    return hmac.compare_digest(got, expected)


def create_user(session: Session, *, name: str, role: str, password: str, actor: str) -> User:
    """A user who logs in at /login; 409 when the name is taken."""
    _check_user_role(role)
    name = _check_name(name, "user")
    if len(password) < 8:
        raise Invalid("password: use at least 8 characters")
    if session.scalar(select(User).where(User.name == name)) is not None:
        raise Conflict(f"name: a user '{name}' already exists; choose another name")
    user = User(name=name, role=role, password_hash=hash_password(password))
    session.add(user)
    session.flush()
    audit.record(session, actor, "user.create", f"user:{user.id}", name=name, role=role)
    return user


def list_users(session: Session) -> list[User]:
    """Every user, by name."""
    return list(session.scalars(select(User).order_by(User.name)))


@functools.cache
def _dummy_hash() -> str:
    # Made once: an unknown name then costs one scrypt, as a known one does (before, it
    # cost two, 92 ms against 48 ms: the names could be told apart by timing).
    return hash_password(secrets.token_urlsafe(16))


def authenticate(session: Session, name: str, password: str) -> User | None:
    """The user if the name and password match (and the user is enabled), else None.

    The same work whatever the name: one scrypt against the user's hash, or against a
    dummy hash for an unknown name; a disabled user's password is checked too.
    """
    user = session.scalar(select(User).where(User.name == name))
    ok = verify_password(password, user.password_hash if user else _dummy_hash())
    if user is None or user.disabled_at is not None or not ok:
        return None
    return user


def start_web_session(session: Session, user: User, *, hours: float) -> WebSession:
    """A new browser session with its own CSRF token."""
    row = WebSession(
        id=secrets.token_urlsafe(32),
        user_id=user.id,
        csrf_token=secrets.token_urlsafe(32),
        expires_at=utcnow() + dt.timedelta(hours=hours),
    )
    session.add(row)
    audit.record(session, f"user:{user.name}", "login", f"user:{user.id}")
    return row


def end_web_session(session: Session, session_id: str) -> None:
    """Log out: the session row goes, so the cookie is worthless even if kept."""
    row = session.get(WebSession, session_id)
    if row is not None:
        audit.record(session, f"user:{row.user.name}", "logout", f"user:{row.user_id}")
        session.delete(row)


def session_principal(session: Session, session_id: str) -> Principal | None:
    """The principal of a live browser session, or None when unknown or expired."""
    row = session.get(WebSession, session_id)
    if row is None or row.expires_at < utcnow() or row.user.disabled_at is not None:
        return None
    user = row.user
    return Principal(
        kind="user",
        id=user.id,
        name=user.name,
        role=user.role,
        via="cookie",
        csrf_token=row.csrf_token,
    )
