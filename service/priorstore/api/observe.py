"""One log line and one metrics sample per request, with a request id for tracing.

The line is JSON for machines (a file, a pipe, a log collector) and short text for a person
at a terminal, where a success is only shown at LOG_LEVEL=debug: an hour of use is then the
few requests that failed, not hundreds of JSON lines. A plain ASGI middleware: cheaper than
Starlette's BaseHTTPMiddleware on every request.
"""

import logging
import sys
import time
import uuid
from typing import Any

import orjson
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .. import metrics
from ..settings import Settings

ACCESS_LOGGER = "priorstore.access"
REQUEST_ID_HEADER = b"x-request-id"


class JsonFormatter(logging.Formatter):
    converter = time.gmtime  # type: ignore[assignment]  # UTC: the stamp ends in "Z", as all ours do
    _second = -1
    _stamp = ""

    def _timestamp(self, record: logging.LogRecord) -> str:
        """Formatted once per second: strftime was a tenth of a small request's log line."""
        second = int(record.created)
        if second != self._second:
            self._second, self._stamp = second, self.formatTime(record, "%Y-%m-%dT%H:%M:%SZ")
        return self._stamp

    def format(self, record: logging.LogRecord) -> str:
        line: dict[str, Any] = {
            "ts": self._timestamp(record),
            "level": record.levelname.lower(),
            "logger": record.name,
            "message": record.getMessage(),
        }
        line.update(getattr(record, "fields", {}))
        return orjson.dumps(line, default=str).decode()


class TextFormatter(logging.Formatter):
    """`12:03:04 404 GET /v1/domains/maze 1.2 ms`: what a person reads at a terminal."""

    def format(self, record: logging.LogRecord) -> str:
        fields = getattr(record, "fields", {})
        if "status" not in fields:
            return super().format(record)
        stamp = time.strftime("%H:%M:%S", time.localtime(record.created))
        request = f"{fields['method']} {fields['path']}"
        return f"{stamp} {fields['status']} {request} {fields['duration_ms']:.1f} ms"


def log_as_text(settings: Settings) -> bool:
    """LOG_FORMAT=text, or `auto` (the default) with stderr on a terminal."""
    return settings.log_format == "text" or (settings.log_format == "auto" and sys.stderr.isatty())


def configure_access_log(settings: Settings | None = None) -> logging.Logger:
    """Access lines go to stderr, as text or JSON (see `log_as_text`), at LOG_LEVEL."""
    settings = settings or Settings()
    logger = logging.getLogger(ACCESS_LOGGER)
    if not logger.handlers:
        logger.addHandler(logging.StreamHandler())
        logger.propagate = False
    logger.handlers[0].setFormatter(TextFormatter() if log_as_text(settings) else JsonFormatter())
    logger.setLevel(settings.log_level.upper())
    return logger


def _request_id(scope: Scope) -> str:
    """The caller's X-Request-ID when it is sane, else a new one."""
    for name, value in scope.get("headers", ()):
        if name == REQUEST_ID_HEADER:
            text = value.decode("latin-1")
            if 0 < len(text) <= 128 and text.isprintable():
                return text
    return uuid.uuid4().hex


class RequestObserver:
    def __init__(self, app: ASGIApp, logger: logging.Logger, quiet_successes: bool = False) -> None:
        self.app = app
        self.logger = logger
        # Statuses below 400 are logged at DEBUG, so only LOG_LEVEL=debug shows them.
        self.success_level = logging.DEBUG if quiet_successes else logging.INFO
        self._series: dict[tuple[str, str, int], tuple[Any, Any]] = {}

    def _record(self, method: str, template: str, status: int, duration: float) -> None:
        """Metric children are looked up once per (method, route, status), not per request."""
        series = self._series.get((method, template, status))
        if series is None:
            series = self._series[(method, template, status)] = (
                metrics.REQUESTS.labels(method, template, str(status)),
                metrics.LATENCY.labels(method, template),
            )
        series[0].inc()
        series[1].observe(duration)

    def _log(self, fields: dict[str, Any]) -> None:
        """`Logger.log` without its caller lookup (a stack walk per line); handlers still
        get an ordinary record, with the fields in `record.fields`."""
        level = self.success_level if fields["status"] < 400 else logging.INFO
        if self.logger.isEnabledFor(level):
            record = self.logger.makeRecord(
                self.logger.name, level, __file__, 0, "request", (), None, extra={"fields": fields}
            )
            self.logger.handle(record)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = time.perf_counter()
        request_id = _request_id(scope)
        status = 500

        async def send_with_id(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
                message["headers"] = [*message.get("headers", ()), (REQUEST_ID_HEADER, request_id.encode())]
            await send(message)

        try:
            await self.app(scope, receive, send_with_id)
        finally:
            duration = time.perf_counter() - started
            template = getattr(scope.get("route"), "path", "unmatched")
            self._record(scope["method"], template, status, duration)
            self._log(
                {
                    "request_id": request_id,
                    "method": scope["method"],
                    "route": template,
                    "path": scope["path"],
                    "status": status,
                    "duration_ms": round(duration * 1000, 3),
                }
            )
