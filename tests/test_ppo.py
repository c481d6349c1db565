"""Single-step PPO (optim/ppo.py): feasibility, determinism, checkpoints, transfer, failures, convergence."""
import json
import math

import numpy as np
import pytest
import torch

from swimopt.optim.constraints import FeasibleSet, LinearConstraints
from swimopt.optim.ppo import PPO, PPOConfig, penalise_failures
from swimopt.solver.errors import ConfigError


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """Tiny tensors: one intra-op thread is fastest and avoids oversubscribing a shared machine."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


# ---- feasible sets and objectives ----------------------------------------------------------------------------
def box():
    return FeasibleSet(LinearConstraints.build(["x1", "x2"], bounds={"x1": (0, 1), "x2": (0, 1)}))


def triangle():
    return FeasibleSet(LinearConstraints.build(["A1", "A2"], rows=["0 <= A2 <= A1 <= 1"]))


def prism():
    """Like the paper's ref3 set: 0 <= A2 <= A1 <= 1, -2 pi <= phi2 <= 0 (6 vertices)."""
    return FeasibleSet(LinearConstraints.build(["A1", "A2", "phi2"], bounds={"phi2": ("-2*pi", 0)},
                                               rows=["0 <= A2 <= A1 <= 1"]))


def quadrant():
    """Unbounded: x1 >= 0, x2 >= x1 (rays only)."""
    return FeasibleSet(LinearConstraints.build(["x1", "x2"], rows=["x1 >= 0", "x2 - x1 >= 0"]),
                       require_full_dimension=True)


X_QUAD = np.array([0.3, 0.65])


def f_quad(x):  # concave, maximum 1 at X_QUAD inside [0, 1]^2
    return 1.0 - ((x[..., 0] - X_QUAD[0]) ** 2 + (x[..., 1] - X_QUAD[1]) ** 2)


def f_lin(x):  # maximum 2 at the vertex (1, 1) of the triangle
    return x[..., 0] + x[..., 1]


def f_prism(x):  # maximum 1 at A1 = A2 = 1, phi2 = -pi/2 (interior in phi2)
    return x[..., 0] * x[..., 1] * -np.sin(x[..., 2])


def run(opt, f, n):
    """n ask/tell rounds; returns the list of (candidates, stats)."""
    out = []
    for _ in range(n):
        x = opt.ask()
        out.append((x, opt.tell(x, [float(v) for v in f(x)])))
    return out


def test_stats_are_namespaced_plain_json():
    """Stats are plain JSON (None for skipped losses, lists for the mean design)."""
    opt = PPO(box(), PPOConfig(population=6), seed=0)
    (_, stats), = run(opt, f_quad, 1)
    assert json.loads(json.dumps(stats, allow_nan=False)) == stats
    for key in ("losses/policy_loss", "losses/entropy", "losses/approx_kl", "losses/clipfrac", "reward/mean",
                "reward/std", "reward/max", "reward/n_failed", "policy/log_std_mean", "policy/spread",
                "policy/alpha", "policy/mean", "iteration", "update/skipped"):
        assert key in stats
    assert stats["iteration"] == 1 and stats["update/skipped"] is False and len(stats["policy/mean"]) == 2


# ---- config --------------------------------------------------------------------------------------------------
def test_config_roundtrip_and_defaults():
    cfg = PPOConfig()
    assert cfg.population == 8 and cfg.hidden == (64, 64) and cfg.activation == "tanh" and cfg.clip == 0.2
    assert cfg.entropy_coef == 0.0 and cfg.normalize_advantage is True and cfg.spread_samples == 2048
    d = json.loads(json.dumps(cfg.to_dict()))
    assert PPOConfig.from_dict(d) == cfg
    custom = PPOConfig.from_dict({"population": 6, "hidden": [32], "learning_rate": 1e-3})
    assert custom.hidden == (32,) and custom.population == 6 and PPOConfig.from_dict(custom.to_dict()) == custom


