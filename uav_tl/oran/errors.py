"""Errors of the O-RAN service; each carries the HTTP status the service answers with."""

from __future__ import annotations


class ORANError(Exception):
    """A request the RICs cannot serve; ``str(err)`` is a one-line message for the caller."""

    status = 400


class NotFound(ORANError):
    """No such policy type, policy instance, decision, model or job."""

    status = 404


class Invalid(ORANError):
    """The request is well-formed JSON but asks for something impossible (a bad override, an unknown city)."""

    status = 422


class Conflict(ORANError):
    """The request is valid but the current state forbids it (an empty library, a finished job,
    damaged weights, a read-only library)."""

    status = 409


class Unavailable(ORANError):
    """The service cannot serve it now: a model's weight file is missing, the library cannot be read."""

    status = 503
