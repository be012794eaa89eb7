"""Who may order: the bearer token of ``agent.serve``'s HTTP API (``--token-file``), read and checked.

A request carries ``Authorization: Bearer TOKEN``; the token is compared in constant time. Serving on an address
other than loopback without a token is refused: anyone on the network could send the vehicle anywhere.
"""

from __future__ import annotations

import hmac
import ipaddress
from pathlib import Path

MIN_TOKEN_CHARS = 16
"""The shortest token accepted (e.g. ``python -c "import secrets; print(secrets.token_urlsafe(32))"``)."""


def read_token(path: str | Path) -> str:
    """The token in the file ``path`` (its first line, stripped); ValueError naming the file if it cannot be read
    or is too short."""
    try:
        lines = Path(path).read_text().splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"--token-file {path}: cannot read the token ({err})") from None
    token = lines[0].strip() if lines else ""
    if len(token) < MIN_TOKEN_CHARS or any(c.isspace() for c in token):
        raise ValueError(f"--token-file {path}: expected a token of at least {MIN_TOKEN_CHARS} characters and no "
                         f"spaces on its first line, found {len(token)} characters")
    return token


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or ``localhost``) is this machine's loopback only."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def authorized(header: str | None, token: str | None) -> bool:
    """Whether an ``Authorization`` header carries ``token`` (always, without a token to check)."""
    if token is None:
        return True
    scheme, _, given = (header or "").partition(" ")
    return scheme.lower() == "bearer" and hmac.compare_digest(given.strip().encode(), token.encode())