@pytest.mark.parametrize("field, value", [
    ("population", 1), ("population", 2.5), ("hidden", [64, 0]), ("hidden", "64"), ("activation", "sigmoidish"),
    ("learning_rate", 0.0), ("learning_rate", float("nan")), ("epochs", 0), ("clip", 1.0), ("init_log_std", 50.0),
    ("entropy_coef", -0.1), ("max_grad_norm", 0.0), ("normalize_advantage", "yes"), ("spread_samples", 3),
    ("log_std_lr_scale", -1.0), ("target_kl", 0.0),
])
def test_config_validation_names_the_field(field, value):
    with pytest.raises(ConfigError) as err:
        PPOConfig(**{field: value})
    assert f"ppo.{field}" in str(err.value)
    with pytest.raises(ConfigError) as err:
        PPOConfig.from_dict({field: value}, field="study.optimizer")
    assert f"study.optimizer.{field}" in str(err.value)


def test_config_unknown_key():
    with pytest.raises(ConfigError, match="ppo.lr"):
        PPOConfig.from_dict({"lr": 1e-3})


# ---- sampling ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("make", [box, triangle, prism, quadrant])
def test_every_asked_candidate_is_feasible(make):
    fs = make()
    opt = PPO(fs, PPOConfig(population=8, init_log_std=1.0), seed=3)
    for x, stats in run(opt, lambda x: -np.abs(x).sum(-1), 5):
        assert x.shape == (8, fs.dim) and x.dtype == np.float64
        assert fs.contains(x).all(), fs.max_violation(x)
        assert fs.contains(np.array(stats["policy/mean"])[None])[0]
    assert fs.contains(opt.mean_design()[None])[0]


def test_initial_policy_is_near_the_vertex_centroid():
    fs = prism()
    opt = PPO(fs, seed=0)
    centroid = fs.vertices.mean(axis=0)
    assert np.all(np.abs(opt.mean_design() - centroid) <= 0.01 * fs.extent)
    assert opt.alpha() == 1.0 and opt.spread_history == [opt.spread()] and opt.spread() > 0.1


def test_same_seed_same_run_different_seed_different_run():
    a = run(PPO(prism(), PPOConfig(population=6), seed=11), f_prism, 5)
    b = run(PPO(prism(), PPOConfig(population=6), seed=11), f_prism, 5)
    c = run(PPO(prism(), PPOConfig(population=6), seed=12), f_prism, 5)
    for (xa, sa), (xb, sb) in zip(a, b):
        assert np.array_equal(xa, xb) and sa == sb
    assert not np.array_equal(a[0][0], c[0][0])
    assert a[-1][1]["policy/mean"] != c[-1][1]["policy/mean"]


def test_global_torch_rng_is_left_alone():
    before = torch.random.get_rng_state()
    run(PPO(box(), PPOConfig(population=4), seed=5), f_quad, 2)
    assert torch.equal(before, torch.random.get_rng_state())


# ---- checkpoints and transfer --------------------------------------------------------------------------------
def test_checkpoint_resume_is_bit_identical():
    cfg = PPOConfig(population=6)
    full = run(PPO(prism(), cfg, seed=4), f_prism, 9)

    first = PPO(prism(), cfg, seed=4)
    part = run(first, f_prism, 3)
    # checkpoint between ask() and tell(): the pending batch is part of the state
    x = first.ask()
    text = json.dumps(first.state_dict(), allow_nan=False)
    del first
    resumed = PPO(prism(), cfg, seed=99)  # the seed (and everything else) comes from the checkpoint
    resumed.load_state_dict(json.loads(text))
    assert np.array_equal(x, full[3][0])
    part.append((x, resumed.tell(x, [float(v) for v in f_prism(x)])))
    # and a checkpoint between rounds
    part += run(resumed, f_prism, 2)
    again = PPO(prism(), cfg, seed=0)
    again.load_state_dict(json.loads(json.dumps(resumed.state_dict())))
    part += run(again, f_prism, 3)

    assert len(part) == len(full)
    for (xa, sa), (xb, sb) in zip(full, part):
        assert np.array_equal(xa, xb) and sa == sb
    assert again.spread_history == PPO(prism(), cfg, seed=4).spread_history[:1] + [s["policy/spread"] for _, s in full]


