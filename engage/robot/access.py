"""Who may talk to ``engage serve``: bearer tokens, and the rule for listening beyond loopback.

A robot's service writes outcomes into the robot's model. On loopback (``127.0.0.1``, ``::1``,
``localhost``) only processes of the robot's own machine reach it, and it may run without a
credential, as before. On any other address anyone on the network could, so :func:`check_exposure`
refuses to start without a token. With a token, every writing endpoint (``POST``) needs the
header ``Authorization: Bearer <token>``; the reading endpoints (``GET /status``, ``/surface``,
``/arrivals``, the operator page) take the write token or a separate *read token* (an operator's
screen should not be able to change the model). ``GET /healthz`` stays open, for a supervisor's
liveness check; it says nothing but the number of events. Tokens are compared in constant time
(:func:`hmac.compare_digest`). A refusal is 401, JSON ``{"error", "field": null}``, with
``WWW-Authenticate: Bearer``.

Tokens come from files (``--token-file``, ``--read-token-file``: the first line, stripped) or the
environment (``ENGAGE_TOKEN``, ``ENGAGE_READ_TOKEN``). A token is at least 16 characters, all
printable ASCII (it travels in an HTTP header).

What a token does not protect: the traffic itself. Over plain HTTP the token and every answer
cross the network in clear; put TLS in front (a reverse proxy, docs/service.md). Nor does it limit
what a holder of the write token may do, or protect the state folder on disk.

Example:
    >>> keys = AccessKeys(write="s3cret-token-0123456789")
    >>> keys.allows("POST", "Bearer s3cret-token-0123456789"), keys.allows("POST", None)
    (True, False)
    >>> keys.allows("GET", None), AccessKeys().allows("POST", None)
    (False, True)
"""

from __future__ import annotations

import hmac
import ipaddress
import os
from dataclasses import dataclass
from pathlib import Path

from engage.system.errors import ConfigError

__all__ = [
    "MIN_TOKEN_LENGTH",
    "OPEN_PATHS",
    "READ_TOKEN_VARIABLE",
    "TOKEN_VARIABLE",
    "AccessKeys",
    "check_exposure",
    "is_loopback",
    "load_keys",
]

#: Environment variables that hold the tokens (a file given on the command line wins).
TOKEN_VARIABLE = "ENGAGE_TOKEN"
READ_TOKEN_VARIABLE = "ENGAGE_READ_TOKEN"
#: The shortest token accepted.
MIN_TOKEN_LENGTH = 16
#: Paths anyone may read, token or not: the liveness check.
OPEN_PATHS = ("/healthz",)


@dataclass(frozen=True)
class AccessKeys:
    """The service's tokens (``None``: no credential asked for that kind of request).

    Args:
        write: The token every request may carry; writing requests must when it is set.
        read: A token for reading only (``GET``); the write token reads too.
    """

    write: str | None = None
    read: str | None = None

    @property
    def required(self) -> bool:
        """Whether any request needs a token."""
        return self.write is not None

    def allows(self, method: str, authorization: str | None) -> bool:
        """Whether a request with this ``Authorization`` header may go on."""
        if self.write is None:
            return True
        given = _bearer(authorization)
        if given is None:
            return False
        tokens = [self.write] if method not in ("GET", "HEAD") else [self.write, self.read]
        # compare with every candidate, whatever the first gives: the time says nothing; as
        # bytes, since compare_digest refuses str holding non-ASCII characters (a header or a
        # ?token= of any text must be a 401, never a 500)
        presented = given.encode("utf-8", "surrogatepass")
        matches = [hmac.compare_digest(presented, t.encode()) for t in tokens if t is not None]
        return any(matches)


def _bearer(header: str | None) -> str | None:
    if not header:
        return None
    scheme, _, token = header.partition(" ")
    return token.strip() if scheme.lower() == "bearer" and token.strip() else None


def is_loopback(host: str) -> bool:
    """``127.0.0.0/8``, ``::1`` or ``localhost``: reachable from this machine only."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _token(path: str | Path | None, variable: str, option: str) -> str | None:
    if path is not None:
        try:
            lines = Path(path).read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError) as err:
            raise ConfigError(f"{option} {str(path)!r}: cannot be read ({err})") from None
        token = lines[0].strip() if lines else ""
        where = f"{option} {str(path)!r}"
    else:
        token = os.environ.get(variable, "").strip()
        where = f"${variable}"
        if not token:
            return None
    if not (token.isascii() and token.isprintable()):
        raise ConfigError(
            f"{where}: the token holds a character that is not printable ASCII; a bearer token "
            "is sent in an HTTP header (e.g. python -c 'import secrets; "
            "print(secrets.token_urlsafe())')"
        )
    if len(token) < MIN_TOKEN_LENGTH:
        raise ConfigError(
            f"{where}: the token has {len(token)} characters; give one of at least "
            f"{MIN_TOKEN_LENGTH} (e.g. python -c 'import secrets; print(secrets.token_urlsafe())')"
        )
    return token


def load_keys(
    token_file: str | Path | None = None, read_token_file: str | Path | None = None
) -> AccessKeys:
    """The tokens of ``--token-file`` / ``--read-token-file``, else of the environment.

    Raises:
        ConfigError: A file cannot be read, a token is too short or not printable ASCII, or a
            read token is given without a write token.
    """
    write = _token(token_file, TOKEN_VARIABLE, "--token-file")
    read = _token(read_token_file, READ_TOKEN_VARIABLE, "--read-token-file")
    if read is not None and write is None:
        raise ConfigError(
            "--read-token-file: a read token needs a write token too (--token-file or "
            f"${TOKEN_VARIABLE}); without one every request may write"
        )
    return AccessKeys(write, read)


def check_exposure(host: str, keys: AccessKeys) -> None:
    """Refuse to listen beyond loopback without a token.

    Raises:
        ConfigError: ``host`` is not a loopback address and ``keys`` has no write token.
    """
    if not is_loopback(host) and not keys.required:
        raise ConfigError(
            f"--host {host}: listening beyond this machine needs a token, or anyone on the "
            f"network can write into the robot's model; give --token-file FILE (or set "
            f"${TOKEN_VARIABLE}), and put TLS in front (docs/service.md)"
        )
