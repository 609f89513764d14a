"""The one wording of a name checked against its valid set (drive_il.errors.one_of)."""

from __future__ import annotations

import pytest

from drive_il.errors import DriveILError, one_of
from drive_il.ope.estimators import OPEInputError


def test_one_of_passes_a_valid_name_and_names_the_choices_otherwise():
    one_of("b", ("a", "b"), "thing")
    one_of("k", {"k": 1}, "key")  # a mapping's keys
    with pytest.raises(DriveILError, match=r"^unknown thing 'c'; choose from a, b$"):
        one_of("c", ("a", "b"), "thing")
    with pytest.raises(OPEInputError, match="unknown estimator 'x'"):
        one_of("x", ["is"], "estimator", OPEInputError)
