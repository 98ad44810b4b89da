"""The PyTorch peer of `a3_jax.commit`: the same decision, the same transformer, the same weights.

What a PyTorch user would write, structured like the authors' released code: one observation
encoding shared by K samples drawn as one batch, the 2H verification queries as one batch, the
per-step checks and the selection in eager tensor code. `TorchActionExpert` mirrors
`a3_jax.models.ActionExpert` layer by layer; `state_dict_from_flax` converts its Flax parameters;
`make_decision` is A³'s default decision (DESIGN §4; the options `supported` lists) on injected
noises, so that `check` can compare it with `a3_jax.commit` on the noises that commit draws from
its key (`decision_noises`): identical horizons and draft indices, close actions.

    PYTHONPATH=. python benchmarks/torch_reference.py check                     # equality only
    PYTHONPATH=. python benchmarks/torch_reference.py time --out benchmarks/results/perf_torch_cpu

`time` measures, per H, the median latency of a3_jax's jitted `commit` and plain sample, and of
the PyTorch decision eager, under `torch.compile`, and (on a GPU) replayed from a CUDA graph.
PyTorch is a benchmark dependency only (`pip install torch==2.13.0`), never one of a3_jax's.
"""

import argparse
import json
import os
import math
import statistics
import time
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

import a3_jax
from a3_jax import A3Config, models
from a3_jax.cluster import SCALE_FLOOR
from a3_jax.commit import mode_scale
from a3_jax.models.config import ModelConfig
from a3_jax.policy import PolicyParams
from a3_jax.provenance import cpu_model, provenance
from a3_jax.sample import sample_chunks

LAYER_NORM_EPS = 1e-6  # flax.linen.LayerNorm's default (torch's is 1e-5)


def _linear(layer: nn.Linear, x: torch.Tensor) -> torch.Tensor:
    """`layer(x)` in the layer's own dtype (flax's `Dense(dtype=...)` casts its input the same way)."""
    return layer(x.to(layer.weight.dtype))


def _layer_norm(x: torch.Tensor) -> torch.Tensor:
    return F.layer_norm(x, x.shape[-1:], eps=LAYER_NORM_EPS)


