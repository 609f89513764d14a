"""Bad-input probes: every command with each kind of bad input, through the console script.

    python scripts/probe_bad_input.py [--only SUBSTRING] [--json]

For each probe it prints the exit code, the time until the command gave up, and its one stderr
line; it fails (exit 1) if any probe does not give exit code 2 with exactly one stderr line
``drive-il: error: ...``, prints a traceback, or creates or changes a file. The test suite runs
the same table (``tests/integration/test_bad_input.py``); this script prints the timings.

Each probe runs in a fresh folder holding the fixtures below (a good dataset, a corrupt one, a
text file, models with a string config or NaN weights, broken expert files, an existing output
file), so "nothing already written is lost" is checked by comparing the folder before and after.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


@dataclasses.dataclass(frozen=True)
class Probe:
    """One bad input: the command's arguments and a word its error line must contain."""

    name: str
    args: tuple[str, ...]
    needle: str


BAD_TOML = {
    "string_reward.toml": 'planner = "ttc_vi_lookahead"\n[reward]\ncollision = "bad"\n',
    "params_scalar.toml": "planner_params = 5\n[reward]\ncollision = -5.0\n",
    "gamma_string.toml": '[planner_params]\ngamma = "x"\n[reward]\ncollision = -5.0\n',
    "steps_float.toml": "[planner_params]\nlookahead_steps = 1.5\n[reward]\ncollision = -5.0\n",
    "gamma_big.toml": "[planner_params]\ngamma = 5\n[reward]\ncollision = -5.0\n",
    "steps_negative.toml": "[planner_params]\nlookahead_steps = -3\n[reward]\ncollision = -5.0\n",
    "radius_negative.toml": "[planner_params]\nlookahead_radius = -10\n[reward]\nspeed = 1.0\n",
    "reward_nan.toml": "[reward]\ncollision = nan\n",
    "reward_inf.toml": "[reward]\nspeed = inf\n",
    "unknown_key.toml": "[reward]\nspeed = 1.0\n[behaviour]\ntemperature = 1\n",
    "unknown_feature.toml": "[reward]\nsped = 1.0\n",
    "no_reward.toml": 'name = "x"\n',
    "bad_syntax.toml": "[reward\nspeed = 1\n",
}
"""Broken expert files (written into the probe folder; the non-UTF-8 one is added below)."""


def offline(name: str, *options: str) -> tuple[str, ...]:
    """``drive-il train NAME`` of an offline learner on the good dataset, with ``options``."""
    return ("train", name, "--logged", "demos", "--out", "m.pt", *options)


