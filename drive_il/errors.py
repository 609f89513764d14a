"""The one user-facing error type.

Everything a user can get wrong (an unknown name, a value out of range, a missing or corrupt
file, an output that would be overwritten) raises :class:`DriveILError`; the command line prints
it as one line ``drive-il: error: ...`` and exits with :data:`EXIT_USAGE`. Any other exception
is a bug.
"""

from __future__ import annotations

from collections.abc import Iterable

EXIT_USAGE = 2
"""Exit code of bad input (argparse's own)."""


class DriveILError(ValueError):
    """A user-facing error: bad input, reported by the CLI as one line with exit code 2."""


def one_of(
    value: object,
    choices: Iterable[object],
    what: str,
    error: type[DriveILError] = DriveILError,
) -> None:
    """An ``error`` ``unknown WHAT 'VALUE'; choose from A, B, C`` unless ``value`` is among
    ``choices`` (the one wording of every check of a name against its valid set)."""
    options = list(choices)
    if value not in options:
        raise error(f"unknown {what} {value!r}; choose from {', '.join(map(str, options))}")
