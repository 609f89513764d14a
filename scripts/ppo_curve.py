"""Score against environment steps of PPO-generator models (reports/adversarial, issue 27).

    python scripts/ppo_curve.py --model gail:M0.pt --model gail:M1.pt \
        --model imitation-gail:P0.pt --episodes 100 --seed 4300000 --out DIR

Each ``--model LABEL:PATH`` is a model trained with ``--ppo-snapshot-every N`` (ours: ``drive-il
train gail|airl --generator ppo``; imitation's: ``drive-il train imitation-gail|imitation-airl``),
which keeps the actor after every N-th generator round. Every kept actor is rolled out on the
evaluation seeds ``--seed .. --seed + --episodes - 1``, as are both ends of the normalized score
(the ``fast`` expert and the random policy), and ``DIR/results.json`` gets one row per (model,
round): its environment steps, mean return, crash rate, normalized score, and the share of its
training demonstrations' states at which its most likely action is the demonstrated one (when
the folder the model records as its demonstrations exists). ``DIR/curve.png``
draws the normalized score against environment steps, one line per model and the mean per label;
``DIR/table.md`` gives, per label and budget, the mean and the per-model scores. Results are
written after every rollout; a rerun with the same ``--out`` continues where it stopped.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from drive_il.cli.common import exit_code
from drive_il.errors import DriveILError


def parse_model(text: str) -> tuple[str, Path]:
    """``LABEL:PATH`` -> (label, path), the file checked to exist."""
    label, sep, path = text.partition(":")
    if not sep or not label.strip() or not path.strip():
        raise DriveILError(f"--model {text!r}: use LABEL:PATH")
    if not Path(path).is_file():
        raise DriveILError(f"--model {text!r}: {path} is not a file")
    return label.strip(), Path(path)


def ppo_checkpoint(path: Path) -> dict[str, Any]:
    """The checkpoint of a PPO-generator model, refused when it kept no round actors."""
    from drive_il.checkpoints import load_checkpoint

    ckpt = load_checkpoint(path)
    model = ckpt["model"]
    rounds = model.get("round_policies") if isinstance(model, dict) else None
    if not rounds:
        raise DriveILError(f"{path} keeps no round policies (train it with --ppo-snapshot-every N)")
    return ckpt


def scored(returns: list[float], refs: dict[str, Any]) -> float:
    from drive_il.eval import normalized_score

    ends = refs["random"]["return"], refs["expert"]["return"]
    return float(np.mean(normalized_score(np.asarray(returns), *ends)))


def rollout(policy: Any, episodes: int, seed: int) -> dict[str, Any]:
    from drive_il.eval import evaluate

    t0 = time.perf_counter()
    df = evaluate(policy, "fast", episodes, seed)
    return {
        "return": float(df["return"].mean()),
        "crash_rate": float(df["crashed"].mean()),
        "returns": [float(r) for r in df["return"]],
        "eval_time_s": time.perf_counter() - t0,
    }


def demo_agreement(policy: Any, demos: list[Any]) -> float:
    """The share of the demonstrated states at which the actor's most likely action is the
    demonstrated one (its training demonstrations: the model's recorded source)."""
    from drive_il.policies import observation_probs

    obs = np.concatenate([np.asarray(tr.obs[:-1]) for tr in demos])
    acts = np.concatenate([tr.acts for tr in demos])
    return float((observation_probs(policy, obs).argmax(1) == acts).mean())


def training_demos(ckpt: dict[str, Any]) -> list[Any] | None:
    """The demonstrations a model was trained on, when its recorded source folder still exists."""
    from drive_il.data.io import load_dataset

    folder = ((ckpt.get("extra") or {}).get("source") or {}).get("demos")
    if not folder or not Path(folder).is_dir():
        return None
    return load_dataset(folder)[0]


def curves(rows: list[dict[str, Any]]) -> dict[str, dict[int, list[float]]]:
    """label -> env steps -> the normalized scores of that label's models at that budget."""
    out: dict[str, dict[int, list[float]]] = {}
    for r in rows:
        out.setdefault(r["label"], {}).setdefault(int(r["env_steps"]), []).append(r["normalized"])
    return out


def table(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| learner | env steps | models | normalized (mean) | per model | crash (mean) "
        "| demo agreement (mean) |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, by_steps in curves(rows).items():
        for steps in sorted(by_steps):
            these = [r for r in rows if r["label"] == label and r["env_steps"] == steps]
            per = " / ".join(f"{r['normalized']:.2f}" for r in these)
            crash = np.mean([r["crash_rate"] for r in these])
            agree = [r["demo_agreement"] for r in these if "demo_agreement" in r]
            shown = f"{np.mean(agree):.2f}" if agree else "-"
            lines.append(
                f"| {label} | {steps:,} | {len(these)} | {np.mean(by_steps[steps]):.3f} | {per} "
                f"| {crash:.0%} | {shown} |"
            )
    return "\n".join(lines) + "\n"


def figure(rows: list[dict[str, Any]], path: Path) -> None:
    from drive_il.bench.figures import pyplot, save_figure

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for k, (label, by_steps) in enumerate(curves(rows).items()):
        color = f"C{k}"
        for model in sorted({r["model"] for r in rows if r["label"] == label}):
            mine = sorted((r["env_steps"], r["normalized"]) for r in rows if r["model"] == model)
            ax.plot(*zip(*mine), color=color, alpha=0.3, lw=1)
        xs = sorted(by_steps)
        ax.plot(xs, [np.mean(by_steps[x]) for x in xs], color=color, lw=2, marker="o", label=label)
    ax.axhline(1.0, color="k", ls=":", lw=1)
    ax.set_xlabel("generator environment steps")
    ax.set_ylabel("normalized score (1 = expert, 0 = random)")
    ax.legend()
    save_figure(fig, path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", action="append", required=True, metavar="LABEL:PATH")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=4_300_000)
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    if args.episodes < 1:
        raise DriveILError(f"--episodes must be >= 1, got {args.episodes}")
    if args.seed < 0:
        raise DriveILError(f"--seed must be >= 0, got {args.seed}")
    models = [parse_model(m) for m in args.model]
    if len({p.resolve() for _, p in models}) < len(models):
        raise DriveILError("a --model path is given twice")
    ckpts = {str(p): ppo_checkpoint(p) for _, p in models}
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise DriveILError(f"--out {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    results = out / "results.json"
    res: dict[str, Any] = json.loads(results.read_text()) if results.exists() else {}
    setup = {"episodes": args.episodes, "seed": args.seed, "preset": "fast"}
    if res and res.get("setup") != setup:
        raise DriveILError(f"{results} was written with {res.get('setup')}, not {setup}")
    res["setup"] = setup
    res.setdefault("rows", [])

    def save() -> None:
        tmp = results.with_suffix(".tmp")
        tmp.write_text(json.dumps(res, indent=1))
        tmp.replace(results)

    import torch

    from drive_il.algos.peers.common import round_policy
    from drive_il.experts import load_expert
    from drive_il.types import RandomPolicy

    torch.set_num_threads(1)
    refs = res.setdefault("references", {})
    for name, make in (("random", RandomPolicy), ("expert", lambda: load_expert("fast"))):
        if name not in refs:
            refs[name] = rollout(make(), args.episodes, args.seed)
            save()
            print(name, f"{refs[name]['return']:.2f}", flush=True)
    rows = {(r["model"], r["iteration"]): r for r in res["rows"]}
    for label, path in models:
        ckpt = ckpts[str(path)]
        demos = training_demos(ckpt)
        for index, kept in enumerate(ckpt["model"]["round_policies"]):
            r = {"iteration": kept["iteration"], "env_steps": kept["env_steps"]}
            policy = round_policy(ckpt["model"], index, f"{label}@{r['env_steps']}")
            row = rows.get((str(path), r["iteration"]))
            if row is None:
                measured = rollout(policy, args.episodes, args.seed)
                row = {"label": label, "model": str(path), **r, **measured}
                row["normalized"] = scored(row["returns"], refs)
                res["rows"].append(row)
                print(label, path.name, r["env_steps"], f"{row['normalized']:.3f}", flush=True)
            if demos is not None and "demo_agreement" not in row:
                row["demo_agreement"] = demo_agreement(policy, demos)
            save()
    (out / "table.md").write_text(table(res["rows"]))
    figure(res["rows"], out / "curve.png")
    print(table(res["rows"]))
    return 0


if __name__ == "__main__":
    sys.exit(exit_code(main, "ppo_curve"))
