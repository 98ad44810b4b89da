"""`ActionExpert`: a π0-style flow-matching action expert over H action tokens.

Two streams, as in π0 (Black et al., 2024). The *prefix* is the observation: the normalised state
goes through an MLP into P tokens, a learned task embedding adds one more. It does not depend on the
flow time, so `encode` computes it once per decision and returns, for every layer, the keys and values
the action tokens will attend to (π0's prefix KV cache). The *suffix* is the H action tokens: a linear
embedding of the noisy chunk `x_t` plus a learned position embedding, then `depth` blocks of joint
attention (each action token attends, bidirectionally, to all action tokens and to the whole prefix;
the prefix never attends to actions) and an MLP.

Flow time enters by adaLN-single modulation (PixArt-α, Chen et al., 2023; π0.5 uses adaptive RMS
norm the same way): a sinusoidal embedding of t goes through an MLP into one shared set of
(shift, scale, gate) vectors for the attention and MLP sub-blocks, and each block adds its own learned
offsets. Gates start at zero, so every block starts as the identity (adaLN-Zero, DiT), which trains
stably. Sharing the modulation keeps the model small: per-block adaLN would cost 6·d² per block.

Two options train heads that baselines read (both off by default; a model without them computes
exactly what it did before they existed):
- *Mixture of Horizons* (`ModelConfig.horizons`, after Jing et al. 2025, "Mixture of Horizons in
  Action Chunking", arXiv 2511.19433): for each horizon h_m the same transformer runs with the
  action keys j ≥ h_m masked out, so its predictions for positions < h_m see only the chunk's first
  h_m actions; a linear gate (width + 1 weights, MoH's "gate head") scores each horizon's final
  token, a softmax over the horizons that cover position j gives its weights, and the velocity is
  the gated sum. `horizon_velocities` returns the per-horizon velocities and the weights.
- *A discrete action head* (`ModelConfig.action_bins`, after EverydayVLA's discrete/continuous
  pair): from the observation prefix alone, an MLP with one learned query per chunk position
  classifies each action dimension into `action_bins` bins of the normalised range
  (`a3_jax.models.bins`); `discrete_logits`, `discrete_actions`.

Everything here works on one example (`obs` of one decision, one chunk `(H, A)`, scalar `t`); batch
with `jax.vmap`, as the training loss and A³ do.
"""

from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp

from a3_jax import quantize
from a3_jax.models import bins, fused
from a3_jax.models.config import ModelConfig

Array = jax.Array

OBS_STATS = "obs_stats"
"""Variable collection holding the per-task observation statistics `mean`, `std`: (tasks, obs_dim)."""


class Context(NamedTuple):
    """The encoded observation: per-layer keys and values of the prefix (π0's KV cache).

    Both are `(depth, P + 1, heads, head_dim)` in the computation dtype.
    """

    keys: Array
    values: Array