def probes() -> list[Probe]:
    """The table: (name, arguments, a word of the expected error)."""
    tiny = ("--preset", "tiny")
    m_pt = ("--out", "m.pt")
    rows = [
        # eval
        Probe("eval seed in training band", ("eval", "random", "--seed", "0", *tiny), "training"),
        Probe("eval huge episode count", ("eval", "random", "--episodes", "10000000"), "episodes"),
        Probe("eval zero episodes", ("eval", "random", "--episodes", "0"), "episodes"),
        Probe("eval NaN temperature", ("eval", "expert:fast@nan", *tiny), "temperature"),
        Probe("eval unknown rung", ("eval", "rung:ladder-fast/nope", *tiny), "has no rung 'nope'"),
        Probe(
            "log unknown rung",
            ("log", "--logger", "rung:ladder-fast/nope=1", "--out", "log", *tiny),
            "has no rung 'nope'",
        ),
        Probe("eval negative temperature", ("eval", "expert:fast@-1", *tiny), "temperature"),
        Probe("eval infinite temperature", ("eval", "expert:fast@inf", *tiny), "temperature"),
        Probe("eval epsilon above 1", ("eval", "expert:fast+eps=1.5", *tiny), "epsilon"),
        Probe("eval unknown expert", ("eval", "expert:nobody", *tiny), "unknown expert"),
        Probe("eval unknown preset", ("eval", "random", "--preset", "huge"), "unknown preset"),
        Probe("eval unknown policy", ("eval", "no/such/model.pt", *tiny), "unknown policy"),
        Probe("eval empty greedy", ("eval", "greedy:", *tiny), "empty policy"),
        Probe("eval text file as model", ("eval", "notes.txt", *tiny), "not a drive-il model"),
        Probe("eval model with string config", ("eval", "string-config.pt", *tiny), "model"),
        Probe("eval model with NaN weights", ("eval", "nan-weights.pt", *tiny), "not finite"),
        Probe("eval folder as model", ("eval", "demos", *tiny), "folder"),
        Probe("eval csv exists", ("eval", "random", *tiny, "--csv", "existing.csv"), "exists"),
        Probe("eval csv folder missing", ("eval", "random", *tiny, "--csv", "no/x.csv"), "folder"),
        Probe("eval workers 0", ("eval", "random", *tiny, "--workers", "0"), "workers"),
        Probe("eval workers negative", ("eval", "random", *tiny, "--workers", "-2"), "workers"),
        # video
        Probe("video exists", ("video", "random", *tiny, "--out", "existing.mp4"), "exists"),
        Probe("video extension", ("video", "random", *tiny, "--out", "clip.gif"), "extension"),
        Probe(
            "video seed in training band",
            ("video", "random", "--seed", "3", "--out", "v.mp4"),
            "training",
        ),
        # collect
        Probe("collect negative seed", ("collect", *tiny, "--seed", "-5", "--out", "d"), "seed"),
        Probe(
            "collect seed in evaluation band",
            ("collect", *tiny, "--seed", "1000000", "--out", "d"),
            "evaluation",
        ),
        Probe(
            "collect NaN temperature",
            ("collect", *tiny, "--temperature", "nan", "--out", "d"),
            "temperature",
        ),
        Probe(
            "collect negative temperature",
            ("collect", *tiny, "--temperature", "-1", "--out", "d"),
            "temperature",
        ),
        Probe("collect out unwritable", ("collect", *tiny, "--out", "/proc/x"), "cannot write"),
        Probe("collect out exists", ("collect", *tiny, "--out", "demos"), "exists"),
        Probe("collect out is an HDF5 name", ("collect", *tiny, "--out", "d.hdf5"), "folder"),
        Probe("collect workers 0", ("collect", *tiny, "--workers", "0", "--out", "d"), "workers"),
        # train bc (the learner contract's shared options)
        Probe(
            "train bc lr NaN",
            ("train", "bc", "--demos", "demos", "--lr", "nan", "--out", "m.pt"),
            "finite",
        ),
        Probe(
            "train bc val fraction 2",
            ("train", "bc", "--demos", "demos", "--val-fraction", "2", "--out", "m.pt"),
            "val_fraction",
        ),
        Probe(
            "train bc hidden sizes abc",
            ("train", "bc", "--demos", "demos", "--hidden-sizes", "abc", "--out", "m.pt"),
            "integer",
        ),
        Probe(
            "train bc out unwritable",
            ("train", "bc", "--demos", "demos", "--out", "/proc/m.pt"),
            "cannot write",
        ),
        Probe(
            "train bc out exists",
            ("train", "bc", "--demos", "demos", "--out", "existing.pt"),
            "exists",
        ),
        Probe(
            "train bc episodes beyond dataset",
            ("train", "bc", "--demos", "demos", "--episodes", "5", "--out", "m.pt"),
            "holds only",
        ),
        Probe(
            "train bc corrupt dataset",
            ("train", "bc", "--demos", "corrupt", "--out", "m.pt"),
            "corrupt",
        ),
        Probe(
            "train bc missing dataset",
            ("train", "bc", "--demos", "nowhere", "--out", "m.pt"),
            "no dataset",
        ),
        Probe("train bc no source", ("train", "bc", "--out", "m.pt"), "--demos"),
        Probe(
            "train bc seed out of range",
            ("train", "bc", "--demos", "demos", "--seed", "1000000", "--out", "m.pt"),
            "training seed",
        ),
        Probe(
            "train bc expert without episodes",
            ("train", "bc", "--expert", "fast", "--out", "m.pt"),
            "--episodes",
        ),
        Probe(
            "train bc unknown option",
            ("train", "bc", "--demos", "demos", "--nope", "1", "--out", "m.pt"),
            "unrecognized",
        ),
        # a learner's defining field is not an option (train airl always trains AIRL)
        Probe(
            "train airl as gail",
            ("train", "airl", "--demos", "demos", "--out", "m.pt", "--variant", "gail"),
            "unrecognized arguments",
        ),
        # GAIL / AIRL: the generator, its budget, and a discriminator batch of demonstrations
        Probe(
            "train gail unknown generator",
            ("train", "gail", "--demos", "demos", "--out", "m.pt", "--generator", "mcts"),
            "unknown generator 'mcts'",
        ),
        Probe(
            "train airl env-step budget 0",
            ("train", "airl", "--demos", "demos", "--out", "m.pt", "--env-step-budget", "0"),
            "env_step_budget must be >= 1",
        ),
        Probe(
            "train gail ppo budget below one rollout",
            (
                "train",
                "gail",
                "--demos",
                "demos",
                "--out",
                "m.pt",
                "--generator",
                "ppo",
                "--env-step-budget",
                "1000",
            ),
            "one PPO rollout",
        ),  # fmt: skip
        Probe(
            "train gail demonstrations below one batch",
            ("train", "gail", "--demos", "demos", "--out", "m.pt"),
            "at least batch_size=128 demonstrated transitions",
        ),
        Probe(
            "train airl ppo demonstrations below one batch",
            ("train", "airl", "--demos", "demos", "--out", "m.pt", "--generator", "ppo"),
            "at least ppo_disc_batch_size=128 demonstrated transitions",
        ),
        Probe(
            "train gail ppo demonstrations below one batch",
            ("train", "gail", "--demos", "demos", "--out", "m.pt", "--generator", "ppo"),
            "at least ppo_disc_batch_size=256 demonstrated transitions",
        ),
        Probe(
            "train maxent-linear as deep",
            ("train", "maxent-linear", "--demos", "demos", "--out", "m.pt", "--model", "deep"),
            "unrecognized arguments",
        ),
        # offline learners on a log
        Probe("train cql negative weight", offline("cql", "--alpha", "-1"), "alpha"),
        Probe("train cql NaN weight", offline("cql", "--alpha", "nan"), "alpha"),
        Probe("train cql infinite weight", offline("cql", "--alpha", "inf"), "alpha"),
        Probe("train filtered-bc share 0", offline("filtered-bc", "--share", "0"), "share"),
        Probe("train filtered-bc share > 1", offline("filtered-bc", "--share", "1.5"), "share"),
        Probe("train bcq tau > 1", offline("bcq", "--tau", "2"), "tau"),
        Probe("train fqi gamma 1", offline("fqi", "--gamma", "1"), "gamma"),
        Probe(
            "train fqi log without rewards",
            ("train", "fqi", "--logged", "norewards", "--out", "m.pt"),
            "reward",
        ),
        Probe(
            "train filtered-bc log without rewards",
            ("train", "filtered-bc", "--logged", "norewards", "--out", "m.pt"),
            "reward",
        ),
        Probe(
            "train cql empty log",
            ("train", "cql", "--logged", "emptylog", "--out", "m.pt"),
            "empty",
        ),
        Probe("train bcq no log", ("train", "bcq", "--out", "m.pt"), "--logged"),
        Probe("train d3rlpy-bcq tau 0", offline("d3rlpy-bcq", "--tau", "0"), "tau"),
        Probe("train d3rlpy-cql negative weight", offline("d3rlpy-cql", "--alpha", "-1"), "alpha"),
        Probe(
            "train d3rlpy-cql steps not a multiple of checkpoints",
            offline("d3rlpy-cql", "--steps", "55", "--checkpoint-every", "50"),
            "multiple",
        ),
        Probe("train d3rlpy-cql squared loss", offline("d3rlpy-cql", "--no-huber"), "huber"),
        Probe(
            "train d3rlpy-bcq log without rewards",
            ("train", "d3rlpy-bcq", "--logged", "norewards", "--out", "m.pt"),
            "reward",
        ),
        # report
        Probe("report of a missing folder", ("report", "no-such-folder"), "not a folder"),
        Probe("report of a folder without runs", ("report", "demos"), "no bench runs"),
        Probe("tracks report without --out", ("report", "demos", "corrupt"), "--out"),
        Probe(
            "tracks report of one folder twice",
            ("report", "demos", "demos/", "--out", "t"),
            "twice",
        ),
        Probe(
            "tracks report of folders without runs",
            ("report", "demos", "corrupt", "--out", "t"),
            "no bench runs",
        ),
        Probe(
            "tracks report onto a file",
            ("report", "demos", "corrupt", "--out", "existing.csv", "--overwrite"),
            "is a file",
        ),
        # log with several loggers, ope bounds
        Probe(
            "log shares do not sum to 1",
            ("log", *tiny, "--logger", "random=0.5", "--logger", "expert:fast=0.4", "--out", "d"),
            "sum to 1",
        ),
        Probe(
            "log negative share",
            ("log", *tiny, "--logger", "random=-0.5", "--logger", "expert:fast=1", "--out", "d"),
            "must be in (0, 1]",
        ),
        Probe("log share not a number", ("log", *tiny, "--logger", "random=x", "--out", "d"), "x"),
        Probe(
            "log loggers and temperature",
            ("log", *tiny, "--logger", "random=1", "--temperature", "0.1", "--out", "d"),
            "not both",
        ),
        Probe(
            "ope delta 0",
            ("ope", "--logged", "demos", "--policy", "random", "--delta", "0"),
            "(0, 1)",
        ),  # fmt: skip
        Probe(
            "ope delta 1",
            ("ope", "--logged", "demos", "--policy", "random", "--delta", "1"),
            "(0, 1)",
        ),  # fmt: skip
        # Bayesian IRL's uses
        Probe(
            "train birl-active negative demo prefix",
            ("train", "birl-active", "--demos", "demos", "--demo-prefix", "-1", "--out", "m.pt"),
            "demo_prefix",
        ),
        Probe(
            "train birl-sufficient unknown reference",
            ("train", "birl-sufficient", "--demos", "demos", "--reference", "x", "--out", "m.pt"),
            "--reference",
        ),
        Probe(
            "train birl-sufficient zero reference samples",
            ("train", "birl-sufficient", "--demos", "demos", "--reference-samples", "0", *m_pt),
            "reference_samples",
        ),
        # the ranking learners and their ladders
        *_ranking_probes(),
        *_brex_embedding_probes(),
        # bench
        Probe("bench out is a file", ("bench", "--out", "existing.csv"), "is a file"),
        Probe("bench out unwritable", ("bench", "--out", "/proc/x"), "cannot write"),
        Probe(
            "bench seed beyond training band",
            ("bench", "--seeds", "1000000", "--out", "b"),
            "training seeds",
        ),
        Probe(
            "bench unknown learner",
            ("bench", "--learners", "nope", "--out", "b"),
            "unknown learner",
        ),
        Probe("bench workers 0", ("bench", "--workers", "0", "--out", "b"), "workers"),
        Probe(
            "bench huge eval episodes",
            ("bench", "--eval-episodes", "10000000", "--out", "b"),
            "eval episodes",
        ),
    ]
    for name in sorted(BAD_TOML) + ["not_utf8.toml"]:
        rows.append(Probe(f"expert file {name}", ("eval", f"expert:{name}", *tiny), name))
    return rows


