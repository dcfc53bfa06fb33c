"""One error hierarchy: every failure a client can cause carries its HTTP status and type."""

from typing import Any


class PriorStoreError(Exception):
    """Base of every error the API renders as `{"error": {type, message, details}}`."""

    status_code = 500
    error_type = "internal_error"

    def __init__(self, message: str, details: Any = None) -> None:
        super().__init__(message)
        self.message = message
        self.details = details

    def to_body(self) -> dict[str, Any]:
        return {"error": {"type": self.error_type, "message": self.message, "details": self.details}}


class InvalidInput(PriorStoreError):
    status_code = 422
    error_type = "invalid_input"


class IdempotencyKeyReused(PriorStoreError):
    status_code = 422
    error_type = "idempotency_key_reused"


class NotFound(PriorStoreError):
    status_code = 404
    error_type = "not_found"


class NotAcceptable(PriorStoreError):
    status_code = 406
    error_type = "not_acceptable"


class Conflict(PriorStoreError):
    status_code = 409
    error_type = "conflict"


class PayloadTooLarge(PriorStoreError):
    status_code = 413
    error_type = "payload_too_large"


class UnsupportedMediaType(PriorStoreError):
    status_code = 415
    error_type = "unsupported_media_type"


class Unauthorized(PriorStoreError):
    status_code = 401
    error_type = "unauthorized"


class Forbidden(PriorStoreError):
    status_code = 403
    error_type = "forbidden"


class ServiceUnavailable(PriorStoreError):
    status_code = 503
    error_type = "unavailable"