def time_embedding(t: Array, width: int, min_period: float = 4e-3, max_period: float = 4.0) -> Array:
    """Sinusoidal embedding of flow time, as openpi's `posemb_sincos`.

    Args:
      t: `()` flow time in [0, 1] (1 = noise, 0 = data).
      width: even embedding size.
      min_period, max_period: the shortest and longest sine periods, in units of t.

    Returns:
      `(width,)` float32, `[sin(2π t / p_i), cos(2π t / p_i)]` for geometrically spaced periods p_i.
    """
    if width % 2:
        raise ValueError(f"time embedding width must be even, got {width}")
    fraction = jnp.linspace(0.0, 1.0, width // 2)
    period = min_period * (max_period / min_period) ** fraction
    angle = 2.0 * jnp.pi * jnp.asarray(t, jnp.float32) / period
    return jnp.concatenate([jnp.sin(angle), jnp.cos(angle)])


CAST_BEFORE_USE = ("state_in", "state_hidden", "state_out", "prefix_kv", "task_embedding", "action_in",
                   "action_position", "time_in", "time_hidden", "qkv", "out", "mlp_in", "mlp_out",
                   "discrete_in", "discrete_hidden")
"""The parameters (by module or parameter name) that `ActionExpert` casts to its computation dtype
before every use: the linear layers and the embedding computed in that dtype, and the action position
embedding. The others (the float32 modulation, output and gate layers, the layer norms, the prefix
position embedding, the modulation tables) are read in float32."""


def cast_weights(config: ModelConfig, weights: Any) -> Any:
    """`weights` (`variables["params"]`) with every `CAST_BEFORE_USE` leaf stored in the computation
    dtype `config.dtype`, the rest as they are: the model computes exactly the same outputs, but a
    decision's loops read half-width weights instead of converting the float32 ones at every step
    (under `nn.scan` over depth XLA cannot hoist those converts out of the loops).

    Identity (the same tree) when `config.dtype` is float32.
    """
    dtype = jnp.dtype(config.dtype)
    if dtype == jnp.float32:
        return weights

    def cast(path, leaf):
        names = {getattr(entry, "key", None) for entry in path}
        return leaf if names.isdisjoint(CAST_BEFORE_USE) else leaf.astype(dtype)

    return jax.tree_util.tree_map_with_path(cast, weights)


def _dot_general(bits: int):
    """The linear layers' `dot_general`: `lax.dot_general` (None, flax's default) or quantised."""
    return quantize.dot_general(bits) if bits else None


def _modulate(x: Array, shift: Array, scale: Array) -> Array:
    return x * (1.0 + scale) + shift


class ActionBlock(nn.Module):
    """One action-expert block: joint attention over [prefix; actions], then an MLP.

    `ActionExpert` scans it over depth (`nn.scan`: one compiled block, weights stacked on a leading
    `depth` axis), which keeps compile time independent of depth; `ModelConfig.unroll_depth`
    unrolls that scan (same weights, straight-line code).

    Returns the updated tokens (the scan carry) and the attention logits of the action queries,
    `(heads, H, P+1+H)`. `key_mask` `(H,)` bool, when given, hides the action keys where it is False
    (a Mixture-of-Horizons branch); None attends to every key. `quant_bits`: as `ActionExpert`'s.
    """

    config: ModelConfig
    quant_bits: int = 0

    @nn.compact
    def __call__(self, x: Array, prefix_k: Array, prefix_v: Array, modulation: Array,
                 key_mask: Array | None = None):
        cfg = self.config
        dtype = jnp.dtype(cfg.dtype)
        dot = _dot_general(self.quant_bits)
        table = self.param("modulation", nn.initializers.zeros, (6, cfg.width), jnp.float32)
        shift_a, scale_a, gate_a, shift_m, scale_m, gate_m = (modulation + table).astype(dtype)

        h = _modulate(nn.LayerNorm(use_scale=False, use_bias=False, dtype=dtype)(x),
                      shift_a, scale_a)
        qkv = nn.DenseGeneral((3, cfg.heads, cfg.head_dim), dtype=dtype, dot_general=dot, name="qkv")(h)
        q, k, v = qkv[:, 0], qkv[:, 1], qkv[:, 2]                       # (H, heads, hd)
        k = jnp.concatenate([prefix_k, k], axis=0)                       # (S + H, heads, hd)
        v = jnp.concatenate([prefix_v, v], axis=0)
        visible = None if key_mask is None else jnp.concatenate([jnp.ones(prefix_k.shape[:1], bool), key_mask])
        logits = jnp.einsum("qhd,khd->hqk", q, k, preferred_element_type=jnp.float32)
        logits = logits / jnp.sqrt(jnp.float32(cfg.head_dim))
        if visible is not None:  # the prefix keys stay visible, so no row is all −inf
            logits = jnp.where(visible, logits, -jnp.inf)
        if cfg.attention == "einsum":
            weights = jax.nn.softmax(logits, axis=-1).astype(dtype)
            attended = jnp.einsum("hqk,khd->qhd", weights, v)
        else:  # the same attention by jax.nn's kernel; the logits above serve only the maps (or go)
            mask = None if visible is None else jnp.broadcast_to(visible, logits.shape)
            attended = jax.nn.dot_product_attention(q, k, v, mask=mask, implementation=cfg.attention)
        out = nn.DenseGeneral(cfg.width, axis=(-2, -1), dtype=dtype, dot_general=dot, name="out")(attended)
        x = x + gate_a * out

        h = _modulate(nn.LayerNorm(use_scale=False, use_bias=False, dtype=dtype)(x),
                      shift_m, scale_m)
        h = nn.Dense(cfg.mlp_ratio * cfg.width, dtype=dtype, dot_general=dot, name="mlp_in")(h)
        h = nn.Dense(cfg.width, dtype=dtype, dot_general=dot, name="mlp_out")(nn.gelu(h))
        return x + gate_m * h, logits


def block_stack(config: ModelConfig, quant_bits: int = 0, **module_kwargs) -> nn.Module:
    """The `depth` blocks as one module: `ActionBlock` scanned over depth (weights stacked on a
    leading axis), straight-line code with `config.unroll_depth`; `module_kwargs` (`parent`) go to
    the module."""
    return nn.scan(ActionBlock, variable_axes={"params": 0}, split_rngs={"params": True},
                   in_axes=(0, 0, nn.broadcast, nn.broadcast), length=config.depth,
                   unroll=config.depth if config.unroll_depth else 1)(config, quant_bits, **module_kwargs)


def reference_blocks(config: ModelConfig, weights: Any, x: Array, prefix_k: Array, prefix_v: Array,
                     modulation: Array) -> Array:
    """The block stack of one chunk as a function of its weights (`params["blocks"]`): tokens
    `(H, D)`, the context's keys and values `(depth, S, heads, hd)`, the time modulation `(6, D)`
    → `(H, D)`; what `fused` checks its kernels against and falls back to."""
    return block_stack(config, parent=None).apply({"params": weights}, x, prefix_k, prefix_v, modulation,
                                                     None)[0]


class ActionExpert(nn.Module):
    """The reference action expert; methods `encode`, `velocity`, `attention` (see module doc).

    Variables: `params` (trainable) and `obs_stats` (`mean`, `std`: (num_tasks, obs_dim) float32, the
    observation normalisation, set from the training data and never trained).

    `quant_bits` (0: off): every linear layer's weights and inputs rounded to that many bits
    (`a3_jax.quantize`, simulated), the paper's W4A4 verifier at 4; the same variables, so a
    checkpoint's params run either way. Attention's own products stay in the computation dtype.
    """

    config: ModelConfig
    quant_bits: int = 0

    def setup(self):
        cfg = self.config.validate()
        dtype = jnp.dtype(cfg.dtype)
        dot = _dot_general(self.quant_bits)
        self.obs_mean = self.variable(OBS_STATS, "mean", jnp.zeros, (cfg.num_tasks, cfg.obs_dim),
                                      jnp.float32)
        self.obs_std = self.variable(OBS_STATS, "std", jnp.ones, (cfg.num_tasks, cfg.obs_dim),
                                     jnp.float32)
        # Prefix stream.
        self.state_in = nn.Dense(cfg.width, dtype=dtype, dot_general=dot)
        self.state_hidden = nn.Dense(cfg.width, dtype=dtype, dot_general=dot)
        self.state_out = nn.Dense(cfg.prefix_tokens * cfg.width, dtype=dtype, dot_general=dot)
        self.task_embedding = nn.Embed(cfg.num_tasks, cfg.width, dtype=dtype,
                                       embedding_init=nn.initializers.normal(0.02))
        self.prefix_position = self.param("prefix_position", nn.initializers.normal(0.02),
                                          (cfg.prefix_length, cfg.width), jnp.float32)
        self.prefix_norm = nn.LayerNorm(dtype=dtype)
        self.prefix_kv = nn.DenseGeneral((cfg.depth, 2, cfg.heads, cfg.head_dim), dtype=dtype,
                                         dot_general=dot)
        # Action stream.
        self.action_in = nn.Dense(cfg.width, dtype=dtype, dot_general=dot)
        self.action_position = self.param("action_position", nn.initializers.normal(0.02),
                                          (cfg.horizon, cfg.width), jnp.float32)
        self.time_in = nn.Dense(cfg.width, dtype=dtype, dot_general=dot)
        self.time_hidden = nn.Dense(cfg.width, dtype=dtype, dot_general=dot)
        self.time_modulation = nn.Dense(6 * cfg.width, kernel_init=nn.initializers.zeros, dot_general=dot)
        self.final_modulation = nn.Dense(2 * cfg.width, kernel_init=nn.initializers.zeros, dot_general=dot)
        self.blocks = block_stack(cfg, self.quant_bits)
        self.final_norm = nn.LayerNorm(use_scale=False, use_bias=False, dtype=dtype)
        self.action_out = nn.Dense(cfg.action_dim, dtype=jnp.float32, dot_general=dot)
        if cfg.horizons:
            self.horizon_gate = nn.Dense(1, dtype=jnp.float32, dot_general=dot)
        if cfg.action_bins:
            self.discrete_in = nn.Dense(cfg.width, dtype=dtype, dot_general=dot)
            self.discrete_position = self.param("discrete_position", nn.initializers.normal(0.02),
                                                (cfg.horizon, cfg.width), jnp.float32)
            self.discrete_hidden = nn.Dense(cfg.width, dtype=dtype, dot_general=dot)
            self.discrete_out = nn.Dense(cfg.action_dim * cfg.action_bins, dtype=jnp.float32, dot_general=dot)

    def normalize_obs(self, obs: dict) -> tuple[Array, Array]:
        """Normalises the state with its task's statistics (zero-padded to `obs_dim` first if the
        config declares `pad_obs`).

        Args:
          obs: `{"state": (obs_dim,) float, "task": () int}` (with `pad_obs`, `(d,)`, d ≤ obs_dim);
            `task` may be left out of single-task models.

        Returns:
          `(obs_dim,)` float32 normalised state (padded entries are 0) and the `()` int32 task id.
        """
        cfg = self.config
        state = jnp.asarray(obs["state"], jnp.float32)
        if state.ndim != 1:
            raise ValueError(f"obs['state'] must be one state vector (d,), got shape {state.shape} "
                             "(batch with jax.vmap)")
        if state.shape[0] > cfg.obs_dim or (state.shape[0] < cfg.obs_dim and not cfg.pad_obs):
            allowed = f"at most {cfg.obs_dim} (shorter ones are zero-padded)" if cfg.pad_obs else \
                f"exactly {cfg.obs_dim} (it does not pad: ModelConfig.pad_obs is false)"
            raise ValueError(f"obs['state'] has {state.shape[0]} entries; this policy reads {allowed}")
        if "task" not in obs and cfg.num_tasks > 1:
            raise ValueError(f"this policy was trained on {cfg.num_tasks} tasks: obs needs 'task'")
        task = jnp.asarray(obs.get("task", 0), jnp.int32)
        if task.shape != ():
            raise ValueError(f"obs['task'] must be a scalar int, got shape {task.shape}")
        state = jnp.pad(state, (0, cfg.obs_dim - state.shape[0]))
        return (state - self.obs_mean.value[task]) / self.obs_std.value[task], task

    def encode(self, obs: dict) -> Context:
        """Encodes one observation into the prefix KV cache (once per decision).

        Args:
          obs: see `normalize_obs`; raw (unnormalised) state.

        Returns:
          `Context` with keys, values `(depth, P + 1, heads, head_dim)`.
        """
        kv = self.prefix_kv(self._prefix_tokens(obs))                # (S, depth, 2, heads, hd)
        return Context(keys=kv[:, :, 0].swapaxes(0, 1), values=kv[:, :, 1].swapaxes(0, 1))

    def _prefix_tokens(self, obs: dict) -> Array:
        """The observation prefix `(P + 1, width)`: P state tokens and the task token, normalised."""
        cfg = self.config
        state, task = self.normalize_obs(obs)
        h = nn.gelu(self.state_in(state))
        h = nn.gelu(self.state_hidden(h))
        tokens = self.state_out(h).reshape(cfg.prefix_tokens, cfg.width)
        tokens = jnp.concatenate([tokens, self.task_embedding(task[None])], axis=0)
        return self.prefix_norm(tokens + self.prefix_position)

    def _features(self, ctx: Context, x_t: Array, t: Array, key_mask: Array | None = None,
                  fused_ok: bool = False) -> tuple[Array, Array | None]:
        """The action tokens' final features `(H, width)` (what `action_out` reads) and the last
        block's attention logits `(heads, H, S + H)`; `key_mask` as in `ActionBlock`. With
        `fused_ok` and `ModelConfig.fused_blocks` (not quantised), the blocks run as
        `fused.fused_blocks` and the logits are None."""
        cfg = self.config
        if x_t.shape != (cfg.horizon, cfg.action_dim):
            raise ValueError(f"x_t must be (H, A) = {(cfg.horizon, cfg.action_dim)}, got {x_t.shape}"
                             " (batch with jax.vmap)")
        dtype = jnp.dtype(cfg.dtype)
        x = self.action_in(x_t.astype(dtype)) + self.action_position.astype(dtype)
        c = nn.swish(self.time_in(time_embedding(t, cfg.width)))
        c = nn.swish(self.time_hidden(c)).astype(jnp.float32)
        modulation = self.time_modulation(c).reshape(6, cfg.width)
        if fused_ok and cfg.fused_blocks and not self.quant_bits and not self.is_initializing():
            x = fused.fused_blocks(cfg)(self.variables["params"]["blocks"], x, ctx.keys, ctx.values,
                                        modulation)
            last_logits = None
        else:
            x, logits = self.blocks(x, ctx.keys, ctx.values, modulation, key_mask)  # (depth, heads, H, S+H)
            last_logits = logits[-1]
        shift, scale = self.final_modulation(c).reshape(2, cfg.width).astype(dtype)
        return _modulate(self.final_norm(x), shift, scale), last_logits

    def _forward(self, ctx: Context, x_t: Array, t: Array, fused_ok: bool = False) -> tuple[Array, Array | None]:
        """Velocity `(H, A)` float32 of the whole chunk (no horizon mask) and the last block's
        attention logits `(heads, H, S + H)` (None with `fused_ok`, see `_features`)."""
        x, logits = self._features(ctx, x_t, t, fused_ok=fused_ok)
        return self.action_out(x).astype(jnp.float32), logits

    def velocity(self, ctx: Context, x_t: Array, t: Array) -> Array:
        """The flow velocity `v(x_t, t) ≈ ε − a` (openpi time: t = 1 noise, t = 0 data).

        Args:
          ctx: `Context` from `encode`.
          x_t: `(H, A)` noisy chunk, normalised action units.
          t: `()` flow time.

        Returns:
          `(H, A)` float32; with `ModelConfig.horizons`, the gated fusion of `horizon_velocities`.
        """
        if self.config.horizons:
            velocities, gates = self.horizon_velocities(ctx, x_t, t)
            return jnp.sum(gates.T[..., None] * velocities, axis=0)
        return self._forward(ctx, x_t, t, fused_ok=True)[0]

    def horizon_velocities(self, ctx: Context, x_t: Array, t: Array) -> tuple[Array, Array]:
        """The Mixture-of-Horizons branches (a model with `ModelConfig.horizons` only) at the noisy
        chunk `x_t` `(H, A)` and flow time `t` `()`.

        Branch m runs the shared transformer with the action keys j ≥ h_m masked, so its first h_m
        outputs depend on `x_t[:h_m]` alone. Its gate logit at position j is `horizon_gate` of its
        final feature there; the weights at j are the softmax over the branches with h_m > j.

        Returns:
          `velocities (M, H, A)` float32 (0 at positions j ≥ h_m) and `gates (H, M)` float32,
          each row summing to 1 over the horizons that cover the position (0 elsewhere).
        """
        cfg = self.config
        if not cfg.horizons:
            raise ValueError("horizon_velocities needs a model trained with ModelConfig.horizons")
        covers = jnp.arange(cfg.horizon)[None, :] < jnp.asarray(cfg.horizons)[:, None]  # (M, H)

        def branch(module, key_mask):
            x, _ = module._features(ctx, x_t, t, key_mask)
            return (module.action_out(x).astype(jnp.float32),
                    module.horizon_gate(x.astype(jnp.float32))[:, 0])

        velocities, logits = nn.vmap(branch, variable_axes={"params": None, OBS_STATS: None},
                                     split_rngs={"params": False}, in_axes=0)(self, covers)
        gates = jax.nn.softmax(jnp.where(covers, logits, -jnp.inf), axis=0)           # (M, H)
        return jnp.where(covers[..., None], velocities, 0.0), gates.T

    def discrete_logits(self, obs: dict) -> Array:
        """The discrete head's class logits `(H, A, action_bins)` float32, from the observation
        alone (a model with `ModelConfig.action_bins` only). Bins: `a3_jax.models.bins`."""
        cfg = self.config
        if not cfg.action_bins:
            raise ValueError("discrete_logits needs a model trained with ModelConfig.action_bins")
        dtype = jnp.dtype(cfg.dtype)
        h = self.discrete_in(self._prefix_tokens(obs).reshape(-1))
        h = nn.gelu(h[None] + self.discrete_position.astype(dtype))                 # (H, width)
        h = nn.gelu(self.discrete_hidden(h))
        logits = self.discrete_out(h).astype(jnp.float32)
        return logits.reshape(cfg.horizon, cfg.action_dim, cfg.action_bins)

    def discrete_actions(self, obs: dict) -> Array:
        """The discrete head's chunk `(H, A)` float32, normalised units: each entry the centre of
        its most likely bin (`bins.decode`)."""
        return bins.decode(self.discrete_logits(obs), self.config.action_bin_range)

    def attention(self, ctx: Context, x_t: Array, t: Array) -> Array:
        """Action→action attention of the last block, `(heads, H, H)`, each row summing to 1, at
        `x_t` `(H, A)` (normalised units) and flow time `t` `()`.

        The block attends jointly over [prefix; actions]; this is the action-key part of its
        softmax renormalised over the action keys (the softmax of the action-action logits), the
        self-attention map an AutoHorizon-style rule reads.
        """
        logits = self._forward(ctx, x_t, t)[1]
        return jax.nn.softmax(logits[..., self.config.prefix_length:], axis=-1)

    def __call__(self, obs: dict, x_t: Array, t: Array) -> Array:
        """`velocity(encode(obs), x_t, t)`; used to initialise every variable at once (the
        discrete head's too, when the config has one)."""
        if self.config.action_bins:
            self.discrete_logits(obs)
        return self.velocity(self.encode(obs), x_t, t)
