"""The CLI once through a subprocess, and its bad-input contract: one line, exit code 2."""

import json
import subprocess
import sys

import pytest


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "drive_il", *args], capture_output=True, text=True, timeout=300
    )


def _one_line_error(p: subprocess.CompletedProcess, needle: str) -> None:
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith("drive-il: error")]
    assert len(lines) == 1 and needle in lines[0], p.stderr


def test_collect_then_eval_json(tmp_path):
    out = tmp_path / "demos"
    p = run(
        "collect",
        "--expert",
        "fast",
        "--preset",
        "tiny",
        "--episodes",
        "2",
        "--seed",
        "0",
        "--out",
        str(out),
        "--quiet",
        "--json",
    )
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    assert res["episodes"] == 2 and (out / "data" / "main_data.hdf5").is_file()
    # An existing dataset is never silently overwritten.
    p = run("collect", "--preset", "tiny", "--episodes", "1", "--out", str(out), "--quiet")
    _one_line_error(p, "exists")
    p = run("eval", "random", "--preset", "tiny", "--episodes", "2", "--quiet", "--json")
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    assert res["episodes"] == 2 and 0.0 <= res["crash_rate"] <= 1.0


@pytest.mark.parametrize(
    "args,needle",
    [
        (("eval", "expert:nobody", "--preset", "tiny"), "unknown expert"),
        (("eval", "random", "--preset", "huge"), "unknown preset"),
        (("eval", "no/such/model.pt", "--preset", "tiny"), "unknown policy"),
        (("collect", "--expert", "nobody", "--out", "x", "--preset", "tiny"), "unknown expert"),
        (("eval", "random", "--preset", "tiny", "--episodes", "0"), "--episodes"),
        (("video", "random", "--preset", "tiny", "--out", "clip.gif"), "extension"),
    ],
)
def test_bad_input_one_line_exit_2(args, needle):
    _one_line_error(run(*args), needle)


def test_corrupt_model_file(tmp_path):
    bad = tmp_path / "model.pt"
    bad.write_bytes(b"not a checkpoint at all")
    _one_line_error(run("eval", str(bad), "--preset", "tiny"), "cannot read model")


def test_help_everywhere():
    for cmd in ((), ("collect",), ("eval",), ("video",)):
        p = run(*cmd, "--help")
        assert p.returncode == 0 and "usage: drive-il" in p.stdout


def test_every_subcommand_formats_its_help():
    """In process (one subprocess per command would take a minute): every parser's help renders;
    a '%' in a docstring-derived help text once broke ``drive-il train bc --help``."""
    import argparse

    from drive_il.cli import build_parser

    def walk(parser: argparse.ArgumentParser, path: tuple[str, ...]) -> list[tuple[str, ...]]:
        assert parser.format_help().startswith("usage: drive-il"), path
        seen = [path]
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    seen += walk(sub, (*path, name))
        return seen

    paths = walk(build_parser(), ())
    assert ("train", "bc") in paths and ("train", "maxent") in paths and ("bench",) in paths


def test_a_reader_that_closes_the_pipe_ends_the_command_quietly(tmp_path):
    """``drive-il eval ... --json | head -c 1``: code 141 (a shell's SIGPIPE), no traceback."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "drive_il", "eval", "random", "--preset", "tiny", "--episodes", "1",
         "--quiet", "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path,
    )  # fmt: skip
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # the reader is gone before the command prints its result
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141 and "Traceback" not in err and "BrokenPipe" not in err
