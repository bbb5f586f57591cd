"""The audit trail: one row per write, added in the same transaction as the write itself."""

from __future__ import annotations

from typing import Any

from sqlalchemy.orm import Session

from app.core.models import AuditEntry


def record(session: Session, actor: str, action: str, target: str, **detail: Any) -> None:
    """Add an audit row (committed, or rolled back, with the change it describes)."""
    session.add(AuditEntry(actor=actor, action=action, target=target, detail_json=detail))
