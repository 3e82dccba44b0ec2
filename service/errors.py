"""Every error the service raises, each with its stable code.

Two families: a `ClientError` is something the request got wrong (the client must change it);
a `ServerError` is something this side cannot do now (a bundle that failed its checks, no free
worker, a bug). Only `service.api.errors` maps them to HTTP status codes, and it never answers a
`ServerError` with a 4xx.
"""

from __future__ import annotations

from typing import ClassVar


class ServiceError(Exception):
    """Base of every error with a stable, machine-readable `code` and a human `message`."""

    code: ClassVar[str] = ""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


class ClientError(ServiceError):
    """The request is wrong; sending it again unchanged gives the same answer."""


class InvalidCapture(ClientError, ValueError):
    """The capture is malformed: shapes, counts, units, or transforms are wrong."""

    code = "invalid_capture"


class InvalidMeta(ClientError, ValueError):
    """The `meta` part is not valid JSON or does not follow the ClassifyMeta schema."""

    code = "invalid_meta"


class InvalidRequest(ClientError):
    """A form field is missing or of the wrong kind."""

    code = "invalid_request"


class InvalidPointCloud(ClientError, ValueError):
    """An uploaded point cloud is malformed."""

    code = "invalid_point_cloud"


class EmptyRegion(ClientError, ValueError):
    """No valid depth pixel falls inside the segmentation region."""

    code = "empty_region"


class EmptyPointCloud(ClientError, ValueError):
    """Fusion produced, or the client sent, too few surface points to classify."""

    code = "empty_point_cloud"


class UnsupportedMedia(ClientError):
    """The body is not multipart, or a part is in none of the accepted formats."""

    code = "unsupported_media_type"


class BodyTooLarge(ClientError):
    """The body passes the size cap (by its Content-Length, or while it streams)."""

    code = "body_too_large"


class RequestTimeout(ClientError):
    """The body did not arrive within the read deadline (a stalled or trickling upload)."""

    code = "request_timeout"


class BadContentLength(ClientError):
    """The Content-Length header is not a number."""

    code = "bad_content_length"


class MalformedBody(ClientError):
    """The multipart body could not be parsed."""

    code = "malformed_body"


class ModelNotFound(ClientError):
    """The inference protocol names a model or version this service does not serve."""

    code = "model_not_found"


class RouteNotFound(ClientError):
    """No route has this path."""

    code = "not_found"


class MethodNotAllowed(ClientError):
    """The route exists but not for this HTTP method."""

    code = "method_not_allowed"


class SessionNotFound(ClientError):
    """No open session has this id (never opened, closed, or expired after its idle timeout)."""

    code = "session_not_found"


class SessionFull(ClientError):
    """The frames would take a session past its memory cap; the frames it holds stay."""

    code = "session_full"


class SessionBusy(ClientError):
    """Another request is adding frames to this session; send a session's frames in turn."""

    code = "session_busy"


class ServerError(ServiceError):
    """The service cannot answer now; nothing is wrong with the request."""


class BundleError(ServerError):
    """A model bundle is missing a file, fails its hash check, or does not match the pipeline."""

    code = "bundle_error"


class NotReady(ServerError):
    """No verified bundle is loaded (still loading, or refused)."""

    code = "not_ready"


class Overloaded(ServerError):
    """Every worker slot is busy; retry in a moment."""

    code = "overloaded"


class TooManySessions(ServerError):
    """Every session slot is taken; close a session or retry after the idle timeout."""

    code = "too_many_sessions"


class InternalError(ServerError):
    """An unexpected failure inside the service: a bug."""

    code = "internal_error"


def error_types() -> tuple[type[ServiceError], ...]:
    """Every concrete error type (those with a code), in declaration order."""
    found: list[type[ServiceError]] = []
    stack: list[type[ServiceError]] = [ServiceError]
    while stack:
        cls = stack.pop(0)
        if cls.code:
            found.append(cls)
        stack.extend(cls.__subclasses__())
    return tuple(found)


ERROR_CODES: tuple[str, ...] = tuple(cls.code for cls in error_types())