def _ranking_probes() -> list[Probe]:
    """T-REX, D-REX and MWAL options and rankings; ladders of demonstrators."""
    trex = ("train", "trex", "--demos", "demos", "--out", "m.pt")
    rows = [
        ("ranking names an unknown trajectory", ("--ranking", "0<5"), "unknown trajectories"),
        ("ranking with a cycle", ("--ranking", "0<1<0"), "cycle"),
        ("ranking with a tie", ("--ranking", "0<0"), "ties"),
        (
            "snippet longer than every trajectory",
            ("--ranking", "0<1", "--snippet-length", "50"),
            "longer than every trajectory",
        ),
        ("one demonstration", ("--episodes", "1"), "at least 2"),
        ("flip share 0.7", ("--flip-share", "0.7"), "flip_share"),
        ("flip share NaN", ("--flip-share", "nan"), "flip"),
        ("ensemble 0", ("--ensemble", "0"), "ensemble"),
        ("unknown labels", ("--labels", "votes"), "labels"),
        ("demonstrations of equal return", (), "same return"),
    ]
    out = [Probe(f"train trex {name}", (*trex, *extra), needle) for name, extra, needle in rows]
    out += [
        Probe(
            "train drex noise level 1.5",
            ("train", "drex", "--demos", "demos", "--noise-levels", "1.5", "--out", "m.pt"),
            "noise levels",
        ),
        Probe(
            "train drex labels from returns",
            ("train", "drex", "--demos", "demos", "--trex-labels", "returns", "--out", "m.pt"),
            "labels",
        ),
        Probe(
            "train mwal signs without collision",
            ("train", "mwal", "--demos", "demos", "--signs", "speed=1", "--out", "m.pt"),
            "collision",
        ),
        *(
            Probe(
                f"train preferences {name}",
                ("train", "preferences", *extra, "--out", "m.pt"),
                needle,
            )  # fmt: skip
            for name, extra, needle in (
                ("rationality 0", ("--rationality", "0"), "rationality"),
                ("rationality inf", ("--rationality", "inf"), "rationality"),
                ("label noise 0.6", ("--label-noise", "0.6"), "label_noise"),
                ("fewer queries than rounds", ("--queries", "2", "--rounds", "3"), "queries"),
                ("unknown selection", ("--selection", "best"), "selection"),
                ("unknown after-crash", ("--after-crash", "skip"), "after-crash"),
            )
        ),
        *(
            Probe(
                f"train imitation-preferences {name}",
                ("train", "imitation-preferences", "--demos", "demos", *extra, "--out", "m.pt"),
                needle,
            )  # fmt: skip
            for name, extra, needle in (
                ("one comparison", ("--comparisons", "1"), "comparisons"),
                ("fragment longer than every trajectory", ("--fragment-length", "50"), "longer"),
                ("gatherer temperature 0", ("--gatherer-temperature", "0"), "temperature"),
            )
        ),
        Probe(
            "collect unknown ladder",
            ("collect", "--expert", "ladder-nope", "--episodes", "2", "--out", "d"),
            "unknown ladder",
        ),
        Probe(
            "collect ladder with one rung",
            ("collect", "--expert", "ladder-broken.toml", "--episodes", "2", "--out", "d"),
            "at least two",
        ),
    ]
    return out


