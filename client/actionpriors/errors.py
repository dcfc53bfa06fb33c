"""Typed errors of the prior-store client: one class per HTTP status a caller may handle.

Every error carries the server's `{"error": {type, message, details}}` body, so callers can
branch on the class and still log exactly what the server said. A chunked submission's
partial failure is `actionpriors.client.contributions.PartialSubmissionError`, beside it.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import httpx


class PriorStoreError(Exception):
    """Base of every client error; `status` is None when no HTTP answer arrived."""

    def __init__(
        self, message: str, *, status: int | None = None, type: str = "error", details: Any = None
    ) -> None:
        super().__init__(message)
        self.message = message
        self.status = status
        self.type = type
        self.details = details

    def __str__(self) -> str:
        """Status, type, message and details in one line, so a traceback names what failed."""
        prefix = f"{self.status} {self.type}" if self.status is not None else self.type
        text = f"{prefix}: {self.message}"
        if self.details is not None:
            text += f" (details: {json.dumps(self.details, default=str)})"
        return text


class APIStatusError(PriorStoreError):
    """An HTTP error answer: `status` is its code and `response` the answer itself (None for
    an error the client raised on the server's behalf, such as a domain mismatch)."""

    status: int

    def __init__(
        self,
        message: str,
        *,
        status: int,
        type: str = "error",
        details: Any = None,
        response: httpx.Response | None = None,
    ) -> None:
        super().__init__(message, status=status, type=type, details=details)
        self.response = response


class BadRequestError(APIStatusError):
    """400: the request is malformed."""


class AuthenticationError(APIStatusError):
    """401: no API key, or an unknown one."""


class PermissionDeniedError(APIStatusError):
    """403: the key may not do this (e.g. delete a domain without the admin role)."""


class NotFoundError(APIStatusError):
    """404: no such domain or contribution."""


class ConflictError(APIStatusError):
    """409: the request contradicts the current state (the domain exists, already retracted)."""


class DomainMismatchError(ConflictError, ValueError):
    """`ensure_domain` found the domain with other actions than the ones asked for."""


class PayloadTooLargeError(APIStatusError):
    """413: the body is over the server's limit; lower `chunk_rows`."""


class UnprocessableEntityError(APIStatusError):
    """422: the body is well-formed but invalid, or an Idempotency-Key was reused."""


class RateLimitError(APIStatusError):
    """429: too many requests; retried with the server's Retry-After before it surfaces."""


class InternalServerError(APIStatusError):
    """5xx but 503: the server failed; the service guarantees the failed write changed nothing."""


class ServiceUnavailableError(APIStatusError):
    """503: the store cannot serve now (database unreachable or not migrated, shutting down);
    retried before it surfaces, and nothing failed that a later attempt would not redo."""


class APIConnectionError(PriorStoreError):
    """The request got no HTTP answer: refused, reset, or dropped mid-way."""

    def __init__(self, message: str) -> None:
        super().__init__(message, type="connection_error")


class APITimeoutError(APIConnectionError):
    """The request timed out; a write may or may not have been applied (a retry is safe)."""

    def __init__(self, message: str) -> None:
        PriorStoreError.__init__(self, message, type="timeout")


_BY_STATUS: dict[int, type[APIStatusError]] = {
    400: BadRequestError,
    401: AuthenticationError,
    403: PermissionDeniedError,
    404: NotFoundError,
    409: ConflictError,
    413: PayloadTooLargeError,
    422: UnprocessableEntityError,
    429: RateLimitError,
    503: ServiceUnavailableError,
}


def error_for_status(response: httpx.Response, type: str, message: str, details: Any) -> APIStatusError:
    """The typed error for an HTTP error answer; unmapped 4xx get the `APIStatusError` base."""
    status = response.status_code
    cls = _BY_STATUS.get(status) or (InternalServerError if status >= 500 else APIStatusError)
    return cls(message, status=status, type=type, details=details, response=response)
