"""Single-step PPO over a feasible polytope, with a pycma-like ask/tell interface.

The algorithm follows the paper's Sec. II.D.1 and Appendix A and is laid out like CleanRL's
`ppo_continuous_action.py` (configuration, network, rollout = `ask`, advantage and clipped surrogate update =
`tell`, namespaced metrics):

1. **Policy.** The state is constant (one step per episode), so the actor is an MLP fed the constant input
   `ones(1)`. Its output is the mean `mu` of a diagonal Gaussian over *latent* coefficients `z`
   (`feasible.latent_dim` of them); the log-std is a state-independent learned parameter, as in CleanRL. Layers
   get CleanRL's orthogonal init (gain sqrt(2), last layer 0.01), so the initial `mu` is close to 0 and the
   initial mean design `feasible.map(mu)` is close to the centroid of the vertices.
2. **Rollout** (`ask`). `population` latent vectors `z ~ N(mu, sigma)` are drawn with the instance's own
   `torch.Generator` and mapped to designs `x = feasible.map(z)` (Eq. 16-18); every candidate is feasible by
   construction. `z`, `x` and the old log-probabilities are remembered for `tell`.
3. **Reward and advantage** (`tell`). Eq. 15 without a critic: `A = r - mean(r)` over the batch. *Addition to
   Eq. 15:* with `normalize_advantage=True` (default) `A` is then divided by the batch standard deviation, which
   makes the update independent of the scale (and offset) of the objective.
4. **Update.** The clipped surrogate of Eq. A4, `ratio = exp(logp_new - logp_old)`,
   `L = -mean(min(ratio * A, clip(ratio, 1 - eps, 1 + eps) * A)) - entropy_coef * entropy`, minimised for
   `epochs` full-batch Adam steps with gradient-norm clipping.
5. **Spread and variance ratio** (Eq. 19). After every update the spread of the policy *in design space* is
   `sigma = sqrt(mean_k Var[x_k] / extent_k^2)`, estimated with common random numbers: a fixed set of
   `spread_samples` standard-normal latent draws, made once at construction from a separate generator, is pushed
   through the current policy and `feasible.map` (no evaluations, smooth in the policy parameters). The history
   starts with the initial policy's spread; `alpha_i = sigma_i / max(sigma_1..sigma_i)` starts at 1 and falls as
   the policy converges.

**Failed evaluations.** A reward that is `None` or not finite (nan, +-inf) marks a failed evaluation. Let
`r_min` and `s` be the minimum and the (population) standard deviation of the successful rewards of the batch.
Each failed candidate gets the penalty reward

    r_fail = r_min - delta,   delta = s            if s > 0
                              delta = 0.1 * |r_min| if s == 0 and r_min != 0
                              delta = 1            otherwise

i.e. "one batch standard deviation worse than the worst success". This is invariant to the scale and offset of
the objective whenever `s > 0`, never dominates the batch statistics the way a large fixed penalty would (which
would make all successes look alike after normalisation), and pushes the policy away from failing regions. In the
degenerate case `s == 0` only the ordering matters under the default advantage normalisation: one success among
failures is still a step towards it, which is how a policy handed to a fluid grid that cannot evaluate most of its
samples (the lattice Mach limit of a too violent gait) gets back to designs it can. If no candidate succeeded,
there is no information to learn from: no gradient step is taken (`"update/skipped"` is True with a reason), but
the iteration still counts and the spread history gets the (unchanged) spread. The same holds if all rewards of
the batch are equal (zero advantage everywhere; a step would only replay Adam momentum).

**Determinism.** Parameter init, sampling and the spread draws use generators derived from the explicit `seed`
(the global torch RNG is never touched), all in float64: same seed -> same run bit for bit; `state_dict()` ->
JSON -> `load_state_dict()` resumes a run exactly (also between `ask` and `tell`). No pickle anywhere.
"""
from __future__ import annotations

import base64
import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import torch
from torch import nn

from swimopt.solver.errors import ConfigError, check_int, check_known_keys, check_number