def _brex_embedding_probes() -> list[Probe]:
    """Bayesian REX on a T-REX network's embedding: the model it reads (``--trex-model``)."""
    brex = ("train", "brex", "--expert", "fast", "--episodes", "1", "--preset", "tiny")
    trex = ("--feature-source", "trex", "--trex-model")
    rows = [
        ("without a T-REX model", ("--feature-source", "trex"), "needs trex_model"),
        ("missing T-REX model", (*trex, "nowhere.pt"), "not found"),
        ("text file as T-REX model", (*trex, "notes.txt"), "not a drive-il model"),
        ("BC model as T-REX model", (*trex, "bc-model.pt"), "not a T-REX model"),
        ("linear T-REX model", (*trex, "trex-linear.pt"), "without hidden layers"),
        ("T-REX member out of range", (*trex, "trex-deep.pt", "--trex-member", "2"), "range"),
        ("T-REX model for the hand features", ("--trex-model", "trex-deep.pt"), "feature_source"),
        (
            "hand features for the T-REX source",
            (*trex, "trex-deep.pt", "--features", "collision,speed"),
            "feature_source hand",
        ),
    ]
    return [
        Probe(f"train brex {name}", (*brex, *extra, "--out", "m.pt"), needle)
        for name, extra, needle in rows
    ]


