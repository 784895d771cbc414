"""Bearer-token roles: ``viewer`` (read, stream), ``operator`` (everything), ``robot`` (own ingest).

Tokens come from :class:`server.settings.Settings`. With no token configured the server is open
(allowed only on loopback). Browsers cannot set headers on a WebSocket, so ``?token=`` works too.
"""

from __future__ import annotations

import hmac
from dataclasses import dataclass
from enum import StrEnum

from fastapi import HTTPException, Request, WebSocket, status
from fastapi.routing import APIRoute

from server.settings import Settings


class Role(StrEnum):
    viewer = "viewer"
    operator = "operator"
    robot = "robot"


@dataclass(frozen=True, slots=True)
class Principal:
    """Who is calling: a role, and for robots the robot id the token belongs to."""

    role: Role
    robot_id: str | None = None
    open_access: bool = False

    def can_read(self) -> bool:
        return self.role in (Role.viewer, Role.operator)

    def can_operate(self) -> bool:
        return self.role is Role.operator

    def can_ingest(self, robot_id: str) -> bool:
        if self.role is Role.operator:
            return True
        return self.role is Role.robot and self.robot_id == robot_id

    def can_read_robot(self, robot_id: str) -> bool:
        return self.can_read() or self.can_ingest(robot_id)

    @property
    def quota_key(self) -> str | None:
        """What the sessions this caller starts count against: its robot token (else None)."""
        return f"robot:{self.robot_id}" if self.role is Role.robot else None


OPEN = Principal(Role.operator, open_access=True)


class TokenAuth:
    """Resolves a token to a :class:`Principal` in constant time per configured token."""

    def __init__(self, settings: Settings) -> None:
        self._tokens: list[tuple[bytes, Principal]] = []
        for token in settings.operator_tokens:
            self._tokens.append((token.encode(), Principal(Role.operator)))
        for token in settings.viewer_tokens:
            self._tokens.append((token.encode(), Principal(Role.viewer)))
        for robot_id, token in settings.robot_tokens.items():
            self._tokens.append((token.encode(), Principal(Role.robot, robot_id)))

    @property
    def required(self) -> bool:
        return bool(self._tokens)

    def resolve(self, token: str | None) -> Principal | None:
        if not self._tokens:
            return OPEN
        if not token:
            return None
        given = token.encode()
        found = None
        for expected, principal in self._tokens:
            if hmac.compare_digest(expected, given) and found is None:
                found = principal
        return found


def _token_from(headers, query_params) -> str | None:
    header = headers.get("authorization", "")
    scheme, _, value = header.partition(" ")
    if scheme.lower() == "bearer" and value.strip():
        return value.strip()
    return query_params.get("token") or None


def principal_for_request(request: Request) -> Principal:
    auth: TokenAuth = request.app.state.auth
    principal = auth.resolve(_token_from(request.headers, request.query_params))
    if principal is None:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "missing or unknown bearer token",
            headers={"WWW-Authenticate": "Bearer"},
        )
    return principal


def principal_for_websocket(websocket: WebSocket) -> Principal | None:
    auth: TokenAuth = websocket.app.state.auth
    return auth.resolve(_token_from(websocket.headers, websocket.query_params))


def require_viewer(request: Request) -> Principal:
    principal = principal_for_request(request)
    if not principal.can_read():
        raise HTTPException(status.HTTP_403_FORBIDDEN, "this token may not read")
    return principal


def require_operator(request: Request) -> Principal:
    principal = principal_for_request(request)
    if not principal.can_operate():
        raise HTTPException(status.HTTP_403_FORBIDDEN, "operator token required")
    return principal


class OperatorBeforeBodyRoute(APIRoute):
    """A route that refuses a caller without an operator token before the body is read.

    FastAPI parses a multipart body (spooling its files to disk) before it runs any dependency,
    so an upload route's ``Operator`` dependency alone would answer 401 only after storing the
    upload. This check runs first; the dependency still gives the handler its principal.
    """

    def get_route_handler(self):
        handler = super().get_route_handler()

        async def operator_first(request: Request):
            require_operator(request)
            return await handler(request)

        return operator_first