__all__ = ["PPOConfig", "PPO", "penalise_failures", "ACTIVATIONS", "STATE_FORMAT"]

DTYPE = torch.float64
ADAM_EPS = 1e-5  # CleanRL's Adam epsilon
STATE_FORMAT = "swimopt.ppo/2"
_STATE_FORMATS = ("swimopt.ppo/1", STATE_FORMAT)  # /1 stored arrays as nested lists; /2 as base64 little-endian bytes
ACTIVATIONS: dict[str, type[nn.Module]] = {
    "tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "gelu": nn.GELU, "silu": nn.SiLU,
}


# --------------------------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PPOConfig:
    """Hyperparameters of single-step PPO (validated on construction; errors name the field as `ppo.<field>`).

    Defaults are tuned for populations of 6-10 and budgets of ~100-200 updates (tests/test_ppo.py; 12 seeds each
    of a box, a triangle-vertex and a ref3-like prism problem all reach 1% of the optimum within 200 updates):

    - `learning_rate=2e-3`, `epochs=10`: with a constant input the MLP is an over-parameterised bias, so a fairly
      large Adam step with 10 full-batch epochs moves the mean quickly; the clip (0.2, CleanRL's) bounds the
      per-batch step of each sample's probability ratio.
    - `log_std_lr_scale=5` (an addition to CleanRL, which uses one rate): Adam moves each of the ~4000 MLP
      parameters by ~lr, so the mean moves tens of times faster than the latent_dim log-std parameters; a
      5x faster log-std rate lets the spread shrink in step with the mean (without it, the 1% accuracy on the
      prism needs far more than 200 updates; at 10-20x the spread sometimes collapses before the mean arrives).
    - `init_log_std=0` (latent sigma 1): the first candidates cover much of the polytope.
    - `entropy_coef=0`, `max_grad_norm=0.5`, `target_kl=None`: CleanRL's defaults (a KL stop of 0.02-0.05 made
      convergence slower and less reliable here).
    """

    population: int = 8
    hidden: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    learning_rate: float = 2e-3
    log_std_lr_scale: float = 5.0
    epochs: int = 10
    clip: float = 0.2
    init_log_std: float = 0.0
    entropy_coef: float = 0.0
    max_grad_norm: float = 0.5
    normalize_advantage: bool = True
    spread_samples: int = 2048
    target_kl: float | None = None

    def __post_init__(self) -> None:
        p = "ppo."
        if isinstance(self.hidden, (str, bytes)) or not isinstance(self.hidden, (tuple, list)):
            raise ConfigError(p + "hidden", self.hidden, "must be a list of layer widths")
        if len(self.hidden) > 8:
            raise ConfigError(p + "hidden", list(self.hidden), "must have at most 8 layers")
        widths = tuple(check_int(f"{p}hidden[{i}]", h, lo=1, hi=4096) for i, h in enumerate(self.hidden))
        object.__setattr__(self, "hidden", widths)
        if self.activation not in ACTIVATIONS:
            raise ConfigError(p + "activation", self.activation, f"must be one of {sorted(ACTIVATIONS)}")
        object.__setattr__(self, "population", check_int(p + "population", self.population, lo=2, hi=100_000))
        object.__setattr__(self, "learning_rate",
                           check_number(p + "learning_rate", self.learning_rate, lo=0.0, hi=1.0, lo_open=True))
        object.__setattr__(self, "log_std_lr_scale",
                           check_number(p + "log_std_lr_scale", self.log_std_lr_scale, lo=0.0, hi=1000.0))
        object.__setattr__(self, "epochs", check_int(p + "epochs", self.epochs, lo=1, hi=1000))
        object.__setattr__(self, "clip", check_number(p + "clip", self.clip, lo=0.0, hi=1.0, lo_open=True,
                                                      hi_open=True))
        object.__setattr__(self, "init_log_std", check_number(p + "init_log_std", self.init_log_std, lo=-10.0,
                                                              hi=3.0))
        object.__setattr__(self, "entropy_coef", check_number(p + "entropy_coef", self.entropy_coef, lo=0.0,
                                                              hi=10.0))
        object.__setattr__(self, "max_grad_norm", check_number(p + "max_grad_norm", self.max_grad_norm, lo=0.0,
                                                               hi=1e6, lo_open=True))
        if not isinstance(self.normalize_advantage, bool):
            raise ConfigError(p + "normalize_advantage", self.normalize_advantage, "must be true or false")
        if self.target_kl is not None:
            object.__setattr__(self, "target_kl", check_number(p + "target_kl", self.target_kl, lo=0.0, hi=100.0,
                                                               lo_open=True))
        object.__setattr__(self, "spread_samples", check_int(p + "spread_samples", self.spread_samples, lo=16,
                                                             hi=1_000_000))

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None, field: str = "ppo") -> "PPOConfig":
        """Build from a (JSON) dict; missing keys take defaults, unknown keys raise ConfigError under `field`."""
        if data is None:
            return cls()
        if not isinstance(data, dict):
            raise ConfigError(field, data, "must be an object of PPO settings")
        check_known_keys(field, data, (f.name for f in dataclasses.fields(cls)), "PPO setting")
        kwargs = dict(data)
        if isinstance(kwargs.get("hidden"), list):
            kwargs["hidden"] = tuple(kwargs["hidden"])
        try:
            return cls(**kwargs)
        except ConfigError as e:
            if field == "ppo":
                raise
            name = e.field[len("ppo."):] if e.field.startswith("ppo.") else e.field
            raise ConfigError(f"{field}.{name}", e.value, e.allowed) from None


