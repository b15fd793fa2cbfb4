"""The exceptions of the client."""

from __future__ import annotations

import json
import re
from typing import Any

__all__ = ["SvedError", "ServerError", "HistoryGap", "ConnectionLost", "ProtocolError"]


class SvedError(Exception):
    """Base class of every exception this package raises on its own."""


class ServerError(SvedError):
    """The server refused a request or a WebSocket frame.

    Raised for every error body ``{"error": {"code", "message"}}``, both HTTP
    (4xx/5xx answers, including a refused WebSocket upgrade) and WebSocket
    error frames.

    Attributes:
        status: The HTTP status (``None`` for an error frame on an open socket).
        code: The server's stable snake_case code (``"invalid_model"``,
            ``"forbidden"``, ``"stale_sample"``, ...).
        message: The server's message: what was wrong, and where.
        index: For an error frame during :meth:`Session.stream`, the index in
            the streamed input of the first sample of the refused frame (the
            server's message counts samples within the frame); else ``None``.
        detail: Extra context added by the client (``None`` if there is none).
    """

    def __init__(
        self,
        status: int | None,
        code: str,
        message: str,
        *,
        index: int | None = None,
        detail: str | None = None,
    ) -> None:
        self.status = status
        self.code = code
        self.message = message
        self.index = index
        self.detail = detail
        super().__init__(status, code, message)

    def __str__(self) -> str:
        where = f"HTTP {self.status}, " if self.status is not None else ""
        text = f"{self.message} ({where}{self.code})"
        if self.detail:
            text += f"; {self.detail}"
        return text

    def __repr__(self) -> str:
        return f"ServerError(status={self.status!r}, code={self.code!r}, message={self.message!r})"

    @classmethod
    def from_body(cls, status: int | None, body: bytes | str) -> ServerError:
        """Builds the error from an HTTP body or a WebSocket frame.

        A body that is not the service's error shape (a proxy's HTML page, for
        instance) still gives a ``ServerError``, with code ``"http_error"`` and
        the start of the body as its message.
        """
        text = body.decode("utf-8", "replace") if isinstance(body, bytes) else body
        try:
            parsed: Any = json.loads(text)
        except ValueError:
            parsed = None
        err = parsed.get("error") if isinstance(parsed, dict) else None
        if isinstance(err, dict) and isinstance(err.get("code"), str):
            return error(status, err["code"], str(err.get("message", "")))
        snippet = text.strip()[:300] or "(empty body)"
        return cls(status, "http_error", snippet)


class HistoryGap(ServerError):
    """``GET .../estimates?since_seq=N`` (HTTP 410, code ``history_gap``):
    the session's bounded history no longer holds seq N + 1.

    Attributes:
        first_held: The first seq the history holds (read from the server's
            message; ``None`` if it names none): ask again with
            ``since_seq=first_held - 1`` to read on from there, knowing that
            ``first_held - N - 1`` estimates are lost.
        epoch: The session's epoch, if the message names it.
    """

    def __init__(self, status: int | None, code: str, message: str, **kw: Any) -> None:
        super().__init__(status, code, message, **kw)
        first = re.search(r"starts at seq (\d+)", message)
        self.first_held: int | None = int(first.group(1)) if first else None
        epoch = re.search(r"\(epoch ([^)\s]+)\)", message)
        self.epoch: str | None = epoch.group(1) if epoch else None


def error(status: int | None, code: str, message: str) -> ServerError:
    """The :class:`ServerError` (or its subclass for the code) of an error body."""
    if code == "history_gap":
        return HistoryGap(status, code, message)
    return ServerError(status, code, message)


class ConnectionLost(SvedError):
    """A WebSocket dropped in the middle of a stream or subscription.

    Attributes:
        last_acknowledged: Index (in the streamed input, from 0) of the last
            sample whose estimate was received; ``None`` if none was, or for a
            subscription.
        sent: Samples sent on the socket before it dropped.
        close_code: The WebSocket close code, if a close frame was received
            (1000: the session was deleted; 1001: server shutdown or keep-alive
            timeout; 1006: the connection dropped without a close frame).
        close_reason: The close frame's reason text (may be empty).
    """

    def __init__(
        self,
        message: str,
        *,
        last_acknowledged: int | None = None,
        sent: int = 0,
        close_code: int | None = None,
        close_reason: str = "",
    ) -> None:
        self.last_acknowledged = last_acknowledged
        self.sent = sent
        self.close_code = close_code
        self.close_reason = close_reason
        super().__init__(message)


class ProtocolError(SvedError):
    """The server answered something this client does not understand (not
    JSON, or not as many estimates as samples). Indicates a version mismatch
    or a bug; the message quotes what came back."""