def make_fixtures(folder: Path) -> None:
    """The files the probes refer to (see the module docstring)."""
    from drive_il.data import save_dataset
    from drive_il.spaces import N_ACTIONS, N_FEATURES, OBS_DIM
    from drive_il.types import Trajectory

    rng = np.random.default_rng(0)
    trajs = [
        Trajectory(
            obs=rng.uniform(-1, 1, (4, OBS_DIM)).astype(np.float32),
            acts=np.array([1, 3, 1]),
            rews=np.ones(3),
            features=np.zeros((3, N_FEATURES)),
            behavior_probs=np.eye(N_ACTIONS)[[1, 3, 1]],
            terminated=False,
            truncated=True,
            seed=i,
        )
        for i in range(2)
    ]
    save_dataset(folder / "demos", trajs, {"preset": "tiny", "obs_type": "features"})
    unrewarded = [dataclasses.replace(tr, rews=np.full(len(tr), np.nan)) for tr in trajs]
    save_dataset(folder / "norewards", unrewarded, {"preset": "tiny", "obs_type": "features"})
    shutil.copytree(folder / "demos", folder / "emptylog")
    meta_file = folder / "emptylog" / "data" / "metadata.json"
    meta_file.write_text(
        meta_file.read_text().replace('"total_episodes": 2', '"total_episodes": 0')
    )
    shutil.copytree(folder / "demos", folder / "corrupt")
    (folder / "corrupt" / "data" / "main_data.hdf5").write_bytes(b"not hdf5")
    (folder / "notes.txt").write_text("not a model\n")
    (folder / "existing.csv").write_text("a,b\n1,2\n")
    (folder / "existing.mp4").write_bytes(b"\x00" * 16)
    (folder / "existing.pt").write_bytes(b"PK\x03\x04 old model")
    for name, text in BAD_TOML.items():
        (folder / name).write_text(text)
    (folder / "not_utf8.toml").write_bytes(b"[reward]\nspeed = 1.0 # \xff\xfe\n")
    (folder / "ladder-broken.toml").write_text('[[rung]]\nname = "a"\nexpert = "fast"\n')
    _bad_models(folder, trajs)


