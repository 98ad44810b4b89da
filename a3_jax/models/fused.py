"""The action expert's blocks as five Pallas kernels each, for a batch of chunks on one context.

Why: at batch 1–200 chunks a block is about twenty small XLA kernels (layer norm, modulation, the
four products, the prefix-key concatenation, softmax, bias, GELU, gates, residuals), and on a GPU
an A³ decision is ~2600 of them back to back (docs/performance.md). Here each block is

1. `norm_matmul`: layer norm, the adaLN shift and scale, the QKV product and its bias;
2. `attention`: one program per (chunk, head) attends its action queries to the padded prefix
   keys and to the chunk's own action keys (one softmax over both, no concatenation);
3. `matmul_residual`: the output projection, its bias, the attention gate and the residual;
4. `norm_matmul`: layer norm, shift and scale, the MLP's first product, its bias and GELU;
5. `matmul_residual`: the MLP's second product, bias, gate and residual.

The same function as `transformer.ActionBlock` (the einsum path, no key mask, no quantisation), in
the same computation dtype; intermediate sums are float32 (a layer norm's statistics, each product's
accumulator, the softmax), where the reference rounds some of them to the computation dtype, so
bfloat16 outputs agree to bfloat16 rounding, float32 ones to ~1e-6.

When it applies: `fused_blocks(config)` returns the per-chunk block stack
`(weights, x (H, D), prefix_k, prefix_v, modulation (6, D)) -> x (H, D)` with a custom batching
rule. Under `jax.vmap` over the chunks alone, the context, the time modulation and the weights
shared (how `flow.sample` and `verify.reverify` call the velocity), the batch runs through the
kernels; any other batching (an evaluation's environments, each with its own context) and the
unbatched call run `transformer.reference_blocks`, the Flax block stack. Inference only: the
kernels have no derivative rule (training keeps `ModelConfig.fused_blocks` off).

On a GPU the kernels compile through Triton; elsewhere they run in Pallas's interpreter (the same
kernel code, as XLA operations), which is how the CPU tests check them. Whether they beat XLA's
blocks is the card's to say: the first version, on an H200, did not (docs/performance.md), and
`benchmarks/fused_blocks.py time` compares the structures and tiles below on whole decisions.
The constants are read when a program is traced; `commit` is jitted with the policy static, so
after changing one, `jax.clear_caches()` before the next call (as that script does).
"""

import functools
from typing import Any, Callable

import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl

from a3_jax.models.config import ModelConfig

Array = jax.Array

MIN_TOKENS = 16
"""Rows a chunk's tokens (and the prefix's) are padded to, at least: Triton's dot needs 16."""
MAX_BLOCK_ROWS = 64
"""The largest row tile of the matrix kernels (batch · padded tokens rows in all)."""
MIN_PROGRAMS = 128
"""The matrix kernels halve their column tile (down to 32) until the grid has this many programs
(about one per multiprocessor of an H100), so the small batches still stream the weights from
every multiprocessor."""
NUM_WARPS = 4
"""Warps per Triton program."""
UNROLL = True
"""Walk the layer norm's chunks (its statistics, and the products that read the normalised row) in
straight-line code, every load issued at once, instead of a loop whose loads wait on each other
(the first GPU run's `norm_matmul`, ~21 µs a call). The plain products keep their loop: its loads
feed the dots directly, which Triton pipelines."""
SPLIT_NORM = False
"""Normalise in a kernel of its own before each of the two normalised products (seven kernels a
block) instead of inside the product's programs."""
LN_EPS = 1e-6
"""Flax LayerNorm's ε, the reference's."""


def _padded(n: int) -> int:
    return max(MIN_TOKENS, pl.next_power_of_2(n))


def _chunk(width: int) -> int:
    """The column chunk the kernels walk a row of `width` in: the largest power of two ≤ 128
    dividing it (Triton loads power-of-two tiles; with 128 a pipelined stage of the widest tiles,
    64 × 128 inputs and 128 × 128 weights in bfloat16, takes 48 KiB of shared memory)."""
    return min(128, width & -width)


