"""The admin token: from settings, else generated once and kept (mode 0600) with the data."""

from __future__ import annotations

import hmac
import os
import secrets
from pathlib import Path

from backend.settings import Settings

TOKEN_FILE = "admin_token"


def token_path(settings: Settings) -> Path:
    """Where a generated admin token is kept."""
    return settings.data_dir / TOKEN_FILE


def ensure_admin_token(settings: Settings) -> tuple[str, bool]:
    """The admin token and whether it was generated just now (then the caller prints it once)."""
    if settings.admin_token:
        return settings.admin_token, False
    path = token_path(settings)
    if path.exists():
        return path.read_text(encoding="utf-8").strip(), False
    path.parent.mkdir(parents=True, exist_ok=True)
    token = secrets.token_urlsafe(32)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(token + "\n")
    return token, True


def token_matches(given: str, expected: str) -> bool:
    """Constant-time comparison of two tokens."""
    return hmac.compare_digest(given.encode("utf-8"), expected.encode("utf-8"))
