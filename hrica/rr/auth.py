"""Robot Raconteur password files: read, validate, and write a line.

Robot Raconteur's ``PasswordFileUserAuthenticator`` reads one user per line::

    <username> <md5 hex digest of the password> <privileges>

with privileges a comma-separated list, or ``_`` for none. hrica also accepts blank lines and
``#`` comments (removed before the text reaches Robot Raconteur) and a missing privileges
field (``_``).
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

from ..exceptions import InvalidParameterError

__all__ = ["password_file_line", "read_password_file"]

_MD5 = re.compile(r"^[0-9a-f]{32}$")


def password_file_line(username: str, password: str, privileges: str = "_") -> str:
    """One password-file line for ``username`` (the password stored as its MD5 digest).

    Raises:
        InvalidParameterError: an empty or blank-containing username or password.
    """
    for what, value in (("username", username), ("password", password)):
        if not value or any(c.isspace() for c in value):
            raise InvalidParameterError(f"{what} must be non-empty without blanks, got {value!r}")
    digest = hashlib.md5(password.encode("utf-8")).hexdigest()
    return f"{username} {digest} {privileges}\n"


def read_password_file(path: str | Path) -> str:
    """The password file at ``path``, validated and normalised to Robot Raconteur's format.

    Raises:
        InvalidParameterError: the file cannot be read, has no user, or a malformed line.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise InvalidParameterError(f"cannot read password file {str(p)!r}: {exc}") from exc
    lines = []
    for k, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = line.split()
        if len(fields) == 2:
            fields.append("_")
        if len(fields) != 3 or not _MD5.match(fields[1].lower()):
            raise InvalidParameterError(
                f"{p}:{k}: expected '<username> <md5 hex of password> [privileges]', got {raw!r}"
            )
        lines.append(f"{fields[0]} {fields[1].lower()} {fields[2]}")
    if not lines:
        raise InvalidParameterError(f"password file {str(p)!r} has no user")
    return "\n".join(lines) + "\n"
