"""The shape of drive_il.ope: the numeric modules stay pure numpy, the pipeline's light modules
and the ``log`` / ``ope`` parsers import nothing heavy, and the parser's choices are the
library's own names."""

from __future__ import annotations

import ast
import importlib.util
import sys
from pathlib import Path

import pytest

OPE = Path(__file__).resolve().parents[2] / "drive_il" / "ope"


def _imports(path: Path) -> set[str]:
    """Every module a file imports, at any depth (function-level imports included)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
    return out


@pytest.mark.parametrize(
    "name", ["estimators", "fqe", "tabular", "mixture", "control_variates", "classes"]
)
def test_estimators_fqe_and_tabular_are_pure_numpy(name: str) -> None:
    allowed = {"drive_il.errors", "drive_il.ope.estimators", "numpy", "numpy.typing"}
    allowed |= {"drive_il.ope.control_variates"}  # pure numpy itself (its own case)
    others = {
        m for m in _imports(OPE / f"{name}.py") if m.split(".")[0] not in sys.stdlib_module_names
    }
    assert others <= allowed, others - allowed


@pytest.fixture(scope="module")
def structure():
    """tests/unit/test_structure.py, for its list of heavy packages and its import probe."""
    path = Path(__file__).with_name("test_structure.py")
    spec = importlib.util.spec_from_file_location("_ope_layout_structure", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_light_ope_modules_and_the_log_and_ope_parsers_import_nothing_heavy(structure) -> None:
    code = (
        "import drive_il.ope.logs, drive_il.ope.offline, drive_il.ope.ranking\n"
        "from drive_il.cli import common, ope\n"
        "p = common.Parser(prog='drive-il')\n"
        "sub = p.add_subparsers(dest='command')\n"
        "ope.add_log_parser(sub)\n"
        "ope.add_ope_parser(sub)\n"
        "p.parse_args(['ope', '--logged', 'x', '--policy', 'random', '--estimators', 'is,wdr'])\n"
        "p.parse_args(['log', '--temperature', '0.1', '--out', 'x'])\n"
        "p.parse_args(['log', '--logger', 'random=0.5', '--logger', 'expert:fast=0.5', '--out', "
        "'x', '--record', 'expert:fast@1'])\n"
        "p.parse_args(['ope', '--logged', 'x', '--policy', 'random', '--delta', '0.05'])\n"
        "import drive_il.ope.loggers, drive_il.ope.bounds, drive_il.ope.model_based\n"
    )
    assert structure._heavy_after(code) == []


def test_the_ope_parser_offers_the_fqe_feature_maps_and_estimators_of_the_library() -> None:
    import argparse

    from drive_il.cli.ope import add_ope_parser
    from drive_il.ope import ESTIMATORS
    from drive_il.ope.fqe_features import FQE_FEATURES

    parser = argparse.ArgumentParser()
    p = add_ope_parser(parser.add_subparsers())
    actions = {a.dest: a for a in p._actions}
    assert tuple(actions["fqe_features"].choices) == tuple(FQE_FEATURES)
    args = parser.parse_args(["ope", "--logged", "x", "--policy", "random"])
    assert args.estimators == ESTIMATORS  # the default, parsed
