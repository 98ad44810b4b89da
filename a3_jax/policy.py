"""The policy protocol A³ needs, action normalisation, and the Flax adapters (linen and nnx).

A policy is split the way π0 is: `encode` turns an observation into a context once per decision
(π0's cached VLM prefix; here an observation encoder), and `velocity` is the action expert, called
`K·num_steps + 2H·verify_steps` times per decision on that one context.
"""

import dataclasses
from typing import Any, NamedTuple, Protocol, runtime_checkable

import flax.linen as nn
import jax
import jax.numpy as jnp

Array = jax.Array


class Normalization(NamedTuple):
    """Per-dimension action statistics: the policy works in `â = (a − mean) / std`.

    `std` is also A³'s default acceptance threshold δ (in execution units), so δ = 1 in normalised
    units. Both fields are `(A,)` float32.
    """

    mean: Array
    std: Array

    @classmethod
    def identity(cls, action_dim: int) -> "Normalization":
        """Mean 0, std 1 over `action_dim` dimensions: normalised units are execution units."""
        return cls(jnp.zeros((action_dim,), jnp.float32), jnp.ones((action_dim,), jnp.float32))

    def normalize(self, actions: Array) -> Array:
        """`(…, A)` actions in execution units to normalised units, same shape."""
        return (actions - self.mean) / self.std

    def denormalize(self, actions: Array) -> Array:
        """`(…, A)` actions in normalised units back to execution units, same shape."""
        return actions * self.std + self.mean


@runtime_checkable
class FlowPolicy(Protocol):
    """What A³ needs from a flow-matching action-chunking policy.

    Required: `horizon` (H) and `action_dim` (A), Python ints; `encode(params, obs) -> ctx` (any
    pytree, computed once per decision); `velocity(params, ctx, x_t (H, A), t ()) -> (H, A)` in
    normalised action units and openpi's time convention (see `a3_jax.flow`).

    Optional, found by attribute: `normalization(params) -> Normalization` (identity if absent);
    `mode_scale` (float: the calibrated unit of A³'s ε and τ, see `a3_jax.calibrate`);
    `default_horizon` (int: the execution horizon fixed in advance, the paper's "Original").
    Implementations must be hashable (they are static arguments of jitted functions).
    """

    horizon: int
    action_dim: int

    def encode(self, params: Any, obs: Any) -> Any:
        """One observation to the context every velocity call of the decision reads (a pytree)."""

    def velocity(self, params: Any, ctx: Any, x_t: Array, t: Array) -> Array:
        """The flow's velocity `(H, A)` at the noisy chunk `x_t` `(H, A)` and time `t` `()`
        (normalised action units; t = 1 noise, t = 0 data)."""


def normalization(policy: FlowPolicy, params: Any) -> Normalization:
    """The policy's action normalisation (`(A,)` mean and std), or the identity when it defines none."""
    fn = getattr(policy, "normalization", None)
    return Normalization.identity(policy.action_dim) if fn is None else fn(params)


class PolicyParams(NamedTuple):
    """Parameters of a `FlaxPolicy` or `NnxPolicy`: the module's variables (a pytree: linen's
    variable dict, nnx's `State`) and the action normalisation (`(A,)` mean and std)."""

    variables: Any
    normalization: Normalization


@dataclasses.dataclass(frozen=True, kw_only=True)
class _ModuleAdapter:
    """What the linen and nnx adapters share: the optional settings (keyword-only: the module's
    method names, `mode_scale`, `default_horizon`) and their checks, the protocol's methods over
    `_apply(params, method, *args)`, and each optional capability (`OPTIONAL_METHODS`) only when a
    method is named for it."""

    encode_method: str = "encode"
    velocity_method: str = "velocity"
    attention_method: str | None = None
    horizons_method: str | None = None
    discrete_method: str | None = None
    mode_scale: float | None = None
    default_horizon: int | None = None

    def __post_init__(self):
        if self.mode_scale is not None and not self.mode_scale > 0:
            raise ValueError(f"mode_scale must be > 0, got {self.mode_scale}")
        if self.default_horizon is not None and not 1 <= self.default_horizon <= self.horizon:
            raise ValueError(f"default_horizon must be in 1…{self.horizon}, got {self.default_horizon}")

    def encode(self, params: PolicyParams, obs: Any) -> Any:
        return self._apply(params, self.encode_method, obs)

    def velocity(self, params: PolicyParams, ctx: Any, x_t: Array, t: Array) -> Array:
        return self._apply(params, self.velocity_method, ctx, x_t, t)

    def normalization(self, params: PolicyParams) -> Normalization:
        return params.normalization

    def __getattr__(self, name: str):
        # An optional capability exists only when the module names its method, so that strategies
        # can discover it with `hasattr`.
        method = self.__dict__.get(OPTIONAL_METHODS.get(name, ""))
        if method is not None:
            def capability(params: PolicyParams, *args: Any) -> Any:
                return self._apply(params, method, *args)
            capability.__name__ = name
            return capability
        raise AttributeError(name)


