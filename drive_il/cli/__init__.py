"""``drive-il``: the command line, one module per command group.

============  =====================================================================
command       module
============  =====================================================================
collect       :mod:`drive_il.cli.collect`   record expert demonstrations
eval, video   :mod:`drive_il.cli.evaluate`  a policy on held-out seeds, numbers or video
train         :mod:`drive_il.cli.train`     one sub-command per registered learner
log, ope      :mod:`drive_il.cli.ope`       behaviour logs and off-policy estimates
bench         :mod:`drive_il.cli.bench`     a benchmark sweep and its report
posterior     :mod:`drive_il.cli.posterior` policies valued under a reward posterior
============  =====================================================================

Argument parsing and input checks live here; algorithms never parse arguments. Building the
parser imports no simulator, torch or pandas, so ``--help`` and bad input answer at once; every
input is checked before work starts, and bad input is one line ``drive-il: error: ...`` on
stderr with exit code 2.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from drive_il.cli import common
from drive_il.cli.common import comma_ints, comma_names, exit_code

__all__ = ["build_parser", "comma_ints", "comma_names", "exit_code", "main"]


def build_parser() -> common.Parser:
    from drive_il.cli import bench, collect, evaluate, ope, posterior, report, train

    parser = common.Parser(
        prog=common.PROG, description="Autonomous-driving imitation benchmark on highway-env."
    )
    sub = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", parser_class=common.LazyParser
    )
    collect.add_parser(sub)
    evaluate.add_parser(sub)
    train.add_parser(sub)
    ope.add_log_parser(sub)
    ope.add_ope_parser(sub)
    bench.add_parser(sub)
    report.add_parser(sub)
    posterior.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)

    def run() -> int:
        from drive_il.data.io import git_commit

        git_commit()  # what a run reports is the code it started with
        out = args.func(args)
        if isinstance(out, common.Outcome):
            common.print_result(out.result, getattr(args, "json", False))
            for line in out.messages:
                print(f"{common.PROG}: {line}", file=sys.stderr)
            return out.code
        common.print_result(out, getattr(args, "json", False))
        return 0

    return exit_code(run)


if __name__ == "__main__":
    sys.exit(main())