def test_load_state_dict_rejects_a_different_config_or_set():
    opt = PPO(prism(), PPOConfig(population=6), seed=0)
    state = opt.state_dict()
    with pytest.raises(ValueError, match="config"):
        PPO(prism(), PPOConfig(population=8), seed=0).load_state_dict(state)
    with pytest.raises(ValueError, match="latent_dim"):
        PPO(box(), PPOConfig(population=6), seed=0).load_state_dict(state)


def test_actor_transfer_reproduces_the_mean_design():
    cfg = PPOConfig(population=6)
    source = PPO(prism(), cfg, seed=1)
    run(source, f_prism, 15)
    state = json.loads(json.dumps(source.actor_state()))
    target = PPO(prism(), PPOConfig(population=8, learning_rate=1e-3), seed=2)  # another fidelity's settings
    target.load_actor_state(state)
    assert np.array_equal(target.mean_design(), source.mean_design())
    assert torch.equal(target.actor.actor_logstd, source.actor.actor_logstd)
    assert target.alpha() == 1.0 and len(target.spread_history) == 1
    run(target, f_prism, 2)  # and it keeps learning from there
    with pytest.raises(ValueError, match="latent_dim"):
        PPO(box(), cfg, seed=0).load_actor_state(state)
    with pytest.raises(ValueError, match="hidden"):
        PPO(prism(), PPOConfig(hidden=(32, 32)), seed=0).load_actor_state(state)


# ---- failures and misuse -------------------------------------------------------------------------------------
def test_failure_rule():
    r, failed = penalise_failures([1.0, None, 3.0, float("nan"), 2.0, float("inf")])
    ok = np.array([1.0, 3.0, 2.0])
    assert failed.tolist() == [False, True, False, True, False, True]
    assert r[1] == r[3] == r[5] == pytest.approx(1.0 - ok.std())
    # scale- and offset-free: penalise(a r + b) = a penalise(r) + b
    r2, _ = penalise_failures([10.0 * v + 7.0 if v is not None else None for v in [1.0, None, 3.0, 2.0]])
    r1, _ = penalise_failures([1.0, None, 3.0, 2.0])
    assert np.allclose(r2, 10.0 * r1 + 7.0)
    # all successes equal: 10% of |r_min| below (1 below for r_min = 0)
    assert penalise_failures([5.0, 5.0, None])[0][2] == pytest.approx(4.5)
    assert penalise_failures([0.0, 0.0, None])[0][2] == -1.0
    with pytest.raises(ValueError, match=r"rewards\[1\]"):
        penalise_failures([1.0, "oops"])


@pytest.mark.parametrize("value", [0.5, 0.0, -3.0])
def test_one_success_among_failures_is_a_step_towards_it(value):
    """A fluid grid that cannot evaluate most of a handed-over policy's samples (its lattice Mach limit) leaves
    one success per batch at best: the policy must move towards it (its log-probability rises), not stand still."""
    opt = PPO(box(), PPOConfig(population=6), seed=0)
    run(opt, f_quad, 2)
    x = opt.ask()
    z = opt._pending["z"][3]
    before = float(opt.actor.distribution().log_prob(z).sum())
    stats = opt.tell(x, [None, float("nan"), None, value, None, None])
    assert stats["update/skipped"] is False and stats["reward/n_failed"] == 5
    assert float(opt.actor.distribution().log_prob(z).sum()) > before