OPTIONAL_METHODS = {"attention": "attention_method", "horizon_velocities": "horizons_method",
                    "discrete_actions": "discrete_method"}
"""The optional capabilities of a module adapter and the fields that name their module methods."""


@dataclasses.dataclass(frozen=True)
class FlaxPolicy(_ModuleAdapter):
    """Turns a Flax linen module into a `FlowPolicy`.

    The module must provide two methods (names configurable): `encode(obs) -> ctx` and
    `velocity(ctx, x_t (H, A), t ()) -> (H, A)` (normalised action units, openpi's time: t = 1
    noise, t = 0 data). Optional capabilities, each present on the policy only when its method is
    named (so strategies discover them with `hasattr`): `attention(params, ctx, x_t, t) -> (heads,
    H, H)` (`attention_method`), `horizon_velocities(params, ctx, x_t, t)` (`horizons_method`, a
    Mixture-of-Horizons model) and `discrete_actions(params, obs)` (`discrete_method`, a model with
    a discrete action head), and `quantized(bits) -> FlaxPolicy` when the module has a `quant_bits`
    field (`A3Config.verifier_bits`). Params are a `PolicyParams`. A π0/openpi-style model plugs in
    the same way: its VLM prefix KV cache is the context and its action expert is `velocity`.
    """

    module: nn.Module
    horizon: int
    action_dim: int

    def _apply(self, params: PolicyParams, method: str, *args) -> Any:
        return self.module.apply(params.variables, *args, method=method)

    def __getattr__(self, name: str):
        # `quantized(bits)`, only for a module with a `quant_bits` field (the bundled ActionExpert):
        # the same policy with its linear layers quantised, A3Config.verifier_bits's verifier.
        module = self.__dict__.get("module")
        if name == "quantized" and "quant_bits" in getattr(type(module), "__dataclass_fields__", {}):
            def quantized(bits: int) -> "FlaxPolicy":
                return dataclasses.replace(self, module=module.clone(quant_bits=bits))
            return quantized
        return super().__getattr__(name)


@dataclasses.dataclass(frozen=True)
class NnxPolicy(_ModuleAdapter):
    """Turns a Flax nnx module into a `FlowPolicy`; build it with `from_nnx`.

    An nnx module carries its weights, a policy must be hashable and weightless (a static argument
    of `jit`), so the module is split (`nnx.split`): the static `graphdef` lives here, the
    `nnx.State` is `params.variables` (a pytree, so it can be trained, vmapped and checkpointed;
    it holds every variable of the module, weights and any RNG or batch statistics), and every call
    merges the two. The module's methods are as `FlaxPolicy`'s: `encode(obs) ->
    ctx`, `velocity(ctx, x_t (H, A), t ()) -> (H, A)`, and the optional capabilities.
    """

    graphdef: Any  # flax.nnx.GraphDef
    horizon: int
    action_dim: int

    def _apply(self, params: PolicyParams, method: str, *args) -> Any:
        from flax import nnx  # noqa: PLC0415  (nnx only for those who use it: it costs ~1 s to import)

        return getattr(nnx.merge(self.graphdef, params.variables), method)(*args)


def from_nnx(module: Any, horizon: int, action_dim: int,
             normalization: Normalization | None = None, **options) -> tuple[NnxPolicy, PolicyParams]:
    """An nnx module as a `FlowPolicy` and its params: `(NnxPolicy, PolicyParams(state, normalization))`.

    `module`: an `nnx.Module` with `encode(obs)` and `velocity(ctx, x_t (H, A), t ())`, put in the
    mode it should decide in first (e.g. `module.eval()` for dropout or batch norm). `normalization`:
    the per-dimension action statistics, `(A,)` each (identity if None). `options`: `NnxPolicy`'s
    optional fields (method names, `mode_scale`, `default_horizon`). The module is not kept: later
    changes to it do not reach the policy, whose weights are the returned params.
    """
    from flax import nnx  # noqa: PLC0415

    if not isinstance(module, nnx.Module):
        raise ValueError(f"from_nnx takes a flax.nnx.Module, got {type(module).__name__}")
    graphdef, state = nnx.split(module)
    norm = Normalization.identity(action_dim) if normalization is None else normalization
    return NnxPolicy(graphdef, horizon, action_dim, **options), PolicyParams(state, norm)
