"""Typed exceptions for the gRPC status codes Cairn answers with.

Every failed call through :class:`cairn.Client` raises a subclass of
:class:`CairnError`. The exception's text is the server's message unchanged:
for invalid arguments the server names the field first
(``height_map.heights[5]: must be a finite height ...``), and
:attr:`InvalidArgument.field` holds that field path.
"""

from __future__ import annotations

import grpc


class CairnError(Exception):
    """A failed Cairn call: the base of every Cairn exception.

    ``str(error)`` is the server's status message as it was sent.
    """

    #: The status code this class stands for (``None`` on the base class,
    #: which also carries codes that have no class of their own).
    grpc_code: grpc.StatusCode | None = None

    def __init__(self, message: str, *, code: grpc.StatusCode | None = None, method: str | None = None) -> None:
        super().__init__(message)
        #: The server's status message.
        self.message: str = message
        #: The gRPC status code.
        self.code: grpc.StatusCode = code if code is not None else (self.grpc_code or grpc.StatusCode.UNKNOWN)
        #: The RPC that failed, such as ``"CreateSite"``, when known.
        self.method: str | None = method

    def __repr__(self) -> str:
        where = f" in {self.method}" if self.method else ""
        return f"{type(self).__name__}({self.code.name}{where}: {self.message!r})"


class InvalidArgument(CairnError):
    """A request field is missing or wrong (INVALID_ARGUMENT)."""

    grpc_code = grpc.StatusCode.INVALID_ARGUMENT

    @property
    def field(self) -> str | None:
        """The field path the server named (``"height_map.heights[5]"``),
        or ``None`` when the message does not start with one."""
        head, sep, _ = self.message.partition(": ")
        if not sep or not head or " " in head:
            return None
        return head


class NotFound(CairnError):
    """An id does not exist (NOT_FOUND)."""

    grpc_code = grpc.StatusCode.NOT_FOUND


class AlreadyExists(CairnError):
    """The thing to create exists already (ALREADY_EXISTS)."""

    grpc_code = grpc.StatusCode.ALREADY_EXISTS


class FailedPrecondition(CairnError):
    """The request is valid but the state forbids it, such as a stale
    ``expected_version`` (FAILED_PRECONDITION)."""

    grpc_code = grpc.StatusCode.FAILED_PRECONDITION


class ResourceExhausted(CairnError):
    """The request asks for more than the server allows, such as a message
    over ``--max-message-bytes`` (RESOURCE_EXHAUSTED)."""

    grpc_code = grpc.StatusCode.RESOURCE_EXHAUSTED


class DeadlineExceeded(CairnError):
    """The call's deadline passed (DEADLINE_EXCEEDED)."""

    grpc_code = grpc.StatusCode.DEADLINE_EXCEEDED


class Cancelled(CairnError):
    """The call was cancelled (CANCELLED)."""

    grpc_code = grpc.StatusCode.CANCELLED


class Unimplemented(CairnError):
    """The server does not implement this RPC or option (UNIMPLEMENTED)."""

    grpc_code = grpc.StatusCode.UNIMPLEMENTED


class Unavailable(CairnError):
    """No server answers at the address, or it is shutting down
    (UNAVAILABLE)."""

    grpc_code = grpc.StatusCode.UNAVAILABLE


class Unauthenticated(CairnError):
    """The server needs a bearer token and the call had none, or one it
    does not accept (UNAUTHENTICATED): pass ``token=`` or set
    ``$CAIRN_TOKEN``."""

    grpc_code = grpc.StatusCode.UNAUTHENTICATED


class Internal(CairnError):
    """The server failed (INTERNAL); its log holds the detail."""

    grpc_code = grpc.StatusCode.INTERNAL


_BY_CODE: dict[grpc.StatusCode, type[CairnError]] = {
    cls.grpc_code: cls
    for cls in (
        InvalidArgument,
        NotFound,
        AlreadyExists,
        FailedPrecondition,
        ResourceExhausted,
        DeadlineExceeded,
        Cancelled,
        Unimplemented,
        Unavailable,
        Unauthenticated,
        Internal,
    )
    if cls.grpc_code is not None
}


def error_class(code: grpc.StatusCode) -> type[CairnError]:
    """The exception class for a status code; :class:`CairnError` for codes
    without a class of their own (UNKNOWN, DATA_LOSS, ...)."""
    return _BY_CODE.get(code, CairnError)


def from_status(code: grpc.StatusCode, message: str, method: str | None = None) -> CairnError:
    """The typed exception for a status code and message."""
    return error_class(code)(message, code=code, method=method)


def from_rpc_error(error: grpc.RpcError, method: str | None = None) -> CairnError:
    """The typed exception for a ``grpc.RpcError`` raised by a stub call,
    with the status message preserved."""
    code_fn = getattr(error, "code", None)
    details_fn = getattr(error, "details", None)
    code = code_fn() if callable(code_fn) else None
    details = details_fn() if callable(details_fn) else None
    if not isinstance(code, grpc.StatusCode):
        code = grpc.StatusCode.UNKNOWN
    return from_status(code, details if details is not None else str(error), method)


__all__ = [
    "CairnError",
    "InvalidArgument",
    "NotFound",
    "AlreadyExists",
    "FailedPrecondition",
    "ResourceExhausted",
    "DeadlineExceeded",
    "Cancelled",
    "Unimplemented",
    "Unavailable",
    "Internal",
    "error_class",
    "from_status",
    "from_rpc_error",
]
