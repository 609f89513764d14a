"""Build reports/adversarial/results.json and the Markdown tables from the JSON files of run.sh
(and, where they exist, of run_transfer.sh: the fast -> full table).

Usage: python reports/adversarial/table.py OUT_DIR [ALGO ...]
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np


def load(path: Path) -> dict:
    return json.loads(path.read_text())


TRAINING_SEEDS = range(10)
"""The training seeds whose files are read: run.sh's 0-2, the later runs' 3 and 4."""


def normalized(ret: float, ref: tuple[float, float]) -> float:
    """``(R - R_random) / (R_expert - R_random)``, ``ref = (R_expert, R_random)``."""
    r_e, r_r = ref
    return (ret - r_r) / (r_e - r_r)


def per_algo(rows: list[dict], algos: Sequence[str]) -> list[tuple[str, list[dict]]]:
    """The rows of each learner in ``algos`` that has any, in that order."""
    return [(a, rs) for a in algos if (rs := [r for r in rows if r["algo"] == a])]


def joined(rs: list[dict], key: str, fmt: str = ".3f") -> str:
    """One column of per-seed values: ``a / b / c``."""
    return " / ".join(f"{r[key]:{fmt}}" for r in rs)


def main(out: Path, algos: list[str]) -> None:
    expert, random = load(out / "eval_expert.json"), load(out / "eval_random.json")
    r_e, r_r = expert["return"], random["return"]
    rows = []
    for algo in algos:
        for s in TRAINING_SEEDS:
            ev, tr = out / f"eval_{algo}_s{s}.json", out / f"train_{algo}_s{s}.json"
            if not (ev.exists() and tr.exists()):
                continue
            e, t = load(ev), load(tr)
            rows.append(
                {
                    "algo": algo,
                    "seed": s,
                    "episodes": e["episodes"],
                    "first_seed": e["first_seed"],
                    "return": e["return"],
                    "normalized": normalized(e["return"], (r_e, r_r)),
                    "crash_rate": e["crash_rate"],
                    "train_time_s": t["train_time_s"],
                    "env_steps": t["env_steps"],
                }
            )
    ref = {"expert": expert, "random": random}
    transfer = transfer_rows(out, (r_e, r_r))
    (Path(__file__).parent / "results.json").write_text(
        json.dumps({"references": ref, "runs": rows, "transfer": transfer}, indent=1) + "\n"
    )
    print(
        f"expert {r_e:.2f} (crash {expert['crash_rate']:.0%}), random {r_r:.2f} "
        f"(crash {random['crash_rate']:.0%}), {expert['episodes']} episodes from seed "
        f"{expert['first_seed']}"
    )
    print(
        "| learner | normalized per seed (0, 1, ...) | mean | crash per seed | mean crash | "
        "train time (s) |"
    )
    print("|---|---|---|---|---|---|")
    for algo, rs in per_algo(rows, algos):
        ns, cs = joined(rs, "normalized"), joined(rs, "crash_rate", ".0%")
        print(
            f"| {algo} | {ns} | {np.mean([r['normalized'] for r in rs]):.3f} | {cs} | "
            f"{np.mean([r['crash_rate'] for r in rs]):.1%} | {joined(rs, 'train_time_s', '.0f')} |"
        )
    print_transfer(transfer)


TRANSFER_ALGOS = ("airl", "gail", "maxent", "bc")


def transfer_rows(out: Path, fast_ref: tuple[float, float]) -> list[dict]:
    """One row per (learner, training seed) with both presets' scores, each normalized against
    the expert and random on its own preset; empty without run_transfer.sh's references."""
    if not (out / "full_expert.json").exists() or not (out / "full_random.json").exists():
        return []
    full_ref = load(out / "full_expert.json")["return"], load(out / "full_random.json")["return"]
    rows = []
    for algo in TRANSFER_ALGOS:
        for s in TRAINING_SEEDS:
            fast, full = out / f"eval_{algo}_s{s}.json", out / f"full_{algo}_s{s}.json"
            if not (fast.exists() and full.exists()):
                continue
            row: dict = {"algo": algo, "seed": s}
            for preset, path, ref in (("fast", fast, fast_ref), ("full", full, full_ref)):
                e = load(path)
                row[f"{preset}_episodes"] = e["episodes"]
                row[f"{preset}_normalized"] = normalized(e["return"], ref)
                row[f"{preset}_crash_rate"] = e["crash_rate"]
            row["loss"] = row["fast_normalized"] - row["full_normalized"]
            rows.append(row)
    return rows


def print_transfer(rows: list[dict]) -> None:
    """The fast -> full table: per-seed scores and losses, the mean loss with its standard error
    over training seeds."""
    if not rows:
        return
    print(
        "\n| learner | fast (per seed) | full (per seed) | loss fast -> full (per seed) | "
        "mean loss ± SE over seeds | crash fast / full |"
    )
    print("|---|---|---|---|---|---|")
    for algo, rs in per_algo(rows, TRANSFER_ALGOS):
        cols = [joined(rs, k) for k in ("fast_normalized", "full_normalized", "loss")]
        loss = np.array([r["loss"] for r in rs])
        se = loss.std(ddof=1) / np.sqrt(len(loss)) if len(loss) > 1 else float("nan")
        crash = (
            f"{np.mean([r['fast_crash_rate'] for r in rs]):.0%} / "
            f"{np.mean([r['full_crash_rate'] for r in rs]):.0%}"
        )
        print(
            f"| {algo} | {cols[0]} | {cols[1]} | {cols[2]} | {loss.mean():.3f} ± {se:.3f} | "
            f"{crash} |"
        )


if __name__ == "__main__":
    main(Path(sys.argv[1]), sys.argv[2:] or ["gcl", "gail", "airl"])