# --------------------------------------------------------------------------------------------------------------
# Network (CleanRL's layer_init, with an explicit generator)
# --------------------------------------------------------------------------------------------------------------
def layer_init(layer: nn.Linear, generator: torch.Generator, std: float = math.sqrt(2.0),
               bias_const: float = 0.0) -> nn.Linear:
    nn.init.orthogonal_(layer.weight, std, generator=generator)
    nn.init.constant_(layer.bias, bias_const)
    return layer


def _linear(n_in: int, n_out: int) -> nn.Linear:
    # skip_init: no draw from the global RNG (layer_init re-initialises with our own generator).
    return torch.nn.utils.skip_init(nn.Linear, n_in, n_out, dtype=DTYPE)


class Actor(nn.Module):
    """Constant input -> MLP -> Gaussian mean over latent coefficients; state-independent log-std."""

    def __init__(self, latent_dim: int, hidden: tuple[int, ...], activation: str, init_log_std: float,
                 generator: torch.Generator):
        super().__init__()
        layers: list[nn.Module] = []
        n_in = 1
        for width in hidden:
            layers += [layer_init(_linear(n_in, width), generator), ACTIVATIONS[activation]()]
            n_in = width
        layers.append(layer_init(_linear(n_in, latent_dim), generator, std=0.01))
        self.actor_mean = nn.Sequential(*layers)
        self.actor_logstd = nn.Parameter(torch.full((latent_dim,), float(init_log_std), dtype=DTYPE))
        self.register_buffer("state", torch.ones(1, dtype=DTYPE), persistent=False)

    def forward(self) -> tuple[torch.Tensor, torch.Tensor]:
        return self.actor_mean(self.state), self.actor_logstd

    def distribution(self) -> torch.distributions.Normal:
        mu, log_std = self()
        return torch.distributions.Normal(mu, torch.exp(log_std))


