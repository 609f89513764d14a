"""The one user-facing error type.

Everything a user can get wrong (an unknown name, a value out of range, a missing or corrupt
file, an output that would be overwritten) raises :class:`DriveILError`; the command line prints
it as one line ``drive-il: error: ...`` and exits with :data:`EXIT_USAGE`. Any other exception
is a bug.
"""

from __future__ import annotations

EXIT_USAGE = 2
"""Exit code of bad input (argparse's own)."""


class DriveILError(ValueError):
    """A user-facing error: bad input, reported by the CLI as one line with exit code 2."""
