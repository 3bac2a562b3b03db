"""The one rule for showing text that came from outside (a file's content, a folder's name, a path, a
request header) on a terminal, in a log line or on the page: every character a terminal or a browser
would act on instead of show becomes a visible escape, so a name cannot set the window title, clear
the screen, hide itself (NUL), reorder the line (a bidi override) or start a fake line of its own.

Escaped: controls (C0 with tab, newline and ESC; DEL; C1), format characters (bidi overrides and
isolates, zero-width characters), line and paragraph separators, surrogates (the undecodable bytes of a
file name), private-use and unassigned code points. Letters of every script, accents, symbols and
spaces stay as they are: ``été/中文`` prints as ``été/中文``.
"""

from __future__ import annotations

import logging
import unicodedata

HIDDEN = frozenset(("Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp"))
"""Unicode categories a terminal or a browser acts on or shows as nothing."""

_NAMED = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}


def escape_char(char: str) -> str:
    """One hidden character as Python writes it in a string literal: ``\\x1b``, ``\\u202e``, ``\\n``."""
    code = ord(char)
    if char in _NAMED:
        return _NAMED[char]
    return f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}" if code < 0x10000 else f"\\U{code:08x}"


def printable(text: object, *, keep_newlines: bool = False) -> str:
    """``text`` (or ``str(text)``) with every hidden character escaped; newlines too unless
    ``keep_newlines`` (a traceback's lines), so a one-line message stays one line."""
    text = str(text)
    if text.isascii() and text.isprintable():
        return text  # nearly every message: nothing to look at
    return "".join(escape_char(c) if unicodedata.category(c) in HIDDEN and not (keep_newlines and c == "\n") else c
                   for c in text)


def is_printable(text: str) -> bool:
    """Whether ``text`` shows as itself under :func:`printable`."""
    return printable(text) == text


class PrintableFormatter(logging.Formatter):
    """Log lines through :func:`printable`: a record's message is one line, whatever names it holds;
    a traceback keeps its lines, each escaped."""

    def formatMessage(self, record: logging.LogRecord) -> str:
        return printable(super().formatMessage(record))

    def formatException(self, ei) -> str:
        return printable(super().formatException(ei), keep_newlines=True)

    def formatStack(self, stack_info: str) -> str:
        return printable(super().formatStack(stack_info), keep_newlines=True)