# --------------------------------------------------------------------------------------------------------------
# Failure rule
# --------------------------------------------------------------------------------------------------------------
def penalise_failures(rewards: Sequence[Any]) -> tuple[np.ndarray, np.ndarray]:
    """Return (rewards with failures replaced by the penalty, boolean mask of failed entries).

    A failure is `None` or a non-finite number; see the module docstring for the penalty. With no success at all
    the filled rewards are all 0 (the caller skips the update anyway).
    """
    values = np.empty(len(rewards), dtype=np.float64)
    failed = np.zeros(len(rewards), dtype=bool)
    for i, r in enumerate(rewards):
        if r is None:
            failed[i] = True
            continue
        if isinstance(r, (np.ndarray, torch.Tensor)) and r.ndim == 0:
            r = r.item()
        if isinstance(r, (bool, np.bool_)) or not isinstance(r, (int, float, np.integer, np.floating)):
            raise ValueError(f"tell(): rewards[{i}] = {r!r}: must be a number, None or nan")
        values[i] = float(r)
        if not math.isfinite(values[i]):
            failed[i] = True
    ok = values[~failed]
    if ok.size == 0:
        values[:] = 0.0
        return values, failed
    r_min = float(ok.min())
    s = float(ok.std())
    delta = s if s > 0 else (0.1 * abs(r_min) if r_min != 0 else 1.0)
    values[failed] = r_min - delta
    return values, failed


# --------------------------------------------------------------------------------------------------------------
# Optimiser
# --------------------------------------------------------------------------------------------------------------
def _pack(t: torch.Tensor) -> dict[str, Any]:
    """A float64 tensor as JSON data, exactly: its shape and its little-endian bytes in base64 (a checkpoint is
    written after every update: nested lists of floats cost 100 times more to encode)."""
    a = np.ascontiguousarray(t.detach().numpy(), dtype="<f8")
    return {"shape": list(a.shape), "float64": base64.b64encode(a.tobytes()).decode("ascii")}


def _unpack(v: Any) -> torch.Tensor:
    if isinstance(v, dict):
        raw = np.frombuffer(base64.b64decode(v["float64"], validate=True), dtype="<f8")
        return torch.tensor(raw.reshape(v["shape"]), dtype=DTYPE)
    return torch.as_tensor(v, dtype=DTYPE)  # format /1


