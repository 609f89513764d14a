"""Packaging beyond what pyproject.toml can say: the top-level ``experts/`` folder (the source
of truth for the expert definitions) ships inside the package as ``drive_il._experts``, so a
non-editable install finds them (``drive_il.experts.experts_dir``)."""

from setuptools import find_packages, setup

setup(
    packages=[*find_packages(include=["drive_il", "drive_il.*"]), "drive_il._experts"],
    package_dir={"drive_il._experts": "experts"},
    package_data={"drive_il": ["py.typed"], "drive_il._experts": ["*.toml"]},
)
