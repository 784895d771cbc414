"""Domain errors of the service and how they map to HTTP status codes.

Schema errors are FastAPI's 422 (naming the field). Everything here is a well-formed request the
current state cannot accept: 400 (bad data for this session), 404 (unknown id), 409 (conflict,
e.g. a timestamp going backwards or a taken name), 413 (too large), 422 (a value the schema
allows but the session cannot believe, e.g. a timestamp far in the future), 503 (busy / full).
"""

from __future__ import annotations


class ServiceError(Exception):
    status_code = 400

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.field = field


class BadInput(ServiceError):
    status_code = 400


class NotFound(ServiceError):
    status_code = 404


class Conflict(ServiceError):
    status_code = 409


class TooLarge(ServiceError):
    status_code = 413


class Unprocessable(ServiceError):
    status_code = 422


class TooMany(ServiceError):
    status_code = 429


class Unavailable(ServiceError):
    status_code = 503
