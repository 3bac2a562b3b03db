"""The package's own error types: every failure a user can cause comes out as one of these.

Each error names the bad input (a file, a line, a config key, a field) so the message alone tells
the user what to fix.
"""

from __future__ import annotations

from pathlib import Path

from .printable import printable


class FruitappError(Exception):
    """Base of every error fruitapp raises on purpose."""


class ConfigError(FruitappError, ValueError):
    """A configuration value or key is wrong; the message names the key."""


class InputError(FruitappError, ValueError):
    """An input file or folder is missing or malformed.

    ``path`` and ``line`` (1-based), when known, are part of the message and kept as attributes.
    """

    def __init__(self, message: str, path: str | Path | None = None, line: int | None = None):
        self.path = Path(path) if path is not None else None
        self.line = line
        where = ""
        if path is not None:
            where = printable(path)  # a name from outside must not act on the terminal or the page
            if line is not None:
                where += f", line {line}"
            where += ": "
        super().__init__(where + message)


class RunFolderError(FruitappError):
    """The run folder cannot be used (locked by another run, not a run folder, unreadable cache)."""


class RunCancelled(FruitappError):
    """A run was cancelled through its progress callback; finished stages stay cached."""


class WriteError(FruitappError, OSError):
    """A file could not be written (a folder in its place, a full disk, no permission): names the
    file. An OSError too, so code that catches those to say more still does."""

    def __init__(self, path: str | Path, cause: OSError):
        super().__init__(cause.errno, cause.strerror or str(cause))
        self.filename = str(path)

    def __str__(self) -> str:
        return f"{printable(self.filename)}: cannot write the file ({self.strerror})"
