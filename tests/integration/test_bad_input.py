"""Every command with each kind of bad input, through the console script: exit code 2, exactly
one stderr line ``drive-il: error: ...`` naming the problem, no traceback, and no file created
or changed. The table and its fixtures are ``scripts/probe_bad_input.py`` (which also prints how
long each command took to give up)."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="module")
def probe_script(load_script):
    return load_script("probe_bad_input")


@pytest.fixture(scope="module")
def fixtures(probe_script, tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("fixtures")
    probe_script.make_fixtures(folder)
    return folder


def test_bad_input_is_one_line_and_writes_nothing(probe_name, probe_script, fixtures, tmp_path):
    (probe,) = [p for p in probe_script.probes() if p.name == probe_name]
    outcome = probe_script.run_probe(probe, fixtures, tmp_path / "work")
    assert outcome.problems == [], f"{probe.args}: {outcome.stderr}"


def test_fixtures_are_what_the_probes_need(fixtures):
    """The probes test the commands, not missing fixtures: the good dataset loads."""
    from drive_il.data import load_dataset

    trajs, meta = load_dataset(fixtures / "demos")
    assert len(trajs) == 2 and meta["preset"] == "tiny"
    assert (fixtures / "not_utf8.toml").read_bytes().endswith(b"\xff\xfe\n")
