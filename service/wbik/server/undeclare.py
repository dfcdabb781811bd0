"""Undeclaring Zenoh entities on the way out: liveliness tokens, queryables, publishers, listeners."""

from __future__ import annotations

from typing import Any


def undeclare(*entities: Any) -> None:
    """Undeclare each entity that is not None. One whose session is already closed went with it:
    that is not an error here, and the rest are still undeclared."""
    for entity in entities:
        if entity is None:
            continue
        try:
            entity.undeclare()
        except Exception:  # the session is already closed
            pass
