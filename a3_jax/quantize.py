"""Simulated integer quantisation of a model's linear layers: the paper's W4A4 verifier.

The paper verifies with "a W4A4-quantized action generator" (4-bit weights and activations) while the
full-precision model samples the candidates. `dot_general(bits)` is a drop-in for `lax.dot_general`
that rounds both operands to `bits`-bit symmetric integers before multiplying: the left operand
(activations) with one scale per row (token), the right one (weights) with one scale per output
channel, each scale the largest magnitude over the contracted dimensions. Round to nearest, no
clipping search, no rotation: the plainest W·A· scheme. A linen module passes it as the
`dot_general` of its `Dense` layers (`a3_jax.models.transformer.ActionExpert`'s `quant_bits`).

The integers are simulated ("fake quantisation": the rounded values are multiplied in the model's
float dtype), so this measures what quantisation does to A³'s decisions, not its speed. Speed would
need integer kernels: the H100 and H200 (Hopper) have int8 tensor-core instructions but no int4 ones,
and a decision at batch 1 is bound by kernel launches, not by the weights' bytes
(docs/performance.md).
"""

from collections.abc import Sequence

import jax
import jax.numpy as jnp

Array = jax.Array


def _check_bits(bits) -> None:
    if not (isinstance(bits, int) and 2 <= bits <= 16):
        raise ValueError(f"bits must be an int in 2…16, got {bits!r}")


def fake_quantize(x: Array, bits: int, axes: Sequence[int]) -> Array:
    """`x` rounded to `bits`-bit symmetric integers and scaled back, one scale per slice.

    Args:
      x: any float array.
      bits: 2 … 16; the integers are −(2^{bits−1} − 1) … 2^{bits−1} − 1.
      axes: the axes each scale spans (its maximum magnitude is mapped to the largest integer).

    Returns:
      An array like `x` (same dtype), every slice a multiple of its scale; all-zero slices stay 0.
    """
    _check_bits(bits)
    levels = float(2 ** (bits - 1) - 1)
    wide = x.astype(jnp.float32)
    peak = jnp.max(jnp.abs(wide), axis=tuple(axes), keepdims=True)
    scale = jnp.where(peak > 0, peak / levels, 1.0)
    return (jnp.clip(jnp.round(wide / scale), -levels, levels) * scale).astype(x.dtype)


def dot_general(bits: int):
    """A `lax.dot_general` whose operands are first rounded to `bits` bits (`fake_quantize`): each row
    of the left operand and each output column of the right one over the contracted dimensions."""
    _check_bits(bits)

    def quantized(lhs, rhs, dimension_numbers, precision=None, preferred_element_type=None, **kwargs):
        (lhs_contract, rhs_contract), _ = dimension_numbers
        return jax.lax.dot_general(fake_quantize(lhs, bits, lhs_contract),
                                   fake_quantize(rhs, bits, rhs_contract), dimension_numbers, precision=precision,
                                   preferred_element_type=preferred_element_type, **kwargs)

    return quantized
