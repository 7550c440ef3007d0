"""Problems the server reports, one class per stable code (see protocol/PROTOCOL.md)."""

from __future__ import annotations

from typing import Any


class Problem(Exception):
    """An error with a stable code, sent as application/problem+json."""

    code = "internal_error"
    status = 500
    title = "Internal error"

    def __init__(self, detail: str, **extra: Any) -> None:
        super().__init__(detail)
        self.detail = detail
        self.extra = extra

    def body(self) -> dict[str, Any]:
        return {
            "type": f"urn:env-server:problem:{self.code}",
            "title": self.title,
            "status": self.status,
            "code": self.code,
            "detail": self.detail,
            **self.extra,
        }


def _problem(code: str, status: int, title: str) -> type[Problem]:
    return type(
        "".join(part.capitalize() for part in code.split("_")),
        (Problem,),
        {"code": code, "status": status, "title": title},
    )


InvalidRequest = _problem("invalid_request", 400, "Invalid request")
Unauthorized = _problem("unauthorized", 401, "Unauthorized")
NotFound = _problem("not_found", 404, "Not found")
UnknownEnv = _problem("unknown_env", 404, "Unknown environment")
UnknownInstance = _problem("unknown_instance", 404, "Unknown instance")
MethodNotAllowed = _problem("method_not_allowed", 405, "Method not allowed")
RequestTimeout = _problem("request_timeout", 408, "Request timeout")
EpisodeEnded = _problem("episode_ended", 409, "Episode ended")
NotReset = _problem("not_reset", 409, "Instance not reset")
InstanceBroken = _problem("instance_broken", 409, "Instance broken")
BodyTooLarge = _problem("body_too_large", 413, "Body too large")
OverBudget = _problem("over_budget", 413, "Over budget")
ResponseTooLarge = _problem("response_too_large", 413, "Response too large")
UnsupportedMediaType = _problem("unsupported_media_type", 415, "Unsupported media type")
HostNotAllowed = _problem("host_not_allowed", 421, "Host not allowed")
InvalidKwargs = _problem("invalid_kwargs", 422, "Invalid kwargs")
InvalidOptions = _problem("invalid_options", 422, "Invalid reset options")
InvalidAction = _problem("invalid_action", 422, "Invalid action")
PixelsUnsupported = _problem("pixels_unsupported", 422, "Pixels unsupported")
NoQStar = _problem("no_q_star", 422, "No Q*")
QStarTooCostly = _problem("q_star_too_costly", 422, "Q* too costly")
TooManyInstances = _problem("too_many_instances", 429, "Too many instances")
BudgetFull = _problem("budget_full", 429, "Budget full")
EnvError = _problem("env_error", 500, "Environment error")
WorkerDied = _problem("worker_died", 500, "Worker died")
InternalError = _problem("internal_error", 500, "Internal error")
TooManyConnections = _problem("too_many_connections", 503, "Too many connections")
ShuttingDown = _problem("shutting_down", 503, "Shutting down")
EnvTimeout = _problem("env_timeout", 504, "Environment timed out")

ALL = [
    InvalidRequest,
    Unauthorized,
    NotFound,
    UnknownEnv,
    UnknownInstance,
    MethodNotAllowed,
    RequestTimeout,
    EpisodeEnded,
    NotReset,
    InstanceBroken,
    BodyTooLarge,
    OverBudget,
    ResponseTooLarge,
    UnsupportedMediaType,
    HostNotAllowed,
    InvalidKwargs,
    InvalidOptions,
    InvalidAction,
    PixelsUnsupported,
    NoQStar,
    QStarTooCostly,
    TooManyInstances,
    BudgetFull,
    EnvError,
    WorkerDied,
    InternalError,
    TooManyConnections,
    ShuttingDown,
    EnvTimeout,
]
