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
import math
import platform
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
from a3_jax.provenance import provenance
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
        state = (state - self.obs_mean[task]) / self.obs_std[task]
        h = F.gelu(_linear(self.state_in, state), approximate="tanh")
        h = F.gelu(_linear(self.state_hidden, h), approximate="tanh")
        tokens = _linear(self.state_out, h).view(cfg.prefix_tokens, cfg.width)
        task_token = self.task_embedding(task.view(1))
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
    return np.asarray(sample), np.asarray(verify)


def make_decision(model: TorchActionExpert, config: A3Config, scale: float | None) -> Callable:
    """A³'s decision in eager PyTorch on injected noises (DESIGN §4), no host syncs inside.

    Args:
      model: the policy.
      config: an `A3Config` that `supported` accepts.
      scale: the unit of ε and τ (`a3_jax.commit.mode_scale`): a float, or None for the decision's
        own nearest-neighbour scale.

    Returns:
      `decide(state (d,), task () int64, sample_noise (K, H, A), verify_noise (2H, H, A))` ->
      `(actions (H, A) denormalised, horizon () int64, draft_index () int64, consensus (H,),
      v_inv (H,) bool, v_seq (H,) bool)`.
    """
    supported(config)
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
            x = x - dt * model.velocity(keys, values, x, t)
        return x if mask is None else torch.where(mask, known, x)

    def unit_free_states(chunks):
        """Stage 2: `(K, H, A)` normalised -> `(K, H, P)` cumulative states in units of σ·scale."""
        act_scale = torch.ones(a, device=chunks.device) if config.action_scale is None else \
            torch.tensor(config.action_scale, device=chunks.device)
        executed = (chunks * model.action_std + model.action_mean) * act_scale
        states = torch.cumsum(executed[..., :continuous], dim=1)
        return states / (config.distance_scale * model.action_std[:continuous] * act_scale[:continuous])

    def mode_consensus(states):
        """Stage 3: components of D̄ ≤ ε, best score, the paper's medoid, consensus R (Eq. 5)."""
        device = states.device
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
        if scale is None:
            off = torch.where(eye | ~torch.isfinite(dist), torch.inf, dist)
            nearest = off.amin(-1)
            median = torch.nanquantile(torch.where(torch.isfinite(nearest), nearest, torch.nan), 0.5)
            unit = torch.where(torch.isfinite(median), median, 1.0).clamp_min(SCALE_FLOOR)
        else:
            unit = torch.tensor(max(scale, SCALE_FLOOR), device=device)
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
        mean_d = torch.where(inside[:, None], d[:, draft_index, :], 0.0).sum(0) / inside.sum()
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
        draft = chunks[draft_index]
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
        x = np.asarray(jax.random.normal(jax.random.key(seed + i), (8, cfg.horizon, cfg.action_dim)))
        t = np.float32((i + 0.5) / count)
        want = np.asarray(vel(obs, x, t))
        with torch.no_grad():
            got = model.velocity(*model.encode(*_torch_obs(obs)), torch.from_numpy(x), torch.tensor(t))
        worst = max(worst, float(np.max(np.abs(got.numpy() - want))))
    return worst


def _torch_obs(obs: dict, device: str = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
    return (torch.from_numpy(np.asarray(obs["state"])).to(device),
            torch.tensor(int(obs["task"]), device=device))


def compare(policy, params: PolicyParams, model: TorchActionExpert, config: A3Config,
            observations: list[dict], seed: int = 0) -> dict:
    """`a3_jax.commit` against the PyTorch decision on each observation, with the noises `commit`
    draws from its key; returns the counts of equal horizons and draft indices and the largest
    action difference (execution units)."""
    decide = make_decision(model, config, mode_scale(policy, config))
    jax_commit = jax.jit(lambda o, kk: a3_jax.commit(params, o, kk, policy=policy, config=config))
    rows = []
    for i, obs in enumerate(observations):
        key = jax.random.key(seed + i)
        ours = jax_commit(obs, key)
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