def _bad_models(folder: Path, trajs: list) -> None:
    import torch

    from drive_il.algos.base import Demos
    from drive_il.algos.cloning import bc

    res = bc.train(bc.BCConfig.fast(), Demos(tuple(trajs), preset="tiny"), seed=0)
    path = res.save(folder / "good.pt")
    ckpt = torch.load(path, weights_only=True)
    ckpt["model"]["config"] = "a string"
    torch.save(ckpt, folder / "string-config.pt")
    ckpt = torch.load(path, weights_only=True)
    first = next(iter(ckpt["model"]["state_dict"]))
    ckpt["model"]["state_dict"][first] = torch.full_like(
        ckpt["model"]["state_dict"][first], float("nan")
    )
    torch.save(ckpt, folder / "nan-weights.pt")
    shutil.copy(folder / "good.pt", folder / "bc-model.pt")
    (folder / "good.pt").unlink()
    _trex_models(folder)


def _trex_models(folder: Path) -> None:
    """Two saved T-REX models without training: ``trex-linear.pt`` (no hidden layers) and
    ``trex-deep.pt`` (two members with one hidden layer of 4 units)."""
    from drive_il.algos.reward.model import LearnedReward, mean_reward, reward_state
    from drive_il.checkpoints import save_checkpoint
    from drive_il.spaces import N_FEATURES

    rng = np.random.default_rng(1)
    for name, widths in (("trex-linear.pt", [1]), ("trex-deep.pt", [4, 1])):
        members = []
        for _ in range(2):
            layers, d = [], N_FEATURES
            for h in widths:
                layers.append((rng.normal(size=(d, h)), rng.normal(size=h)))
                d = h
            members.append(LearnedReward(np.zeros(N_FEATURES), np.ones(N_FEATURES), 0.0, layers))
        model = {
            "reward": reward_state(mean_reward(members)),
            "members": [reward_state(m) for m in members],
        }
        save_checkpoint(folder / name, "trex", {"config": {}, "model": model})


def snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    """Every file and folder below ``folder`` with its size and modification time."""
    out = {}
    for p in sorted(folder.rglob("*")):
        st = p.lstat()
        out[str(p.relative_to(folder))] = (st.st_size if p.is_file() else -1, st.st_mtime_ns)
    return out


def command() -> list[str]:
    """The console script if installed, else ``python -m drive_il``."""
    exe = shutil.which("drive-il")
    return [exe] if exe else [sys.executable, "-m", "drive_il"]


@dataclasses.dataclass
class Outcome:
    probe: Probe
    code: int
    seconds: float
    stderr: str
    changed: list[str]

    @property
    def problems(self) -> list[str]:
        lines = self.stderr.strip().splitlines()
        out = []
        if self.code != 2:
            out.append(f"exit code {self.code}")
        if "Traceback" in self.stderr:
            out.append("traceback")
        if len(lines) != 1 or not lines[0].startswith("drive-il: error: "):
            out.append(f"{len(lines)} stderr lines")
        elif self.probe.needle.lower() not in lines[0].lower():
            out.append(f"error line lacks {self.probe.needle!r}")
        if self.changed:
            out.append(f"files changed: {self.changed}")
        return out


def run_probe(probe: Probe, fixtures: Path, work: Path) -> Outcome:
    """Run one probe in a fresh copy of the fixtures."""
    if work.exists():
        shutil.rmtree(work)
    shutil.copytree(fixtures, work)
    before = snapshot(work)
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    t0 = time.perf_counter()
    p = subprocess.run(
        [*command(), *probe.args], cwd=work, capture_output=True, text=True, timeout=600, env=env
    )
    seconds = time.perf_counter() - t0
    after = snapshot(work)
    changed = sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))
    return Outcome(probe, p.returncode, seconds, p.stderr, changed)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="", help="run the probes whose name contains this")
    ap.add_argument("--json", action="store_true", help="one JSON object per probe")
    args = ap.parse_args(argv)
    table = [p for p in probes() if args.only in p.name]
    bad = 0
    with tempfile.TemporaryDirectory() as tmp:
        fixtures = Path(tmp) / "fixtures"
        fixtures.mkdir()
        make_fixtures(fixtures)
        for probe in table:
            o = run_probe(probe, fixtures, Path(tmp) / "work")
            first = (o.stderr.strip().splitlines() or [""])[0]
            bad += bool(o.problems)
            if args.json:
                print(
                    json.dumps(
                        {
                            "probe": probe.name,
                            "code": o.code,
                            "seconds": o.seconds,
                            "stderr": first,
                            "problems": o.problems,
                        }
                    )
                )
            else:
                flag = "FAIL " + "; ".join(o.problems) if o.problems else "ok"
                print(f"{o.seconds:6.2f} s  {o.code}  {probe.name:<40} {flag}  | {first[:120]}")
    slow = "" if args.json else f"; {len(table)} probes"
    print(f"{bad} of {len(table)} probes failed{slow}", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