def test_failed_evaluations_do_not_crash_and_follow_the_rule():
    opt = PPO(box(), PPOConfig(population=6), seed=0)
    x = opt.ask()
    rewards = [float(v) for v in f_quad(x)]
    rewards[1], rewards[4] = None, float("nan")
    stats = opt.tell(x, rewards)
    assert stats["reward/n_failed"] == 2 and stats["update/skipped"] is False
    ok = [rewards[i] for i in (0, 2, 3, 5)]
    assert stats["reward/mean"] == pytest.approx(np.mean(ok)) and stats["reward/max"] == max(ok)
    assert math.isfinite(stats["losses/policy_loss"])


@pytest.mark.parametrize("rewards", [[None] * 6, [float("nan")] * 6, [0.5] * 6])
def test_no_success_or_no_signal_skip_the_update_but_count(rewards):
    opt = PPO(box(), PPOConfig(population=6), seed=0)
    run(opt, f_quad, 2)
    before = (opt.mean_design(), opt.actor.actor_logstd.detach().clone(), opt.spread())
    x = opt.ask()
    stats = opt.tell(x, rewards)
    assert stats["update/skipped"] is True and stats["update/skip_reason"]
    assert stats["iteration"] == 3 and opt.iteration == 3 and len(opt.spread_history) == 4
    assert stats["losses/policy_loss"] is None
    assert np.array_equal(opt.mean_design(), before[0]) and torch.equal(opt.actor.actor_logstd, before[1])
    assert opt.spread() == before[2]
    json.dumps(stats, allow_nan=False)
    run(opt, f_quad, 1)  # and it goes on


def test_tell_with_wrong_candidates_raises():
    opt = PPO(box(), PPOConfig(population=6), seed=0)
    with pytest.raises(ValueError, match="ask"):
        opt.tell(np.zeros((6, 2)), [0.0] * 6)  # nothing asked yet
    x = opt.ask()
    for bad in (x + 1e-9, x[::-1], x[:5], x[:, :1], "not an array"):
        with pytest.raises(ValueError, match="last ask"):
            opt.tell(bad, [0.0] * 6)
    with pytest.raises(ValueError, match="6 candidates"):
        opt.tell(x, [0.0] * 5)
    y = opt.ask()  # a new ask replaces the pending batch
    with pytest.raises(ValueError, match="last ask"):
        opt.tell(x, [float(v) for v in f_quad(x)])
    opt.tell(y.tolist(), [float(v) for v in f_quad(y)])  # a list of the same values is fine
    with pytest.raises(ValueError, match="ask"):
        opt.tell(y, [float(v) for v in f_quad(y)])  # each batch is told once


# ---- convergence on analytic objectives ----------------------------------------------------------------------
def test_converges_to_an_interior_maximum_of_a_concave_quadratic():
    opt = PPO(box(), PPOConfig(population=8), seed=0)
    stats = run(opt, f_quad, 60)
    m = opt.mean_design()
    assert f_quad(m) >= 0.99 * 1.0 and np.linalg.norm(m - X_QUAD) < 0.05, m
    alphas = [s["policy/alpha"] for _, s in stats]
    assert min(alphas) < 0.3 and opt.alpha() == alphas[-1]


def test_converges_to_the_optimal_vertex_of_a_linear_objective():
    opt = PPO(triangle(), PPOConfig(population=6), seed=0)
    stats = run(opt, f_lin, 60)
    m = opt.mean_design()
    assert f_lin(m) >= 0.99 * 2.0 and np.allclose(m, [1.0, 1.0], atol=0.01), m
    assert min(s["policy/alpha"] for _, s in stats) < 0.3


def test_converges_on_a_ref3_like_prism_with_an_interior_phase_optimum():
    opt = PPO(prism(), PPOConfig(population=8), seed=0)
    stats = run(opt, f_prism, 180)
    m = opt.mean_design()
    assert f_prism(m) >= 0.99 * 1.0, m
    assert abs(m[2] + math.pi / 2) < 0.15 and -2 * math.pi < m[2] < 0
    alphas = [s["policy/alpha"] for _, s in stats]
    assert alphas[0] <= 1.0 and min(alphas) < 0.3
    assert len(opt.spread_history) == 181 and opt.alpha() == opt.spread() / max(opt.spread_history)
