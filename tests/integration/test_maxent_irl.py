"""MaxEnt IRL end to end on the tiny preset: rebuild grid MDPs, train, save, load, drive."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from drive_il.algos.base import Demos
from drive_il.algos.reward import maxent as M
from drive_il.algos.reward.maxent_grid import build_grid_demos
from drive_il.algos.reward.nets import learned_reward
from drive_il.algos.reward.soft_vi import lookahead_q_values
from drive_il.errors import DriveILError


@pytest.fixture(scope="module")
def demos(tiny_expert_episodes):
    return [e.trajectory for e in tiny_expert_episodes[:2]]


@pytest.fixture(scope="module")
def grid_demos(demos):
    return build_grid_demos(demos, "tiny")


def test_rebuilt_mdps_match_the_demonstrations(demos, grid_demos):
    n = sum(len(tr) for tr in demos)
    assert len(grid_demos) == n
    assert grid_demos.grid_shape == (3, 3, 10)
    np.testing.assert_array_equal(grid_demos.acts.numpy(), np.concatenate([t.acts for t in demos]))
    # Roots sit at time 0, and the demonstrated action is always in its own class.
    assert (grid_demos.root % grid_demos.grid_shape[2] == 0).all()
    cls = grid_demos.action_classes()
    assert cls[torch.arange(n), grid_demos.acts].all()
    # The last time cell is absorbing in every MDP.
    t_idx = torch.arange(grid_demos.next_state.shape[1]) % grid_demos.grid_shape[2]
    assert grid_demos.done[:, t_idx == 9].all()


def test_wrong_preset_is_detected(demos):
    with pytest.raises(DriveILError, match="diverged|ended"):
        build_grid_demos(demos[:1], "fast")


@pytest.fixture(scope="module")
def look_demos(demos):
    return build_grid_demos(demos, "tiny", lookahead=M.MaxEntConfig.fast().planner)


def test_training_lookahead_values_are_the_planners(demos, look_demos):
    """With the hard grid value and absorbing value 0, lookahead_q_values is the planner's own
    Q_look at every re-simulated state: training explains the actions with what the policy
    decides on."""
    from drive_il.envs import make_env
    from drive_il.planners.ttc_vi import TTCPlanner

    cfg = M.MaxEntConfig.fast()
    net = M.reward_model(dataclasses.replace(cfg, model="linear"))
    with torch.no_grad():
        net.net[0].weight.copy_(torch.linspace(-1.0, 1.0, net.net[0].weight.numel()).reshape(1, -1))
    planner = TTCPlanner(learned_reward(net), cfg.planner)
    env = make_env("tiny", obs_type="ttc")
    env.reset(seed=int(demos[0].seed))
    u = env.unwrapped
    look = look_demos.lookahead
    assert look is not None and look.phi.shape[1:3] == (5, cfg.planner.lookahead_steps)
    for t, a in enumerate(demos[0].acts):
        _, v_grid, _ = planner.grid_values(u)
        want = planner.q_values(u)
        got = lookahead_q_values(
            net.double(), look.select(torch.tensor([t])), torch.from_numpy(v_grid)[None], cfg.gamma
        )[0]
        net.float()
        np.testing.assert_allclose(got.detach().numpy(), want, rtol=1e-5, atol=1e-5)
        env.step(int(a))
    env.close()
    # equivalent actions share their representative's rollout
    same = look.rep == look.rep.gather(1, look_demos.acts[:, None])
    assert same[torch.arange(len(look_demos)), look_demos.acts].all()


def test_lookahead_likelihood_trains_and_needs_rollouts(grid_demos, look_demos):
    cfg = dataclasses.replace(M.MaxEntConfig.fast(), model="linear", lookahead_likelihood=True)
    res = M.fit(cfg, look_demos, seed=0)
    assert all(np.isfinite(res.history["log_lik"])) and max(res.history["log_lik"]) <= 0.0
    again = M.fit(cfg, look_demos, seed=0)
    assert again.history["log_lik"] == res.history["log_lik"]
    with pytest.raises(DriveILError, match="needs grid MDPs built with the policy's lookahead"):
        M.fit(cfg, grid_demos, seed=0)
    no_look = dataclasses.replace(cfg.planner, lookahead_steps=0)
    with pytest.raises(DriveILError, match="needs a planner with lookahead_steps >= 1"):
        M.fit(dataclasses.replace(cfg, planner=no_look), look_demos, seed=0)


@pytest.mark.parametrize("model", M.MODELS)
def test_train_save_load_drive(model, demos, grid_demos, tmp_path):
    from drive_il.eval import evaluate
    from drive_il.policies import load_policy

    cfg = dataclasses.replace(M.MaxEntConfig.fast(), model=model)
    res = M.train(cfg, Demos(tuple(demos), preset="tiny"), seed=0, grid=grid_demos)
    h = {k: [r[k] for r in res.records] for k in ("log_lik", "grad_norm")}
    assert len(h["log_lik"]) == cfg.epochs
    assert all(np.isfinite(h["log_lik"])) and all(np.isfinite(h["grad_norm"]))
    assert max(h["log_lik"]) <= 0.0
    assert res.policy.name == f"maxent-{model}" and res.algo == M.learner_name(cfg)
    path = res.save(tmp_path / f"{model}.pt")
    policy = load_policy(str(path))
    df = evaluate(policy, "tiny", episodes=1)
    assert len(df) == 1 and df["length"].iloc[0] >= 1


def test_cli_glue_with_a_dataset(demos, tmp_path):
    from drive_il.checkpoints import load_checkpoint
    from drive_il.cli import build_parser
    from drive_il.data import save_dataset

    ds = save_dataset(tmp_path / "demos", demos, {"preset": "tiny", "expert": "fast"})
    parser = build_parser()
    out = tmp_path / "m.pt"
    args = parser.parse_args(
        ["train", "maxent", "--demos", str(ds), "--model", "linear", "--epochs", "2",
         "--out", str(out), "--quiet"]
    )  # fmt: skip
    summary = args.func(args)
    assert out.is_file() and summary["preset"] == "tiny" and summary["reward_model"] == "linear"
    assert len(load_checkpoint(out)["records"]) == 2 and "collision" in summary["weights"]
    bad = parser.parse_args(
        ["train", "maxent", "--expert", "no-such-expert", "--episodes", "1", "--out", str(out),
         "--overwrite"]
    )  # fmt: skip
    with pytest.raises(DriveILError, match="unknown expert"):
        args.func(bad)
