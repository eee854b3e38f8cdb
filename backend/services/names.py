"""Display names: control characters stripped, whitespace collapsed, length limited.

Names are stored as typed (no HTML escaping here); the frontend escapes them on display.
"""

from __future__ import annotations

import re
import unicodedata

MAX_NAME_LENGTH = 40
_SPACES = re.compile(r"\s+")


def clean_display_name(raw: str) -> str:
    """``raw`` without control or format characters, single-spaced, trimmed to 40 characters."""
    kept = "".join(
        " " if ch.isspace() else ch
        for ch in unicodedata.normalize("NFC", raw)
        if ch.isspace() or unicodedata.category(ch)[0] != "C"
    )
    return _SPACES.sub(" ", kept).strip()[:MAX_NAME_LENGTH]