class TorchBlock(nn.Module):
    """One `ActionBlock`: adaLN-modulated joint attention over [prefix; actions], then an MLP."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.heads, self.head_dim = cfg.heads, cfg.head_dim
        self.modulation = nn.Parameter(torch.zeros(6, cfg.width))
        self.qkv = nn.Linear(cfg.width, 3 * cfg.width)
        self.out = nn.Linear(cfg.width, cfg.width)
        self.mlp_in = nn.Linear(cfg.width, cfg.mlp_ratio * cfg.width)
        self.mlp_out = nn.Linear(cfg.mlp_ratio * cfg.width, cfg.width)

    def forward(self, x: torch.Tensor, prefix_k: torch.Tensor, prefix_v: torch.Tensor,
                modulation: torch.Tensor) -> torch.Tensor:
        """x `(B, H, W)`, prefix keys/values `(S, heads, hd)`, modulation `(B', 6, W)` -> `(B, H, W)`."""
        b, h, w = x.shape
        shift_a, scale_a, gate_a, shift_m, scale_m, gate_m = (
            (modulation + self.modulation).to(x.dtype)[:, :, None, :].unbind(1))
        y = _layer_norm(x) * (1.0 + scale_a) + shift_a
        q, k, v = _linear(self.qkv, y).view(b, h, 3, self.heads, self.head_dim).unbind(2)
        s = prefix_k.shape[0]
        k = torch.cat([prefix_k.expand(b, s, -1, -1), k], dim=1)          # (B, S + H, heads, hd)
        v = torch.cat([prefix_v.expand(b, s, -1, -1), v], dim=1)
        attended = F.scaled_dot_product_attention(q.transpose(1, 2), k.transpose(1, 2),
                                                  v.transpose(1, 2))      # (B, heads, H, hd)
        x = x + gate_a * _linear(self.out, attended.transpose(1, 2).reshape(b, h, w))
        y = _layer_norm(x) * (1.0 + scale_m) + shift_m
        y = _linear(self.mlp_out, F.gelu(_linear(self.mlp_in, y), approximate="tanh"))
        return x + gate_m * y


class TorchActionExpert(nn.Module):
    """`a3_jax.models.ActionExpert` in PyTorch, with its observation and action normalisation.

    Buffers: `obs_mean`, `obs_std` `(num_tasks, obs_dim)` (the Flax `obs_stats` collection) and
    `action_mean`, `action_std` `(A,)` (`PolicyParams.normalization`).
    """

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        cfg = cfg.validate()
        self.cfg = cfg
        w, a = cfg.width, cfg.action_dim
        self.register_buffer("obs_mean", torch.zeros(cfg.num_tasks, cfg.obs_dim))
        self.register_buffer("obs_std", torch.ones(cfg.num_tasks, cfg.obs_dim))
        self.register_buffer("action_mean", torch.zeros(a))
        self.register_buffer("action_std", torch.ones(a))
        self.state_in = nn.Linear(cfg.obs_dim, w)
        self.state_hidden = nn.Linear(w, w)
        self.state_out = nn.Linear(w, cfg.prefix_tokens * w)
        self.task_embedding = nn.Embedding(cfg.num_tasks, w)
        self.prefix_position = nn.Parameter(torch.zeros(cfg.prefix_length, w))
        self.prefix_norm = nn.LayerNorm(w, eps=LAYER_NORM_EPS)
        self.prefix_kv = nn.Linear(w, cfg.depth * 2 * w)
        self.action_in = nn.Linear(a, w)
        self.action_position = nn.Parameter(torch.zeros(cfg.horizon, w))
        self.time_in = nn.Linear(w, w)
        self.time_hidden = nn.Linear(w, w)
        self.time_modulation = nn.Linear(w, 6 * w)
        self.final_modulation = nn.Linear(w, 2 * w)
        self.blocks = nn.ModuleList(TorchBlock(cfg) for _ in range(cfg.depth))
        self.action_out = nn.Linear(w, a)
        self.register_buffer("period", torch.ones(w // 2))

    def compute_dtype(self, dtype: torch.dtype) -> "TorchActionExpert":
        """Casts the layers that the Flax model runs in `ModelConfig.dtype` (the f32 ones stay)."""
        for module in (self.state_in, self.state_hidden, self.state_out, self.task_embedding,
                       self.prefix_norm, self.prefix_kv, self.action_in, self.time_in,
                       self.time_hidden):
            module.to(dtype)
        for block in self.blocks:
            for layer in (block.qkv, block.out, block.mlp_in, block.mlp_out):
                layer.to(dtype)
        return self

    def encode(self, state: torch.Tensor, task: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Raw state `(d,)` (d ≤ obs_dim with `pad_obs`), task `()` int64 -> prefix keys, values,
        each `(depth, P + 1, heads, head_dim)`."""
        cfg = self.cfg
        state = F.pad(state.float(), (0, cfg.obs_dim - state.shape[0]))
        task = task.view(1)
        state = (state - self.obs_mean.index_select(0, task)[0]) / self.obs_std.index_select(0, task)[0]
        h = F.gelu(_linear(self.state_in, state), approximate="tanh")
        h = F.gelu(_linear(self.state_hidden, h), approximate="tanh")
        tokens = _linear(self.state_out, h).view(cfg.prefix_tokens, cfg.width)
        task_token = self.task_embedding(task)
        tokens = torch.cat([tokens, task_token], dim=0) + self.prefix_position
        kv = _linear(self.prefix_kv, _linear(self.prefix_norm, tokens))
        kv = kv.view(cfg.prefix_length, cfg.depth, 2, cfg.heads, cfg.head_dim)
        return kv[:, :, 0].transpose(0, 1), kv[:, :, 1].transpose(0, 1)

    def time_embedding(self, t: torch.Tensor) -> torch.Tensor:
        """`a3_jax.models.time_embedding` of `(B,)` times -> `(B, W)` float32."""
        angle = 2.0 * math.pi * t.float()[:, None] / self.period
        return torch.cat([torch.sin(angle), torch.cos(angle)], dim=-1)

    def velocity(self, keys: torch.Tensor, values: torch.Tensor, x_t: torch.Tensor,
                 t: torch.Tensor) -> torch.Tensor:
        """`v(x_t, t)` of a batch on one context: x_t `(B, H, A)` normalised, t `()` or `(B,)`
        flow time (1 = noise) -> `(B, H, A)` float32."""
        x = _linear(self.action_in, x_t)
        x = x + self.action_position.to(x.dtype)
        c = F.silu(_linear(self.time_in, self.time_embedding(t.reshape(-1))))
        c = F.silu(_linear(self.time_hidden, c)).float()
        modulation = self.time_modulation(c).view(-1, 6, self.cfg.width)
        for depth, block in enumerate(self.blocks):
            x = block(x, keys[depth], values[depth], modulation)
        shift, scale = self.final_modulation(c).view(-1, 2, 1, self.cfg.width).to(x.dtype).unbind(1)
        x = _layer_norm(x) * (1.0 + scale) + shift
        return self.action_out(x.float())


