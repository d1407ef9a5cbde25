"""Strings from a bag (a trial label, a bag's name) bounded where they become a file name or a log line.

A label is whatever an operator typed, or whatever a bag says: it may be long (a 1 MB label) or hold characters
no file system takes. :func:`slug` makes a file-name component of at most ``SLUG_MAX`` characters (plus a short
hash of the whole text when it had to be cut, so two long labels stay apart); :func:`clip` a log or message
text of at most ``CLIP_MAX`` characters that says it was cut.
"""

from __future__ import annotations

import hashlib
import re

SLUG_MAX = 100  # characters of a file-name component from a label (the hash comes on top)
CLIP_MAX = 200  # characters of a label in a log line or a message


def slug(text: str, limit: int = SLUG_MAX, fallback: str = "trial") -> str:
    """``L#4`` -> ``L4``: the letters, digits, ``._-`` of ``text``; longer than ``limit``: its first ``limit``
    characters, ``-`` and 8 hex digits of the text's SHA-1."""
    clean = re.sub(r"[^A-Za-z0-9._-]+", "", text.replace("#", "")) or fallback
    if len(clean) <= limit:
        return clean
    return f"{clean[:limit]}-{hashlib.sha1(text.encode('utf-8', 'replace')).hexdigest()[:8]}"


def clip(text: str, limit: int = CLIP_MAX) -> str:
    """``text`` when it has at most ``limit`` characters, else its first ``limit`` and how long it was."""
    if len(text) <= limit:
        return text
    return f"{text[:limit]}... (cut: {len(text)} characters)"
