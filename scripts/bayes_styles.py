"""Per-style reward posteriors (Bayesian IRL or REX models, one per expert style): 95 %
credible intervals per weight, and the cosine similarity of each posterior-mean direction with
every expert's weights (both as unit vectors on the model's scaled feature subset), so that each
style should be most similar to its own expert.

    nice python scripts/bayes_styles.py --model fast@s0=/tmp/m/birl-fast-s0.pt \\
        --model cautious=/tmp/m/birl-cautious.pt ... --out reports/bayes/styles.md

(a model's label is its style, the expert's name, optionally followed by ``@TAG``). A Bayesian
REX posterior over a T-REX embedding (``brex --feature-source trex``) has no weights on the
hand-crafted features to compare with the experts' and is refused.

Writes a Markdown file (``--out``) and prints it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from drive_il.algos.reward.posterior import (
    cosine,
    posterior_of_model,
    posterior_table,
    sphere_weights,
)
from drive_il.experts import load_spec
from drive_il.spaces import FEATURE_INDEX

EXPERTS = ("fast", "cautious", "right_lane", "middle_lane", "nasty")


def expert_weights(name: str, features: tuple[str, ...]) -> np.ndarray:
    """The expert's weights over REWARD_FEATURES; without ``right_lane`` among ``features``, its
    weight is folded into ``lane_middle`` (x 0.5) and ``lane_rightmost`` (x 1): on three lanes
    (the ``fast`` preset) ``right_lane = 0.5 lane_middle + lane_rightmost`` exactly."""
    w = np.asarray(load_spec(name).reward.weights, dtype=float).copy()
    if "right_lane" not in features and {"lane_middle", "lane_rightmost"} <= set(features):
        r = w[FEATURE_INDEX["right_lane"]]
        w[FEATURE_INDEX["lane_middle"]] += 0.5 * r
        w[FEATURE_INDEX["lane_rightmost"]] += r
        w[FEATURE_INDEX["right_lane"]] = 0.0
    return w


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", action="append", required=True, metavar="STYLE=PATH")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    models = dict(m.split("=", 1) for m in args.model)
    styles = list(dict.fromkeys([*(m.split("@")[0] for m in models), *EXPERTS]))
    lines: list[str] = []
    cos_rows = []
    for label, path in models.items():
        style = label.split("@")[0]
        post, kind = posterior_of_model(path)
        if post.embedding is not None:
            raise SystemExit(
                f"drive-il: error: {path}: a posterior over a T-REX embedding has no weights on "
                "the hand-crafted features to compare with the experts'"
            )
        mean = post.mean_direction()
        cos = {
            other: cosine(mean, sphere_weights(expert_weights(other, post.features),
                                               post.features, post.scales))
            for other in styles
        }  # fmt: skip
        best = max(cos, key=lambda o: cos[o])
        cos_rows.append((label, style, kind, cos, best))
        lines += [f"### {label} ({kind}, {len(post.samples)} samples, `{Path(path).name}`)", ""]
        own = sphere_weights(expert_weights(style, post.features), post.features, post.scales)
        lines += ["| feature | scale | posterior mean | 95 % credible | MAP | expert (unit) |",
                  "|---|---|---|---|---|---|"]  # fmt: skip
        for r, e in zip(posterior_table(post), own):
            lines.append(
                f"| {r['feature']} | {r['scale']:g} | {r['mean']:.3f} | "
                f"[{r['lo']:.3f}, {r['hi']:.3f}] | {r['map']:.3f} | {e:.3f} |"
            )
        lines.append("")
    head = ["| posterior of \\ expert | " + " | ".join(styles) + " | most similar | own? |",
            "|---" * (len(styles) + 3) + "|"]  # fmt: skip
    body = [
        f"| {lab} ({k}) | "
        + " | ".join(f"**{c[o]:.3f}**" if o == b else f"{c[o]:.3f}" for o in styles)
        + f" | {b} | {'yes' if b == s else 'no'} |"
        for lab, s, k, c, b in cos_rows
    ]
    hits = sum(b == s for _, s, _, _, b in cos_rows)
    text = "\n".join(
        ["## Cosine similarity of the posterior-mean direction with each expert's weights", ""]
        + head + body
        + ["", f"Own expert most similar: {hits} of {len(cos_rows)}.", ""]
        + ["## Per-style posteriors", ""] + lines
    )  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