def _time_periods(width: int) -> jax.Array:
    """The sine periods of `a3_jax.models.time_embedding`, `(W/2,)`, by its own expression in JAX:
    XLA's and torch's float32 `pow` differ in the last bit, which angles up to ~1500 rad amplify."""
    return 4e-3 * (4.0 / 4e-3) ** jnp.linspace(0.0, 1.0, width // 2)


def state_dict_from_flax(params: PolicyParams, cfg: ModelConfig) -> dict[str, torch.Tensor]:
    """The `TorchActionExpert` state dict of Flax `PolicyParams` (kernels `(in, out)` transposed,
    DenseGeneral kernels flattened, the scanned block stack split into `blocks.i`)."""
    p = jax.tree.map(lambda x: torch.from_numpy(np.array(x, np.float32)), params.variables["params"])
    w = cfg.width
    out = {"obs_mean": torch.from_numpy(np.array(params.variables["obs_stats"]["mean"], np.float32)),
           "obs_std": torch.from_numpy(np.array(params.variables["obs_stats"]["std"], np.float32)),
           "action_mean": torch.from_numpy(np.array(params.normalization.mean, np.float32)),
           "action_std": torch.from_numpy(np.array(params.normalization.std, np.float32)),
           "period": torch.from_numpy(np.array(_time_periods(w))),
           "task_embedding.weight": p["task_embedding"]["embedding"],
           "prefix_position": p["prefix_position"], "action_position": p["action_position"],
           "prefix_norm.weight": p["prefix_norm"]["scale"], "prefix_norm.bias": p["prefix_norm"]["bias"]}
    for name in ("state_in", "state_hidden", "state_out", "prefix_kv", "action_in", "time_in",
                 "time_hidden", "time_modulation", "final_modulation", "action_out"):
        kernel = p[name]["kernel"]
        out[f"{name}.weight"] = kernel.reshape(kernel.shape[0], -1).T.contiguous()
        out[f"{name}.bias"] = p[name]["bias"].reshape(-1)
    blocks = p["blocks"]
    for i in range(cfg.depth):
        out[f"blocks.{i}.modulation"] = blocks["modulation"][i]
        for name in ("qkv", "out", "mlp_in", "mlp_out"):
            kernel = blocks[name]["kernel"][i]                 # qkv (W, 3, heads, hd), out (heads, hd, W)
            fan_in = w if name in ("qkv", "out") else kernel.shape[0]
            out[f"blocks.{i}.{name}.weight"] = kernel.reshape(fan_in, -1).T.contiguous()
            out[f"blocks.{i}.{name}.bias"] = blocks[name]["bias"][i].reshape(-1)
    return out


def supported(config: A3Config) -> None:
    """Raises ValueError unless `config` is A³'s default decision in every field `make_decision`
    implements (K, steps, window, ε, τ, mode scale, δ, horizon bounds, action scale may vary)."""
    fixed = {"cluster_method": "components", "medoid": "paper", "rotation": "none", "absolute": False,
             "consensus": "mode", "verification": "paper", "checks": "both", "bonus_action": False,
             "suffix_rounds": 0, "shared_verify_noise": False, "inpainting": "hard"}
    wrong = {name: getattr(config, name) for name, value in fixed.items() if getattr(config, name) != value}
    if wrong:
        raise ValueError(f"the PyTorch decision implements A³'s default options only ({fixed}); got {wrong}")


def decision_noises(key: jax.Array, config: A3Config, horizon: int, action_dim: int
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The noises `a3_jax.commit(..., key)` draws, by the same `jax.random` calls: sampling
    `(K, H, A)` (`sample_chunks`) and verification `(2H, H, A)` (`verify_draft`, one per query,
    invariance queries first), float32."""
    sample_key, verify_key = jax.random.split(key)
    sample = jax.random.normal(sample_key, (config.num_samples, horizon, action_dim))
    verify = jax.random.normal(verify_key, (2 * horizon, horizon, action_dim))
    return np.array(sample), np.array(verify)


def finite_median(values: torch.Tensor) -> torch.Tensor:
    """The median of the finite entries of a 1-D tensor (the mean of the middle two for an even
    count, as `jnp.nanmedian`), NaN where none is finite: `torch.nanquantile` without its
    data-dependent check, so that `torch.compile(fullgraph=True)` captures the decision whole."""
    finite = torch.isfinite(values)
    count = finite.sum()
    ordered = torch.sort(torch.where(finite, values, torch.inf)).values
    position = (count - 1).clamp(min=0) * 0.5
    low = ordered.index_select(0, position.floor().long().view(1))[0]
    high = ordered.index_select(0, position.ceil().long().view(1))[0]
    median = low + (high - low) * (position - position.floor())
    return torch.where(count > 0, median, torch.nan)


def make_decision(model: TorchActionExpert, config: A3Config, scale: float | None,
                  velocity: Callable | None = None) -> Callable:
    """A³'s decision in eager PyTorch on injected noises (DESIGN §4), no host syncs inside.

    Args:
      model: the policy.
      config: an `A3Config` that `supported` accepts.
      scale: the unit of ε and τ (`a3_jax.commit.mode_scale`): a float, or None for the decision's
        own nearest-neighbour scale.
      velocity: `model.velocity` or a compiled version of it (the default: `model.velocity`).

    Returns:
      `decide(state (d,), task () int64, sample_noise (K, H, A), verify_noise (2H, H, A))` ->
      `(actions (H, A) denormalised, horizon () int64, draft_index () int64, consensus (H,),
      v_inv (H,) bool, v_seq (H,) bool)`.
    """
    supported(config)
    velocity = velocity or model.velocity
    cfg = model.cfg
    h, a = cfg.horizon, cfg.action_dim
    continuous = a - config.gripper_dims
    max_horizon = config.max_horizon_for(h)
    window, k = config.window, config.num_samples

    def euler(keys, values, noise, num_steps, known=None, mask=None):
        """Euler from t = 1 to 0; with `known`, `mask (Q, H, 1)` positions held (hard inpainting)."""
        x, dt = noise, 1.0 / num_steps
        times = 1.0 - torch.arange(num_steps, dtype=torch.float32, device=noise.device) / num_steps
        for t in times:
            if mask is not None:
                x = torch.where(mask, t * noise + (1.0 - t) * known, x)
            x = x - dt * velocity(keys, values, x, t)
        return x if mask is None else torch.where(mask, known, x)

    device = model.action_std.device
    act_scale = torch.ones(a, device=device) if config.action_scale is None else \
        torch.tensor(config.action_scale, device=device)
    fixed_unit = None if scale is None else torch.tensor(max(scale, SCALE_FLOOR), device=device)

    def unit_free_states(chunks):
        """Stage 2: `(K, H, A)` normalised -> `(K, H, P)` cumulative states in units of σ·scale."""
        executed = (chunks * model.action_std + model.action_mean) * act_scale
        states = torch.cumsum(executed[..., :continuous], dim=1)
        return states / (config.distance_scale * model.action_std[:continuous] * act_scale[:continuous])

    def mode_consensus(states):
        """Stage 3: components of D̄ ≤ ε, best score, the paper's medoid, consensus R (Eq. 5)."""
        sq = ((states[:, None, :, None, :] - states[None, :, None, :, :]) ** 2).sum(-1)  # (K, K, H, H)
        steps = torch.arange(h, device=device)
        band = (steps[:, None] - steps[None, :]).abs() <= window
        d = torch.where(band, sq, torch.inf).amin(-1)                                   # (K, K, H)
        finite = torch.isfinite(states).all(dim=2).all(dim=1)
        pair_ok = finite[:, None] & finite[None, :]
        eye = torch.eye(k, dtype=torch.bool, device=device)
        big_d = d.sum(-1)
        ids = torch.arange(k, device=device)
        upper = ids[:, None] < ids[None, :]
        pairs = torch.where(upper, big_d + big_d.T, 0.0)
        dist = torch.where(eye, 0.0, torch.where(pair_ok, (pairs + pairs.T) / (2 * h), torch.inf))
        if fixed_unit is None:
            off = torch.where(eye | ~torch.isfinite(dist), torch.inf, dist)
            nearest = off.amin(-1)
            median = finite_median(nearest)
            unit = torch.where(torch.isfinite(median), median, 1.0).clamp_min(SCALE_FLOOR)
        else:
            unit = fixed_unit
        reach = (dist <= config.cluster_threshold * unit) | eye
        for _ in range(max(1, (k - 1).bit_length())):
            reach = reach | (reach.float() @ reach.float() > 0)
        labels = reach.int().argmax(dim=1)                             # smallest member index
        member = (labels[None, :] == ids[:, None]).float()
        size = member.sum(1)
        pair_sum = torch.einsum("ci,ij,cj->c", member, torch.where(pair_ok, dist, 0.0), member)
        disp = torch.where(size > 1, pair_sum / torch.clamp(size * (size - 1), min=1.0), 0.0)
        scores = torch.where(size > 0, torch.log(size.clamp(min=1.0) / k)
                             - disp / (config.temperature * unit), -torch.inf)
        has_bad = (member @ (~finite).float()) > 0
        best = torch.where(has_bad, -torch.inf, scores).argmax()
        cost = torch.where(eye, 0.0, torch.where(pair_ok, big_d, torch.inf))
        inside = labels == best
        medoid_cost = torch.where(inside, torch.where(inside[None, :], cost, 0.0).sum(1), torch.inf)
        draft_index = medoid_cost.argmin()
        mean_d = torch.where(inside[:, None], d.index_select(1, draft_index.view(1))[:, 0], 0.0).sum(0) / inside.sum()
        return draft_index, (inside.sum() / k) * torch.exp(-mean_d)

    def verify(keys, values, draft, consensus, noise):
        """Stage 4: the 2H hard-inpainting queries in one batch; `V_i` per list (Eqs. 6–9)."""
        pos = torch.arange(h, device=draft.device)
        r_i, r_j = consensus[:, None], consensus[None, :]
        inv = (r_j > r_i) | ((r_j == r_i) & (pos[None, :] < pos[:, None]))
        seq = pos[None, :] < pos[:, None]
        masks = torch.cat([inv, seq])[:, :, None]                     # (2H, H, 1)
        out = euler(keys, values, noise, config.verify_steps, draft.expand(2 * h, h, a), masks)
        got = out[torch.arange(2 * h, device=draft.device), pos.repeat(2), :continuous]
        ok = ((got - draft[pos.repeat(2), :continuous]).abs() < config.delta_scale).all(-1)
        return ok[:h], ok[h:]

    def decide(state, task, sample_noise, verify_noise):
        keys, values = model.encode(state, task)
        chunks = euler(keys, values, sample_noise, config.num_steps)  # stage 1, (K, H, A)
        draft_index, consensus = mode_consensus(unit_free_states(chunks))
        draft = chunks.index_select(0, draft_index.view(1))[0]  # no host sync
        v_inv, v_seq = verify(keys, values, draft, consensus, verify_noise)
        leading = torch.cumprod((v_inv & v_seq).long(), 0).sum()      # stage 5, Eq. 10
        horizon = leading.clamp(min=1).clamp(config.min_horizon, max_horizon)
        horizon = torch.where(torch.isfinite(draft).all(), horizon, config.min_horizon)
        return (draft * model.action_std + model.action_mean, horizon, draft_index, consensus,
                v_inv, v_seq)

    return decide


# --- Equality with a3_jax ---------------------------------------------------------------------------

def torch_model(cfg: ModelConfig, params: PolicyParams, device: str = "cpu") -> TorchActionExpert:
    """A `TorchActionExpert` holding `params`, its compute layers in `cfg.dtype`, in eval mode."""
    model = TorchActionExpert(cfg)
    model.load_state_dict(state_dict_from_flax(params, cfg))
    return model.compute_dtype(getattr(torch, cfg.dtype)).to(device).eval()


def random_model(preset: str, horizon: int, seed: int = 0, action_dim: int = 4, obs_dim: int = 12
                 ) -> tuple[ModelConfig, Any, PolicyParams]:
    """A float32 model of `preset` with every weight perturbed off its init (adaLN-Zero gates start at
    0, which would make every block the identity) and random observation and action statistics."""
    cfg = models.preset(preset, horizon=horizon, action_dim=action_dim, obs_dim=obs_dim, num_tasks=2,
                        dtype="float32")
    keys = jax.random.split(jax.random.key(seed), 5)
    params = models.init_params(
        cfg, keys[0],
        a3_jax.Normalization(0.3 * jax.random.normal(keys[1], (action_dim,)),
                             jnp.exp(0.5 * jax.random.normal(keys[2], (action_dim,)))),
        obs_mean=jax.random.normal(keys[3], (2, obs_dim)), obs_std=jnp.full((2, obs_dim), 2.0))
    leaves, tree = jax.tree.flatten(params.variables["params"])
    noise = jax.random.split(keys[4], len(leaves))
    weights = [x + 0.1 * jax.random.normal(kk, x.shape) for x, kk in zip(leaves, noise)]
    params = models.with_weights(params, jax.tree.unflatten(tree, weights))
    return cfg, models.make_policy(cfg), params


def random_observations(cfg: ModelConfig, count: int, seed: int) -> list[dict]:
    """`count` observations `{"state": (obs_dim,), "task": ()}` of standard-normal states."""
    keys = jax.random.split(jax.random.key(seed), count)
    return [models.make_obs(3.0 * jax.random.normal(kk, (cfg.obs_dim,)), i % cfg.num_tasks)
            for i, kk in enumerate(keys)]


def velocity_error(cfg: ModelConfig, policy, params: PolicyParams, model: TorchActionExpert,
                   count: int = 8, seed: int = 0) -> float:
    """Max |v_flax − v_torch| over `count` random observations, noisy chunks `(8, H, A)`, times."""
    vel = jax.jit(lambda o, x, t: jax.vmap(lambda xx: policy.velocity(
        params, policy.encode(params, o), xx, t))(x))
    worst = 0.0
    for i, obs in enumerate(random_observations(cfg, count, seed)):
        x = np.array(jax.random.normal(jax.random.key(seed + i), (8, cfg.horizon, cfg.action_dim)))
        t = np.float32((i + 0.5) / count)
        want = np.asarray(vel(obs, x, t))
        with torch.no_grad():
            got = model.velocity(*model.encode(*_torch_obs(obs)), torch.from_numpy(x), torch.tensor(t))
        worst = max(worst, float(np.max(np.abs(got.numpy() - want))))
    return worst


def _torch_obs(obs: dict, device: str = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
    return (torch.from_numpy(np.array(obs["state"])).to(device),
            torch.tensor(int(obs["task"]), device=device))


def compare(policy, params: PolicyParams, model: TorchActionExpert, config: A3Config,
            observations: list[dict], seed: int = 0) -> dict:
    """`a3_jax.commit` against the PyTorch decision on each observation, with the noises `commit`
    draws from its key; returns the counts of equal horizons and draft indices and the largest
    action difference (execution units)."""
    decide = make_decision(model, config, mode_scale(policy, config))
    rows = []
    for i, obs in enumerate(observations):
        key = jax.random.key(seed + i)
        ours = a3_jax.commit(params, obs, key, policy=policy, config=config)
        sample, verify = decision_noises(key, config, policy.horizon, policy.action_dim)
        with torch.no_grad():
            actions, horizon, draft, *_ = decide(*_torch_obs(obs), torch.from_numpy(sample),
                                                 torch.from_numpy(verify))
        rows.append((int(ours.horizon), int(horizon), int(ours.info.draft_index), int(draft),
                     float(np.max(np.abs(np.asarray(ours.actions) - actions.numpy())))))
    horizons = [r[0] for r in rows]
    return {"decisions": len(rows), "same_horizon": sum(r[0] == r[1] for r in rows),
            "same_draft": sum(r[2] == r[3] for r in rows),
            "max_action_diff": max(r[4] for r in rows),
            "horizons": {str(v): horizons.count(v) for v in sorted(set(horizons))},
            "mismatches": [r[:4] for r in rows if r[0] != r[1] or r[2] != r[3]]}


# --- Timing -----------------------------------------------------------------------------------------

def device_name(device: str) -> str:
    """The GPU's name (`torch.cuda.get_device_name`) or the CPU model (`provenance.cpu_model`)."""
    if device == "cuda":
        return torch.cuda.get_device_name()
    return cpu_model()


def median_ms(call: Callable[[int], Any], repeats: int, sync: Callable[[], None], warmup: int = 3) -> float:
    """Median milliseconds of `call(i)` (each synced by `sync`) over `repeats` calls after `warmup`."""
    for i in range(warmup):
        call(i)
        sync()
    times = []
    for i in range(repeats):
        start = time.perf_counter()
        call(warmup + i)
        sync()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def torch_modes(model: TorchActionExpert, config: A3Config, scale: float | None, device: str,
                compile_mode: str, compile_scope: str) -> dict[str, Callable[[], Callable]]:
    """The timed PyTorch variants by name, each a builder (called inside the timing, so a variant
    that fails to build fails alone) of `(state, task) -> outputs` drawing its noises with
    torch.randn: eager; `torch.compile` of the whole decision (`compile_scope="decision"`) or of the
    velocity alone, the loops and stages left eager (`"velocity"`: inductor's build of the whole
    unrolled decision takes tens of minutes on a small CPU and had not finished H = 10 after five on
    an H200's 16 cores); on CUDA also the eager decision captured whole in a CUDA graph and the
    decision under `torch.compile(mode="reduce-overhead")` (inductor with CUDA graphs)."""
    cfg = model.cfg
    h, a, k = cfg.horizon, cfg.action_dim, config.num_samples

    def with_noise(decide):
        def random_decision(state, task):
            return decide(state, task, torch.randn(k, h, a, device=device),
                          torch.randn(2 * h, h, a, device=device))
        return random_decision

    eager = with_noise(make_decision(model, config, scale))
    if compile_scope == "decision":
        compiled = torch.compile(eager, mode=compile_mode, fullgraph=True)
    else:
        compiled = with_noise(make_decision(model, config, scale, torch.compile(
            model.velocity, mode=compile_mode, fullgraph=True)))
    modes = {"torch_eager": lambda: eager, "torch_compile": lambda: compiled}
    if device == "cuda":
        modes["torch_cudagraph"] = lambda: _cuda_graph(eager, cfg, device)
        modes["torch_compile_cudagraph"] = lambda: torch.compile(eager, mode="reduce-overhead", fullgraph=True)
    return modes


def _cuda_graph(fn: Callable, cfg: ModelConfig, device: str) -> Callable:
    """`fn(state, task)` captured once in a CUDA graph; each call copies its inputs into the
    graph's static buffers and replays it (the random draws advance the captured generator)."""
    state, task = torch.zeros(cfg.obs_dim, device=device), torch.zeros((), dtype=torch.long, device=device)
    stream = torch.cuda.Stream()
    stream.wait_stream(torch.cuda.current_stream())
    with torch.cuda.stream(stream):
        for _ in range(3):
            fn(state, task)
    torch.cuda.current_stream().wait_stream(stream)
    graph = torch.cuda.CUDAGraph()
    with torch.cuda.graph(graph):
        outputs = fn(state, task)

    def replay(new_state, new_task):
        state.copy_(new_state)
        task.copy_(new_task)
        graph.replay()
        return outputs

    return replay


def time_horizon(preset: str, horizon: int, config: A3Config, repeats: int, device: str,
                 compile_mode: str, compile_scope: str, modes: tuple[str, ...] | None = None,
                 on_update: Callable[[dict], None] | None = None, action_dim: int = 7, obs_dim: int = 32) -> dict:
    """One row: median ms of a3_jax's `commit` and plain sample and of each PyTorch mode (`modes`,
    default every one the device has), at H; `on_update(row)` after each, so a run cut short keeps
    what it measured."""
    cfg = models.preset(preset, horizon=horizon, action_dim=action_dim, obs_dim=obs_dim, num_tasks=1)
    policy, params = models.make_policy(cfg), models.init_params(cfg, jax.random.key(0))
    count = repeats + 3
    keys = jax.random.split(jax.random.key(1), count)
    observations = [models.make_obs(jax.random.normal(kk, (obs_dim,))) for kk in keys]
    decide_jax = jax.jit(lambda o, kk: a3_jax.commit(params, o, kk, policy=policy, config=config))

    def plain(o, kk):  # the fixed-horizon baseline's call: encode, one chunk, denormalised
        ctx = policy.encode(params, o)
        chunk = sample_chunks(lambda x, t: policy.velocity(params, ctx, x, t), kk, 1, horizon,
                              action_dim, config.num_steps)[0]
        return a3_jax.normalization(policy, params).denormalize(chunk)

    plain_jax = jax.jit(plain)
    straight = models.with_compute(policy, unroll_depth=True)  # same weights, bfloat16-stored below
    cast = models.compute_params(straight, params)
    straight_jax = jax.jit(lambda o, kk: a3_jax.commit(cast, o, kk, policy=straight, config=config))
    fast = models.with_compute(policy, fused_blocks=True)
    fused_jax = jax.jit(lambda o, kk: a3_jax.commit(cast, o, kk, policy=fast, config=config))
    row = {"horizon": horizon, "preset": preset, "dtype": cfg.dtype, "parameters": models.num_parameters(params),
           "nfe": config.nfe(horizon)}
    for name, fn in zip(JAX_MODES, (plain_jax, decide_jax, straight_jax, fused_jax)):
        if name == "jax_commit_fused" and jax.default_backend() != "gpu":
            continue  # off a GPU the kernels run in Pallas's interpreter: not a latency to report
        out = [None]
        row[f"{name}_ms"] = median_ms(lambda i: out.__setitem__(0, fn(observations[i], keys[i])), repeats,
                                      lambda: jax.block_until_ready(out[0]))
    if on_update:
        on_update(row)
    model = torch_model(cfg, params, device)
    states = [_torch_obs(o, device) for o in observations]
    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
    with torch.inference_mode():
        for name, build in torch_modes(model, config, mode_scale(policy, config), device, compile_mode,
                                       compile_scope).items():
            if modes is not None and name not in modes:
                continue
            try:  # one mode failing to build (a compiler error, say) is recorded; the others still run
                start = time.perf_counter()
                fn = build()
                fn(*states[0])
                sync()
                row[f"{name}_first_call_s"] = time.perf_counter() - start
                row[f"{name}_ms"] = median_ms(lambda i: fn(*states[i]), repeats, sync)
            except Exception as error:
                row[f"{name}_error"] = f"{type(error).__name__}: {error}"[:500]
                print(f"H={horizon} {name} failed: {row[f'{name}_error']}", flush=True)
            if on_update:
                on_update(row)
    return row


JAX_MODES = ("jax_plain", "jax_commit", "jax_commit_tuned", "jax_commit_fused")
"""a3_jax's timed programs: the plain sample, `commit`, `commit` tuned for the GPU: straight-line
blocks (`models.with_compute(policy, unroll_depth=True)`) reading bfloat16-stored weights
(`models.compute_params`), and `commit` with the blocks as Pallas kernels
(`models.with_compute(policy, fused_blocks=True)`, the same bfloat16 weights; GPU only)."""
TORCH_MODES = ("torch_eager", "torch_compile", "torch_cudagraph", "torch_compile_cudagraph")
MODES = JAX_MODES + TORCH_MODES


def markdown(result: dict) -> str:
    """The results as a markdown table (median ms per decision; '–' where a mode did not run)."""
    meta = result["meta"]
    lines = [f"# A³ decision latency: a3_jax against its PyTorch peer", "",
             f"Device: {meta['torch_device_name']} ({meta['torch_device']}); torch {meta['torch']}, "
             f"jax {meta['jax']}; preset `{meta['preset']}`, K = {meta['num_samples']}, "
             f"{meta['num_steps']} sampling and {meta['verify_steps']} verification steps; median of "
             f"{meta['repeats']} calls after warm-up; torch.compile of the {meta['compile_scope']} "
             f"(mode {meta['compile_mode']}); load average {meta['load_before']} before, "
             f"{meta['load_after']} after; torch threads {meta['torch_threads']}.", ""]
    if meta["torch_device"] != "cuda":
        lines += ["CUDA graphs: not measured (no GPU on this machine).", ""]
    lines += ["| H | NFE | " + " | ".join(MODES) + " | torch best / commit | torch best / best a3_jax |",
              "|---|---|" + "---|" * (len(MODES) + 2)]
    for row in result["rows"]:
        cells = [f"{row[m + '_ms']:.2f}" if m + "_ms" in row else "failed" if m + "_error" in row else "–"
                 for m in MODES]
        best = min((row[m + "_ms"] for m in TORCH_MODES if m + "_ms" in row), default=None)
        ours = min(row[m + "_ms"] for m in JAX_MODES[1:] if m + "_ms" in row)
        ratios = [f"{best / row['jax_commit_ms']:.2f}" if best else "–", f"{best / ours:.2f}" if best else "–"]
        lines.append(f"| {row['horizon']} | {row['nfe']} | " + " | ".join(cells + ratios) + " |")
    failures = [f"H={row['horizon']} {m}: {row[m + '_error']}" for row in result["rows"] for m in MODES
                if m + "_error" in row]
    if failures:
        lines += ["", "Failed to build or run: " + "; ".join(failures)]
    check = result.get("check")
    if check:
        lines += ["", "Equality on this device (float32 random-weight model, noises of `commit`'s key): "
                  + ", ".join(f"H={c['horizon']}: {c['same_horizon']}/{c['decisions']} horizons, "
                              f"{c['same_draft']}/{c['decisions']} drafts, max |Δa| {c['max_action_diff']:.1e}"
                              for c in check)]
    return "\n".join(lines) + "\n"


RANDOM_CONFIG = A3Config(delta_scale=3.5)
"""The random models' config: their re-decodings land far from the draft, and at δ = 1σ every horizon
is the floor 1; δ = 3.5σ spreads them over 1 … H, so that equal horizons mean something."""


def run_check(preset: str, horizons: list[int], count: int) -> list[dict]:
    """`compare` and `velocity_error` on a random-weight float32 model of `preset` per H, and on
    the bundled `push` policy (its own H, A³'s defaults) with its calibrated mode scale and action
    scale. a3_jax runs at full float32 matmul precision ("highest"): on a GPU its default multiplies
    float32 in TF32, PyTorch's does not (the H200 check of 2026-12-24 at the default: |Δv| 1e-2
    instead of 1e-5, 59 of 60 decisions equal; not yet rerun there at "highest")."""
    with jax.default_matmul_precision("highest"):
        return _check(preset, horizons, count)


def _check(preset: str, horizons: list[int], count: int) -> list[dict]:
    results = []
    for h in horizons:
        cfg, policy, params = random_model(preset, h)
        model = torch_model(cfg, params)
        result = compare(policy, params, model, RANDOM_CONFIG, random_observations(cfg, count, 1))
        results.append({"model": f"random {preset}", "horizon": h, "delta_scale": RANDOM_CONFIG.delta_scale,
                        "velocity_max_abs_err": velocity_error(cfg, policy, params, model), **result})
    policy, params = models.load("push")
    info = models.info("push")
    cfg = ModelConfig.from_dict(info["model"])
    model = torch_model(cfg, params)
    config = A3Config(action_scale=tuple(info["action_scale"]))
    result = compare(policy, params, model, config, random_observations(cfg, count, 2))
    results.append({"model": "bundled push", "horizon": cfg.horizon,
                    "velocity_max_abs_err": velocity_error(cfg, policy, params, model), **result})
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("command", choices=("check", "time"))
    parser.add_argument("--out", default=None, help="results path without suffix: writes .json and .md")
    parser.add_argument("--preset", default=None, help="timed model preset (default: large on GPU, small on CPU)")
    parser.add_argument("--horizons", default="10,20,50")
    parser.add_argument("--check-horizons", default="10,20")
    parser.add_argument("--check-count", type=int, default=50, help="observations per equality check")
    parser.add_argument("--samples", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=100)
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    parser.add_argument("--compile-mode", default="default", help="torch.compile mode of the timed decision")
    parser.add_argument("--compile-scope", choices=("decision", "velocity"), default=None,
                        help="what torch.compile compiles (default: decision on GPU, velocity on CPU)")
    parser.add_argument("--modes", default=None,
                        help=f"comma-separated PyTorch modes to time, of {', '.join(TORCH_MODES)} (default: all "
                             "the device has)")
    args = parser.parse_args()
    modes = tuple(args.modes.split(",")) if args.modes else None
    if modes and set(modes) - set(TORCH_MODES):
        parser.error(f"unknown modes {sorted(set(modes) - set(TORCH_MODES))}; choose from {', '.join(TORCH_MODES)}")
    torch.set_num_threads(args.threads)
    device = "cuda" if torch.cuda.is_available() else "cpu"
    check_horizons = [int(h) for h in args.check_horizons.split(",") if h]
    check = run_check("small", check_horizons, args.check_count) if args.check_count else []
    for c in check:
        print(f"check {c['model']} H={c['horizon']}: |Δv| {c['velocity_max_abs_err']:.1e}, "
              f"{c['same_horizon']}/{c['decisions']} horizons, {c['same_draft']}/{c['decisions']} drafts, "
              f"|Δa| {c['max_action_diff']:.1e}, horizons {c['horizons']}", flush=True)
    result = {"check": check}
    if args.command == "time":
        preset = args.preset or ("large" if device == "cuda" else "small")
        config = A3Config(num_samples=args.samples)
        scope = args.compile_scope or ("decision" if device == "cuda" else "velocity")
        meta = provenance(preset=preset, num_samples=config.num_samples, num_steps=config.num_steps,
                          verify_steps=config.verify_steps, repeats=args.repeats, torch=torch.__version__,
                          torch_device=device, torch_device_name=device_name(device),
                          torch_threads=torch.get_num_threads(), compile_mode=args.compile_mode,
                          compile_scope=scope, modes=list(modes) if modes else None,
                          load_before=[round(x, 2) for x in os.getloadavg()])
        result = {"meta": meta, "check": check, "rows": []}

        def update(row: dict) -> None:  # the row in progress replaces its earlier state in the file
            result["rows"] = [r for r in result["rows"] if r["horizon"] != row["horizon"]] + [row]
            meta["load_after"] = [round(x, 2) for x in os.getloadavg()]
            if args.out:
                _write(args.out, result)

        for h in (int(h) for h in args.horizons.split(",")):
            row = time_horizon(preset, h, config, args.repeats, device, args.compile_mode, scope, modes, update)
            print(" ".join(f"{k}={v:.2f}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()),
                  flush=True)
    elif args.out:
        _write(args.out, result)
    bad = [c for c in check if c["same_horizon"] < c["decisions"] or c["same_draft"] < c["decisions"]]
    if bad:
        raise SystemExit(f"the PyTorch decision differs from a3_jax's: {bad}")


def _write(out: str, result: dict) -> None:
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.with_suffix(".json").write_text(json.dumps(result, indent=1))
    if "rows" in result:
        path.with_suffix(".md").write_text(markdown(result))


if __name__ == "__main__":
    main()
