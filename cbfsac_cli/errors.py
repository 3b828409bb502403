"""Errors a user sees. The CLI prints `error: <message>` on one line and exits with `exit_code`, no traceback."""

from __future__ import annotations


class CbfsacError(Exception):
    """A failure caused by the user's input or environment, with a message that says what to do."""

    exit_code: int = 1

    def __init__(self, message: str, exit_code: int | None = None) -> None:
        super().__init__(message)
        if exit_code is not None:
            self.exit_code = exit_code


class UsageError(CbfsacError):
    """Bad input: unknown key, wrong type, unknown world id... exit code 2."""

    exit_code = 2


class ConfigError(UsageError):
    """A config file or --set override is invalid."""


class StoreError(CbfsacError):
    """The store cannot be used as it is: no driver, unreachable, not a database, unreadable contents. Exit 3."""

    exit_code = 3


class SchemaError(StoreError):
    """The store's schema is not at the head revision; the message says what to do (`cbfsac db upgrade`...)."""


class PolicyBlobError(StoreError, ValueError):
    """A policy version's stored weights do not decode. A ValueError too: callers that caught the old
    `ValueError("not a SAC checkpoint")` still do."""


class ClusterError(CbfsacError):
    """The Ray cluster cannot be used as it is: unreachable, refusing this machine, a node without cbfsac. Exit 3."""

    exit_code = 3
