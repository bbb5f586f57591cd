"""The one retry of the recording write path (``app.recordings.write.retrying``), shared by
an upload and a lot zip's batches: again after an ``IntegrityError``, a bounded number of
times, and never after another error."""

from __future__ import annotations

import pytest
from sqlalchemy.exc import IntegrityError

from app.recordings.write import WRITE_ATTEMPTS, retrying


def _taken() -> IntegrityError:
    return IntegrityError("INSERT", {}, Exception("a concurrent transaction took the key"))


def test_a_transaction_is_tried_again_after_an_integrity_error() -> None:
    tries: list[int] = []

    def transaction() -> str:
        tries.append(1)
        if len(tries) < 3:
            raise _taken()
        return "stored"

    assert retrying(transaction) == "stored" and len(tries) == 3


def test_the_tries_are_bounded_and_the_last_error_is_raised() -> None:
    tries: list[int] = []

    def transaction() -> None:
        tries.append(1)
        raise _taken()

    with pytest.raises(IntegrityError):
        retrying(transaction)
    assert len(tries) == WRITE_ATTEMPTS


def test_another_error_is_not_tried_again() -> None:
    tries: list[int] = []

    def transaction() -> None:
        tries.append(1)
        raise ValueError("not a unique key")

    with pytest.raises(ValueError):
        retrying(transaction)
    assert len(tries) == 1
