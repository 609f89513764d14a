"""The package's shape: no import cycles, and the light modules stay light.

An import cycle is counted through every import, those inside functions included (a cycle closed
by a function-level import is still a cycle); imports under ``if TYPE_CHECKING:`` are type hints
only and do not count.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2] / "drive_il"
HEAVY = (
    "torch",
    "gymnasium",
    "highway_env",
    "pandas",
    "scipy",
    "matplotlib",
    "imitation",
    "stable_baselines3",
    "minari",
    "h5py",
    "cv2",
)


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _type_checking_lines(tree: ast.AST) -> set[int]:
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for sub in node.body:
                for inner in ast.walk(sub):
                    if hasattr(inner, "lineno"):
                        lines.add(inner.lineno)
    return lines


def import_graph() -> dict[str, set[str]]:
    """Module -> the drive_il modules it imports (resolved to modules, not packages' names)."""
    modules = {_module_name(p): p for p in ROOT.rglob("*.py")}
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for mod, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        hints = _type_checking_lines(tree)
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        for node in ast.walk(tree):
            if getattr(node, "lineno", None) in hints:
                continue
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*up, base]) if base else ".".join(up)
                # ``from pkg import sub`` imports the submodule (and the package's face, which
                # is not an edge of logic); ``from mod import name`` imports the module.
                subs = [f"{base}.{a.name}" for a in node.names]
                targets = [t for t in subs if t in modules] or [base]
                if len(targets) < len(subs):
                    targets.append(base)
            for t in targets:
                while t and t not in modules:
                    t = t.rpartition(".")[0]
                if t and t != mod and t.startswith("drive_il"):
                    graph[mod].add(t)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of the graph (a list of modules, first == last), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                return stack[stack.index(n) :] + [n]
            if n not in state:
                found = visit(n)
                if found:
                    return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state:
            found = visit(m)
            if found:
                return found
    return None


def test_find_cycle_finds_one() -> None:
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_cycles() -> None:
    # A package importing its own submodules (its face) is not a cycle of logic: the package's
    # __init__ re-exporting names is resolved to the submodules themselves above.
    graph = import_graph()
    assert graph, "no modules found"
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


LIGHT = [
    "drive_il.cli",
    "drive_il.errors",
    "drive_il.seeds",
    "drive_il.spaces",
    "drive_il.types",
    "drive_il.envs",
    "drive_il.experts",
    "drive_il.policies",
    "drive_il.checkpoints",
    "drive_il.planners.config",
    "drive_il.algos.base",
    "drive_il.algos.registry",
    "drive_il.data.demos",
]


def _modules_after(code: str) -> set[str]:
    """The modules a fresh interpreter has loaded after running ``code``."""
    out = subprocess.run(
        [sys.executable, "-c", f"{code}\nimport sys\nprint(' '.join(sys.modules))"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    return set(out)


def _heavy_after(code: str) -> list[str]:
    return sorted({m.split(".")[0] for m in _modules_after(code)} & set(HEAVY))


@pytest.mark.parametrize("module", LIGHT)
def test_light_modules_import_nothing_heavy(module: str) -> None:
    assert _heavy_after(f"import {module}") == []


def test_learner_modules_and_the_parser_are_light() -> None:
    """Building the whole command line and importing every learner module (their configs)
    loads neither torch nor the simulator: ``--help`` and bad input answer at once."""
    code = (
        "from drive_il.cli import build_parser\n"
        "build_parser()\n"
        "from drive_il.algos.registry import LEARNERS\n"
        "for e in LEARNERS.values(): e.default_config().validate()\n"
    )
    assert _heavy_after(code) == []


def test_a_command_builds_only_the_arguments_it_parses() -> None:
    """``drive-il collect ...`` adds no learner's options (each imports its module) and loads no
    numpy: a refusal while parsing costs the interpreter's start and little more. Naming a
    learner adds that learner's options only."""
    collect = _modules_after(
        "from drive_il.cli import build_parser\n"
        "build_parser().parse_args(['collect', '--out', 'x', '--expert', 'cautious'])\n"
    )
    assert "numpy" not in collect
    assert not {m for m in collect if m.startswith("drive_il.algos.")} - {"drive_il.algos.registry"}
    train = _modules_after(
        "from drive_il.cli import build_parser\n"
        "a = build_parser().parse_args(['train', 'bc', '--out', 'x', '--demos', 'd'])\n"
        "assert a.learner == 'bc' and a.demos == 'd'\n"
    )
    assert "drive_il.algos.cloning.bc" in train
    assert "drive_il.algos.reward.maxent" not in train and "drive_il.algos.offline.cql" not in train


def test_every_learner_is_in_the_readme_table_and_docs() -> None:
    """A registered learner appears in the README's learner table and in docs/learners.md."""
    from drive_il.algos.registry import LEARNERS

    root = Path(__file__).resolve().parents[2]
    for doc in ("README.md", "docs/learners.md"):
        text = (root / doc).read_text(encoding="utf-8")
        table = "\n".join(line for line in text.splitlines() if line.startswith("| "))
        missing = [n for n in LEARNERS if f"`{n}`" not in table]
        assert not missing, f"{doc} lacks {missing}"
