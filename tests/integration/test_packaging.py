"""A non-editable install works: the wheel holds the expert files, and an installed copy (outside
the checkout) finds and loads them."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_wheel_ships_the_experts_and_an_installed_copy_finds_them(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            str(ROOT),
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(wheels),
        ],
        check=True,
        capture_output=True,
        text=True,
        timeout=600,
    )
    (wheel,) = wheels.glob("drive_il-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    shipped = sorted(Path(n).name for n in names if n.startswith("drive_il/_experts/"))
    assert shipped == sorted(p.name for p in (ROOT / "experts").glob("*.toml"))
    assert "drive_il/py.typed" in names
    site = tmp_path / "site"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--no-deps",
            "-q",
            "--target",
            str(site),
            str(wheel),
        ],
        check=True,
        capture_output=True,
        text=True,
        timeout=600,
    )
    code = (
        "import drive_il.experts as e, pathlib;"
        f"assert pathlib.Path(e.__file__).is_relative_to(pathlib.Path(r'{site}'));"
        "print(e.experts_dir()); print(','.join(e.available_experts()));"
        "print(e.load_spec('fast').name)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        env={"PYTHONPATH": str(site), "PATH": ""},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    where, names_line, fast = out.stdout.split()
    assert Path(where) == site / "drive_il" / "_experts"
    experts = (p.stem for p in (ROOT / "experts").glob("*.toml"))
    assert names_line.split(",") == sorted(n for n in experts if not n.startswith("ladder-"))
    assert fast == "fast"