class PPO:
    """Single-step PPO with an ask/tell interface.

        opt = PPO(feasible, PPOConfig(population=8), seed=0)
        while opt.alpha() > 0.05:
            x = opt.ask()                      # (population, m), all feasible
            stats = opt.tell(x, [f(xi) for xi in x])
        best = opt.mean_design()

    `feasible` is an `optim.constraints.FeasibleSet` (`latent_dim`, `dim`, `spread(points)` and a differentiable
    float64 `map(z)`).
    """

    def __init__(self, feasible: Any, config: PPOConfig | None = None, seed: int = 0):
        # The actor is tiny (a batch of a few dozen, layers of 64): on more than one intra-op thread torch spends
        # more on synchronising its pool than on the work (3x slower jobs on a busy machine); one is enough.
        torch.set_num_threads(1)
        self.feasible = feasible
        self.config = config if config is not None else PPOConfig()
        if not isinstance(self.config, PPOConfig):
            raise ConfigError("ppo", self.config, "must be a PPOConfig")
        self.seed = check_int("ppo.seed", seed, lo=0, hi=2**63 - 1)
        self.latent_dim = int(feasible.latent_dim)
        self.dim = int(feasible.dim)
        if self.latent_dim < 1:
            raise ConfigError("ppo.latent_dim", self.latent_dim, "the feasible set has no latent coefficients")

        init_seed, sample_seed, spread_seed = (int(s) for s in
                                               np.random.SeedSequence(self.seed).generate_state(3, dtype=np.uint64))
        g_init = torch.Generator().manual_seed(init_seed)
        self.generator = torch.Generator().manual_seed(sample_seed)
        self._spread_eps = torch.randn((self.config.spread_samples, self.latent_dim),
                                       generator=torch.Generator().manual_seed(spread_seed), dtype=DTYPE)

        cfg = self.config
        self.actor = Actor(self.latent_dim, cfg.hidden, cfg.activation, cfg.init_log_std, g_init)
        self.optimizer = self._new_optimizer()
        self.iteration = 0
        self._pending: dict[str, torch.Tensor] | None = None
        self._spreads: list[float] = [self._measure_spread()]

    # ---- helpers ---------------------------------------------------------------------------------------------
    def _new_optimizer(self) -> torch.optim.Adam:
        lr = self.config.learning_rate
        groups = [{"params": list(self.actor.actor_mean.parameters())},
                  {"params": [self.actor.actor_logstd], "lr": lr * self.config.log_std_lr_scale}]
        return torch.optim.Adam(groups, lr=lr, eps=ADAM_EPS)

    def _optimizer_params(self) -> list[nn.Parameter]:
        return [p for group in self.optimizer.param_groups for p in group["params"]]

    def _map(self, z: torch.Tensor) -> torch.Tensor:
        x = self.feasible.map(z)
        if not isinstance(x, torch.Tensor):
            x = torch.as_tensor(np.asarray(x), dtype=DTYPE)
        return x.to(DTYPE)

    @torch.no_grad()
    def _measure_spread(self) -> float:
        mu, log_std = self.actor()
        return self.feasible.spread(self._map(mu + torch.exp(log_std) * self._spread_eps).numpy())

    @torch.no_grad()
    def centre_on(self, design: Any) -> None:
        """Start the policy at `design` (a point of the feasible set): the actor's output bias is shifted so that
        its mean maps onto it (`FeasibleSet.latent_of`); its spread stays a fresh policy's. Before any update."""
        mu, _ = self.actor()
        z = torch.as_tensor(self.feasible.latent_of(design, field="start_design"), dtype=DTYPE)
        self.actor.actor_mean[-1].bias += z - mu
        self._spreads = [self._measure_spread()]

    @property
    def population(self) -> int:
        return self.config.population

    # ---- rollout ---------------------------------------------------------------------------------------------
    @torch.no_grad()
    def ask(self) -> np.ndarray:
        """Sample `population` feasible candidates, shape (population, m). A second ask() before tell() replaces
        the pending batch."""
        dist = self.actor.distribution()
        eps = torch.randn((self.population, self.latent_dim), generator=self.generator, dtype=DTYPE)
        z = dist.loc + dist.scale * eps
        x = self._map(z)
        self._pending = {"z": z, "x": x, "logprob": dist.log_prob(z).sum(-1)}
        return x.numpy().copy()

    # ---- learning --------------------------------------------------------------------------------------------
    def tell(self, candidates: Any, rewards: Sequence[Any]) -> dict[str, Any]:
        """Update the policy from the rewards of the last ask()'s candidates; return namespaced stats."""
        if self._pending is None:
            raise ValueError("tell(): no pending candidates; call ask() first (each ask() batch is told once)")
        expected = self._pending["x"].numpy()
        try:
            arr = np.asarray(candidates, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("tell(): candidates must be the array returned by the last ask()") from None
        if arr.shape != expected.shape or not np.array_equal(arr, expected):
            raise ValueError(f"tell(): candidates (shape {arr.shape}) are not the array returned by the last ask() "
                             f"(shape {expected.shape}); tell the batch you were asked, unmodified and in order")
        if isinstance(rewards, (str, bytes)) or len(rewards) != self.population:
            n = len(rewards) if not isinstance(rewards, (str, bytes)) else rewards
            raise ValueError(f"tell(): got {n} rewards for {self.population} candidates")
        reward, failed = penalise_failures(rewards)
        cfg = self.config
        pending = self._pending
        self._pending = None
        self.iteration += 1

        ok = reward[~failed]
        stats: dict[str, Any] = {
            "iteration": self.iteration,
            "reward/mean": float(ok.mean()) if ok.size else None,
            "reward/std": float(ok.std()) if ok.size else None,
            "reward/max": float(ok.max()) if ok.size else None,
            "reward/min": float(ok.min()) if ok.size else None,
            "reward/n_failed": int(failed.sum()),
        }
        skip_reason = None
        if ok.size == 0:
            skip_reason = "no successful evaluation"
        elif float(reward.std()) == 0.0:
            skip_reason = "all rewards equal"

        # Advantage, Eq. 15 (no critic), optionally normalised (an addition to the paper).
        r = torch.as_tensor(reward, dtype=DTYPE)
        advantages = r - r.mean()
        if cfg.normalize_advantage and skip_reason is None:
            advantages = advantages / (advantages.std(unbiased=False) + 1e-12)

        pg_loss = entropy = approx_kl = clipfrac = loss = None
        n_epochs = 0
        if skip_reason is None:
            b_z, b_logprob = pending["z"], pending["logprob"]
            clipfracs = []
            for _ in range(cfg.epochs):
                dist = self.actor.distribution()
                newlogprob = dist.log_prob(b_z).sum(-1)
                ent = dist.entropy().sum(-1)
                logratio = newlogprob - b_logprob
                ratio = logratio.exp()
                with torch.no_grad():
                    kl = ((ratio - 1) - logratio).mean()
                    clipfracs.append(float(((ratio - 1.0).abs() > cfg.clip).double().mean()))
                # Clipped surrogate, Eq. A4
                pg_loss1 = -advantages * ratio
                pg_loss2 = -advantages * torch.clamp(ratio, 1 - cfg.clip, 1 + cfg.clip)
                pg = torch.max(pg_loss1, pg_loss2).mean()
                total = pg - cfg.entropy_coef * ent
                self.optimizer.zero_grad()
                total.backward()
                nn.utils.clip_grad_norm_(self.actor.parameters(), cfg.max_grad_norm)
                self.optimizer.step()
                pg_loss, entropy, approx_kl, loss = pg.item(), ent.item(), kl.item(), total.item()
                n_epochs += 1
                if cfg.target_kl is not None and approx_kl > cfg.target_kl:
                    break
            clipfrac = float(np.mean(clipfracs))

        self._spreads.append(self._measure_spread())
        with torch.no_grad():
            mu, log_std = self.actor()
            mean_design = self._map(mu)
            log_std_mean = float(log_std.mean())
        stats.update({
            "losses/loss": loss,
            "losses/policy_loss": pg_loss,
            "losses/entropy": entropy,
            "losses/approx_kl": approx_kl,
            "losses/clipfrac": clipfrac,
            "update/skipped": skip_reason is not None,
            "update/skip_reason": skip_reason,
            "update/epochs": n_epochs,
            "policy/log_std_mean": log_std_mean,
            "policy/spread": self._spreads[-1],
            "policy/alpha": self.alpha(),
            "policy/mean": mean_design.tolist(),
        })
        return stats

    # ---- policy summaries ------------------------------------------------------------------------------------
    @torch.no_grad()
    def mean_design(self) -> np.ndarray:
        """The deterministic design feasible.map(mu), shape (m,)."""
        mu, _ = self.actor()
        return self._map(mu).numpy().copy()

    def spread(self) -> float:
        """Current spread sigma of the policy in design space (after the last update)."""
        return self._spreads[-1]

    def alpha(self) -> float:
        """Variance ratio of Eq. 19: current spread over the largest spread so far (1 at the start)."""
        peak = max(self._spreads)
        return self._spreads[-1] / peak if peak > 0 else 0.0

    @property
    def spread_history(self) -> list[float]:
        """Spreads sigma_0 (initial policy), sigma_1, ... (one per tell())."""
        return list(self._spreads)

    # ---- checkpoints -----------------------------------------------------------------------------------------
    def actor_state(self) -> dict[str, Any]:
        """The actor's weights and log-std as JSON data (for transfer to another optimiser)."""
        return {
            "latent_dim": self.latent_dim,
            "hidden": list(self.config.hidden),
            "activation": self.config.activation,
            "params": {name: _pack(p) for name, p in self.actor.named_parameters()},
        }

    def load_actor_state(self, state: dict[str, Any]) -> None:
        """Copy actor weights and log-std from `actor_state()` (same latent_dim, hidden and activation).

        Adam's state is reset, a pending ask() is dropped and the spread history restarts at the loaded policy's
        spread (so alpha is 1 again); the sampling generator and iteration count are kept.
        """
        for key, mine in (("latent_dim", self.latent_dim), ("hidden", list(self.config.hidden)),
                          ("activation", self.config.activation)):
            theirs = state.get(key)
            if theirs != mine:
                raise ValueError(f"load_actor_state(): {key} = {theirs!r} does not match this optimiser's {mine!r}")
        self._load_params(state["params"])
        self.optimizer = self._new_optimizer()
        self._pending = None
        self._spreads = [self._measure_spread()]

    def _load_params(self, params: dict[str, Any]) -> None:
        own = dict(self.actor.named_parameters())
        if set(params) != set(own):
            raise ValueError(f"actor parameters {sorted(params)} do not match {sorted(own)}")
        values = {name: _unpack(params[name]) for name in own}
        for name, p in own.items():  # check everything before changing anything
            if values[name].shape != p.shape:
                raise ValueError(f"actor parameter {name}: shape {tuple(values[name].shape)}, expected {tuple(p.shape)}")
        with torch.no_grad():
            for name, p in own.items():
                p.copy_(values[name])

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume exactly, as plain JSON data (lists, numbers, strings, None)."""
        opt = self.optimizer.state_dict()
        adam = {str(k): {name: (float(v) if name == "step" else _pack(v)) for name, v in s.items()}
                for k, s in opt["state"].items()}
        pending = None
        if self._pending is not None:
            pending = {k: _pack(v) for k, v in self._pending.items()}
        return {
            "format": STATE_FORMAT,
            "config": self.config.to_dict(),
            "seed": self.seed,
            "latent_dim": self.latent_dim,
            "dim": self.dim,
            "iteration": self.iteration,
            "actor": self.actor_state(),
            "adam": adam,
            "generator": base64.b64encode(self.generator.get_state().numpy().tobytes()).decode("ascii"),
            "spread_history": list(self._spreads),
            "pending": pending,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a `state_dict()` (config and feasible set dimensions must match)."""
        if state.get("format") not in _STATE_FORMATS:
            raise ValueError(f"load_state_dict(): format {state.get('format')!r}, expected {STATE_FORMAT!r}")
        if PPOConfig.from_dict(state["config"]) != self.config:
            raise ValueError("load_state_dict(): the checkpoint's PPO config differs from this optimiser's")
        if (state["latent_dim"], state["dim"]) != (self.latent_dim, self.dim):
            raise ValueError(f"load_state_dict(): checkpoint has latent_dim={state['latent_dim']}, dim={state['dim']}"
                             f"; this feasible set has latent_dim={self.latent_dim}, dim={self.dim}")
        if int(state["seed"]) != self.seed:  # the spread draws derive from the seed
            self.seed = int(state["seed"])
            spread_seed = int(np.random.SeedSequence(self.seed).generate_state(3, dtype=np.uint64)[2])
            self._spread_eps = torch.randn((self.config.spread_samples, self.latent_dim),
                                           generator=torch.Generator().manual_seed(spread_seed), dtype=DTYPE)
        self._load_params(state["actor"]["params"])
        self.optimizer = self._new_optimizer()
        params = self._optimizer_params()
        adam_state = {}
        for k, s in state["adam"].items():
            p = params[int(k)]
            entry = {}
            for name, v in s.items():
                if name == "step":
                    entry[name] = torch.tensor(float(v), dtype=torch.float32)
                else:
                    entry[name] = _unpack(v).reshape(p.shape)
            adam_state[int(k)] = entry
        self.optimizer.load_state_dict({"state": adam_state,
                                        "param_groups": self.optimizer.state_dict()["param_groups"]})
        generator = state["generator"]
        if isinstance(generator, str):
            generator = np.frombuffer(base64.b64decode(generator, validate=True), dtype=np.uint8).copy()
        self.generator.set_state(torch.tensor(generator, dtype=torch.uint8))
        self.iteration = int(state["iteration"])
        self._spreads = [float(s) for s in state["spread_history"]]
        pending = state.get("pending")
        if pending is None:
            self._pending = None
        else:
            self._pending = {
                "z": _unpack(pending["z"]).reshape(self.population, self.latent_dim),
                "x": _unpack(pending["x"]).reshape(self.population, self.dim),
                "logprob": _unpack(pending["logprob"]).reshape(self.population),
            }
