"""bench_bc_speed on the tiny preset: both learners train on the bench's demonstrations."""

from __future__ import annotations

import pandas as pd
import pytest

from drive_il.cli import exit_code


def test_bench_bc_speed_times_both_learners_on_the_same_demos(load_script, tmp_path):
    from drive_il.seeds import demo_seeds

    speed = load_script("bench_bc_speed")
    out = tmp_path / "speed"
    argv = ["--preset", "tiny", "--budgets", "1,2", "--seeds", "1", "--out", str(out)]
    assert speed.main(argv) == 0
    df = pd.read_csv(out / "bc_speed.csv")
    assert list(df["budget"]) == [1, 2]
    assert (df[["bc_s", "imitation-bc_s", "ratio"]] > 0).all().all()
    assert (df["ratio"] == df["imitation-bc_s"] / df["bc_s"]).all()
    # The demonstrations are the bench's: its cache, its seeds for training seed 1.
    from drive_il.data import load_dataset

    trajs, _ = load_dataset(out / "cache" / "demos-fast-tiny-features-s1")
    assert [int(t.seed) for t in trajs] == demo_seeds(1, 2)
    assert (out / "summary.md").read_text().count("| fast ") == 2


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--experts", "nobody"], "nobody"),
        (["--budgets", "0"], "budgets"),
        (["--seeds", "a"], "seeds"),
    ],  # fmt: skip
)
def test_bench_bc_speed_bad_input_is_one_line_and_exit_2(
    load_script, tmp_path, capsys, argv, message
):
    speed = load_script("bench_bc_speed")
    code = exit_code(lambda: speed.main([*argv, "--out", str(tmp_path / "x")]), "bench_bc_speed")
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()