def _tiles(rows: int, cols: int) -> tuple[int, int]:
    """`(block_rows, block_cols)` of a product with `rows` × `cols` outputs (see `MIN_PROGRAMS`)."""
    block_rows = min(MAX_BLOCK_ROWS, rows & -rows)
    block_cols = min(128, cols & -cols)
    while block_cols > 32 and (rows // block_rows) * (cols // block_cols) < MIN_PROGRAMS:
        block_cols //= 2
    return block_rows, block_cols


def _interpret() -> bool:
    return jax.default_backend() != "gpu"


def _compiler_params():
    if _interpret():
        return None
    from jax.experimental.pallas import triton as plgpu
    return plgpu.CompilerParams(num_warps=NUM_WARPS)


def _loop(steps: int, body, init):
    """`lax.fori_loop(0, steps, body, init)`, straight-line with `UNROLL`."""
    if not UNROLL:
        return jax.lax.fori_loop(0, steps, body, init)
    carry = init
    for i in range(steps):
        carry = body(i, carry)
    return carry


def _row_stats(x_ref, chunk: int) -> tuple[Array, Array]:
    """Mean and 1/sqrt(var + ε) `(rows,)` float32 of the rows of `x_ref` (flax's fast variance)."""
    width = x_ref.shape[-1]

    def stats(i, carry):
        total, squares = carry
        xc = x_ref[:, pl.ds(i * chunk, chunk)].astype(jnp.float32)
        return total + jnp.sum(xc, axis=1), squares + jnp.sum(xc * xc, axis=1)

    zero = jnp.zeros((x_ref.shape[0],), jnp.float32)
    total, squares = _loop(width // chunk, stats, (zero, zero))
    mean = total / width
    return mean, jax.lax.rsqrt(jnp.maximum(squares / width - mean * mean, 0.0) + LN_EPS)


def _normalised(x_ref, shift_ref, scale_ref, cols, mean: Array, rstd: Array) -> Array:
    """`LN(x) · (1 + scale) + shift` float32 on the columns `cols` (a `pl.ds`)."""
    h = (x_ref[:, cols].astype(jnp.float32) - mean[:, None]) * rstd[:, None]
    return h * (1.0 + scale_ref[:, cols].astype(jnp.float32)) + shift_ref[:, cols].astype(jnp.float32)


def _gelu(x: Array) -> Array:
    """flax's nn.gelu (tanh approximation)."""
    return 0.5 * x * (1.0 + jnp.tanh(0.7978845608028654 * (x + 0.044715 * x * x * x)))


def _norm_matmul_kernel(x_ref, shift_ref, scale_ref, w_ref, b_ref, o_ref, *, chunk: int, gelu: bool):
    """`o = act((LN(x) · (1 + scale) + shift) @ w + b)` for one `(rows, cols)` tile; x `(rows, D)`."""
    mean, rstd = _row_stats(x_ref, chunk)

    def product(i, acc):
        cols = pl.ds(i * chunk, chunk)
        h = _normalised(x_ref, shift_ref, scale_ref, cols, mean, rstd)
        return acc + jnp.dot(h.astype(w_ref.dtype), w_ref[cols, :], preferred_element_type=jnp.float32)

    acc = _loop(x_ref.shape[-1] // chunk, product, jnp.zeros(o_ref.shape, jnp.float32))
    acc = acc + b_ref[...].astype(jnp.float32)
    o_ref[...] = (_gelu(acc) if gelu else acc).astype(o_ref.dtype)


def _norm_kernel(x_ref, shift_ref, scale_ref, o_ref, *, chunk: int):
    """`o = LN(x) · (1 + scale) + shift` for one block of rows (`SPLIT_NORM`)."""
    mean, rstd = _row_stats(x_ref, chunk)
    for i in range(x_ref.shape[-1] // chunk):
        cols = pl.ds(i * chunk, chunk)
        o_ref[:, cols] = _normalised(x_ref, shift_ref, scale_ref, cols, mean, rstd).astype(o_ref.dtype)


def _matmul_kernel(a_ref, w_ref, b_ref, *refs, chunk: int, gelu: bool = False):
    """`o = act(a @ w + b)` (refs `(o,)`) or `o = x + gate · (a @ w + b)` (refs `(gate, x, o)`) for
    one `(rows, cols)` tile; a `(rows, K)`."""

    def product(i, acc):
        rows = pl.ds(i * chunk, chunk)
        return acc + jnp.dot(a_ref[:, rows], w_ref[rows, :], preferred_element_type=jnp.float32)

    o_ref = refs[-1]
    acc = jax.lax.fori_loop(0, a_ref.shape[-1] // chunk, product, jnp.zeros(o_ref.shape, jnp.float32))
    acc = acc + b_ref[...].astype(jnp.float32)
    if len(refs) == 3:
        gate_ref, x_ref, _ = refs
        acc = x_ref[...].astype(jnp.float32) + gate_ref[...].astype(jnp.float32) * acc
    elif gelu:
        acc = _gelu(acc)
    o_ref[...] = acc.astype(o_ref.dtype)


def _attention_kernel(q_ref, k_ref, v_ref, pk_ref, pv_ref, o_ref, *, tokens: int, prefix: int):
    """One chunk's one head: its (padded) action queries over the prefix keys and its own action
    keys, one softmax over both; padded keys (≥ `prefix` of the prefix, ≥ `tokens` of the actions)
    are masked."""
    q = q_ref[...]
    scale = 1.0 / float(q.shape[-1]) ** 0.5
    to_prefix = jnp.dot(q, pk_ref[...].T, preferred_element_type=jnp.float32) * scale
    to_actions = jnp.dot(q, k_ref[...].T, preferred_element_type=jnp.float32) * scale
    to_prefix = jnp.where(jnp.arange(pk_ref.shape[0])[None, :] < prefix, to_prefix, -jnp.inf)
    to_actions = jnp.where(jnp.arange(k_ref.shape[0])[None, :] < tokens, to_actions, -jnp.inf)
    top = jnp.maximum(jnp.max(to_prefix, axis=1), jnp.max(to_actions, axis=1))[:, None]
    p_prefix, p_actions = jnp.exp(to_prefix - top), jnp.exp(to_actions - top)
    total = jnp.sum(p_prefix, axis=1) + jnp.sum(p_actions, axis=1)
    dtype = v_ref.dtype
    out = (jnp.dot(p_prefix.astype(dtype), pv_ref[...], preferred_element_type=jnp.float32)
           + jnp.dot(p_actions.astype(dtype), v_ref[...], preferred_element_type=jnp.float32))
    o_ref[...] = (out / total[:, None]).astype(o_ref.dtype)


def _norm_matmul(x: Array, mods: Array, shift: int, w: Array, b: Array, layer: int, gelu: bool) -> Array:
    """`x (M, D)`, `mods (depth, 6, D)` (rows `shift`, `shift + 1`: shift and scale), `w (depth, D, N)`,
    `b (depth, 1, N)` → `(M, N)` in x's dtype."""
    rows, width = x.shape
    cols = w.shape[-1]
    block_rows, block_cols = _tiles(rows, cols)
    modulation = [pl.BlockSpec((None, 1, width), lambda i, *_: (layer, shift, 0)),
                  pl.BlockSpec((None, 1, width), lambda i, *_: (layer, shift + 1, 0))]
    if SPLIT_NORM:
        h = pl.pallas_call(
            functools.partial(_norm_kernel, chunk=_chunk(width)), grid=(rows // block_rows,),
            in_specs=[pl.BlockSpec((block_rows, width), lambda i: (i, 0))] + modulation,
            out_specs=pl.BlockSpec((block_rows, width), lambda i: (i, 0)),
            out_shape=jax.ShapeDtypeStruct(x.shape, x.dtype),
            compiler_params=_compiler_params(), interpret=_interpret(), name="block_norm",
        )(x, mods, mods)
        return _matmul(h, w, b, layer, gelu=gelu)
    return pl.pallas_call(
        functools.partial(_norm_matmul_kernel, chunk=_chunk(width), gelu=gelu),
        grid=(rows // block_rows, cols // block_cols),
        in_specs=[pl.BlockSpec((block_rows, width), lambda i, j: (i, 0))] + modulation +
                 [pl.BlockSpec((None, width, block_cols), lambda i, j: (layer, 0, j)),
                  pl.BlockSpec((None, 1, block_cols), lambda i, j: (layer, 0, j))],
        out_specs=pl.BlockSpec((block_rows, block_cols), lambda i, j: (i, j)),
        out_shape=jax.ShapeDtypeStruct((rows, cols), x.dtype),
        compiler_params=_compiler_params(), interpret=_interpret(), name="norm_matmul",
    )(x, mods, mods, w, b)


def _matmul(a: Array, w: Array, b: Array, layer: int, gelu: bool = False,
            residual: tuple[Array, int, Array] | None = None) -> Array:
    """`act(a @ w[layer] + b[layer])`, or with `residual = (mods, gate, x)`
    `x + mods[layer, gate] · (a @ w[layer] + b[layer])`: a `(M, K)`, w `(depth, K, N)`, x `(M, N)`."""
    rows, inner = a.shape
    cols = w.shape[-1]
    block_rows, block_cols = _tiles(rows, cols)
    in_specs = [pl.BlockSpec((block_rows, inner), lambda i, j: (i, 0)),
                pl.BlockSpec((None, inner, block_cols), lambda i, j: (layer, 0, j)),
                pl.BlockSpec((None, 1, block_cols), lambda i, j: (layer, 0, j))]
    operands = [a, w, b]
    if residual is not None:
        mods, gate, x = residual
        in_specs += [pl.BlockSpec((None, 1, block_cols), lambda i, j: (layer, gate, j)),
                     pl.BlockSpec((block_rows, block_cols), lambda i, j: (i, j))]
        operands += [mods, x]
    return pl.pallas_call(
        functools.partial(_matmul_kernel, chunk=_chunk(inner), gelu=gelu),
        grid=(rows // block_rows, cols // block_cols), in_specs=in_specs,
        out_specs=pl.BlockSpec((block_rows, block_cols), lambda i, j: (i, j)),
        out_shape=jax.ShapeDtypeStruct((rows, cols), a.dtype),
        compiler_params=_compiler_params(), interpret=_interpret(),
        name="matmul_residual" if residual is not None else "matmul",
    )(*operands)


def _attention(qkv: Array, prefix_k: Array, prefix_v: Array, layer: int, tokens: int, prefix: int) -> Array:
    """qkv `(B, T, 3, heads, hd)` (T padded tokens), prefix keys and values `(depth, S', heads, hd)`
    (S' padded) → the attended values `(B, T, heads, hd)`."""
    batch, padded, _, heads, head_dim = qkv.shape
    s_pad = prefix_k.shape[1]

    def part(index):
        return pl.BlockSpec((None, padded, None, None, head_dim), lambda b, h: (b, 0, index, h, 0))

    context = pl.BlockSpec((None, s_pad, None, head_dim), lambda b, h: (layer, 0, h, 0))
    return pl.pallas_call(
        functools.partial(_attention_kernel, tokens=tokens, prefix=prefix),
        grid=(batch, heads),
        in_specs=[part(0), part(1), part(2), context, context],
        out_specs=pl.BlockSpec((None, padded, None, head_dim), lambda b, h: (b, 0, h, 0)),
        out_shape=jax.ShapeDtypeStruct((batch, padded, heads, head_dim), qkv.dtype),
        compiler_params=_compiler_params(), interpret=_interpret(), name="block_attention",
    )(qkv, qkv, qkv, prefix_k, prefix_v)


def batched_blocks(config: ModelConfig, weights: Any, x: Array, prefix_k: Array, prefix_v: Array,
                   modulation: Array) -> Array:
    """The block stack on a batch of chunks sharing one context, through the kernels.

    Args:
      config: the model's config (width D, depth, heads, dtype).
      weights: the blocks' parameters as `ActionExpert` stores them (stacked on a leading depth
        axis: `qkv`, `out`, `mlp_in`, `mlp_out` kernels and biases, the `modulation` tables).
      x: `(B, H, D)` action tokens in the computation dtype.
      prefix_k, prefix_v: `(depth, S, heads, hd)`, the context's keys and values.
      modulation: `(6, D)` float32, the time path's shared (shift, scale, gate) × 2.

    Returns:
      `(B, H, D)` tokens after the last block, in the computation dtype.
    """
    dtype = jnp.dtype(config.dtype)
    batch, tokens, width = x.shape
    depth, prefix = prefix_k.shape[:2]
    padded, s_pad = _padded(tokens), _padded(prefix)
    heads, head_dim = config.heads, config.head_dim

    def stacked(module, shape):
        return (weights[module]["kernel"].astype(dtype).reshape((depth,) + shape),
                weights[module]["bias"].astype(dtype).reshape(depth, 1, shape[-1]))

    qkv_w, qkv_b = stacked("qkv", (width, 3 * width))
    out_w, out_b = stacked("out", (width, width))
    in_w, in_b = stacked("mlp_in", (width, config.mlp_ratio * width))
    mlp_w, mlp_b = stacked("mlp_out", (config.mlp_ratio * width, width))
    mods = (modulation[None] + weights["modulation"]).astype(dtype)                     # (depth, 6, D)
    context_pad = ((0, 0), (0, s_pad - prefix), (0, 0), (0, 0))
    keys = jnp.pad(prefix_k.astype(dtype), context_pad)
    values = jnp.pad(prefix_v.astype(dtype), context_pad)

    h = jnp.pad(x.astype(dtype), ((0, 0), (0, padded - tokens), (0, 0))).reshape(batch * padded, width)
    for layer in range(depth):
        qkv = _norm_matmul(h, mods, 0, qkv_w, qkv_b, layer, gelu=False)
        attended = _attention(qkv.reshape(batch, padded, 3, heads, head_dim), keys, values, layer,
                              tokens, prefix)
        h = _matmul(attended.reshape(batch * padded, width), out_w, out_b, layer, residual=(mods, 2, h))
        hidden = _norm_matmul(h, mods, 3, in_w, in_b, layer, gelu=True)
        h = _matmul(hidden, mlp_w, mlp_b, layer, residual=(mods, 5, h))
    return h.reshape(batch, padded, width)[:, :tokens]


def fused_blocks(config: ModelConfig) -> Callable:
    """The per-chunk block stack `(weights, x (H, D), prefix_k, prefix_v, modulation) -> (H, D)`
    that runs `batched_blocks` when vmapped over `x` alone and `transformer.reference_blocks` (the
    Flax stack) otherwise (see the module docstring). The module's tile and loop constants are read
    here, when a program is traced (JAX caches what a custom batching rule traces, so they are part
    of the cache key)."""
    return _fused_blocks(config, (MAX_BLOCK_ROWS, MIN_PROGRAMS, NUM_WARPS, UNROLL, SPLIT_NORM))


@functools.lru_cache(maxsize=None)
def _fused_blocks(config: ModelConfig, settings: tuple) -> Callable:
    from a3_jax.models.transformer import reference_blocks  # the module that imports this one
    reference = functools.partial(reference_blocks, config)

    @jax.custom_batching.custom_vmap
    def blocks(weights, x, prefix_k, prefix_v, modulation):
        return reference(weights, x, prefix_k, prefix_v, modulation)

    @blocks.def_vmap
    def rule(axis_size, in_batched, weights, x, prefix_k, prefix_v, modulation):
        weights_batched, x_batched, *shared = in_batched
        if x_batched and not any(jax.tree.leaves(weights_batched)) and not any(shared):
            return _batched_once(config, settings)(weights, x, prefix_k, prefix_v, modulation), True
        return _vmapped(reference, axis_size, in_batched, (weights, x, prefix_k, prefix_v, modulation))

    return blocks


def _vmapped(fn: Callable, axis_size: int, in_batched, args: tuple) -> tuple[Array, bool]:
    """A custom batching rule's fallback: `fn` vmapped over the arguments `in_batched` marks (their
    batch axis leading, as the rule receives them); the output batched."""
    axes = jax.tree.map(lambda batched: 0 if batched else None, tuple(in_batched))
    return jax.vmap(fn, in_axes=axes, axis_size=axis_size)(*args), True


@functools.lru_cache(maxsize=None)
def _batched_once(config: ModelConfig, settings: tuple) -> Callable:
    """`batched_blocks` for one batch; vmapped again (each batch element with its own context),
    it falls back to the reference vmapped twice rather than stacking kernel grids."""
    from a3_jax.models.transformer import reference_blocks
    reference = functools.partial(reference_blocks, config)

    @jax.custom_batching.custom_vmap
    def run(weights, x, prefix_k, prefix_v, modulation):
        return batched_blocks(config, weights, x, prefix_k, prefix_v, modulation)

    @run.def_vmap
    def rule(axis_size, in_batched, weights, x, prefix_k, prefix_v, modulation):
        inner = jax.vmap(reference, in_axes=(None, 0, None, None, None))
        return _vmapped(inner, axis_size, in_batched, (weights, x, prefix_k, prefix_v, modulation))

    return run
