"""``drive-il train apprenticeship | maxent``: the learners not yet on the learner contract keep
their own parsers here until they move (:mod:`drive_il.cli.train` builds every other one from
the registry).
"""

from __future__ import annotations

import argparse
import importlib
from typing import Any


# -- parser --------------------------------------------------------------------------------------
def add_legacy_parsers(sub: Any, skip: set[str]) -> None:
    """Add the learners not yet on the contract to ``drive-il train`` (``sub``: its subparsers)."""
    for name, module, help_ in _PLUGGED:
        if name in skip:
            continue
        p = sub.add_parser(name, help=help_)
        mod = importlib.import_module(module)
        mod.add_arguments(p)
        p.set_defaults(func=_lazy_run(module))


_PLUGGED = (
    (
        "apprenticeship",
        "drive_il.algos.apprenticeship",
        "apprenticeship learning (Abbeel & Ng 2004): projection or max-margin",
    ),
    ("maxent", "drive_il.algos.maxent_irl", "MaxEnt IRL (Ziebart 2008; deep: Wulfmeier 2015)"),
)


def _lazy_run(module: str) -> Any:
    def run(args: argparse.Namespace) -> dict[str, Any]:
        return importlib.import_module(module).run(args)

    return run


__all__ = ["add_legacy_parsers"]
