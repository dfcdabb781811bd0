"""Protobuf messages kept and refilled message after message, renewed before their memory grows.

The encoders of the request path (``codec.ReplyEncoder``) and of the walking stream
(``stream_messages.TickMessages``) keep their messages and write every field of them each time,
which costs half as much as building them afresh. But a message of the protobuf runtime this
service pins (upb) allocates from an arena that is freed only with the message: each string
written into it (a request id, an error) and each sub-message added after a clear stays in the
arena until then. A message refilled forever therefore grows without bound — at 1 kHz with an
error string in every tick, 4 MiB a minute.

:class:`Refilled` bounds that: every ``RENEW_EVERY`` fills the encoder builds its messages afresh
(``_fresh``), so an arena holds at most that many fills' strings. A renewal is one fresh build
(8 µs for a Go1 reply, 23 µs for a tick's two messages), a thousandth of that per fill; the count
itself 0.2 µs. tests/test_refilled_memory.py holds the memory flat over 60,000 fills.
"""

from __future__ import annotations


class Refilled:
    """Base of an encoder that keeps messages: ``_fresh`` builds them, ``_fill`` counts one use."""

    RENEW_EVERY = 1024

    def __init__(self) -> None:
        self._fills = 0
        self._fresh()

    def _fresh(self) -> None:
        raise NotImplementedError

    def _fill(self) -> None:
        """Count one fill; after ``RENEW_EVERY`` of them, start again on fresh messages."""
        self._fills += 1
        if self._fills >= self.RENEW_EVERY:
            self._fills = 0
            self._fresh()
