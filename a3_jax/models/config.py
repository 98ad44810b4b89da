"""`ModelConfig`: the shape of the reference action expert, its presets, and its JSON form.

The config is a frozen dataclass of Python scalars, so it is hashable (the policy built from it is
a static argument of jitted functions) and serialises to JSON exactly (checkpoints store it).
"""

import dataclasses
from typing import Any

DTYPES = ("float32", "bfloat16", "float16")
"""Computation dtypes a config may name; parameters are always stored in float32."""
ATTENTIONS = ("einsum", "xla", "cudnn")
"""How a block computes its attention: `einsum` (explicit products and softmax, the reference),
`xla` (`jax.nn.dot_product_attention`'s XLA implementation), `cudnn` (its fused cuDNN kernel: one
kernel for the products and the softmax; NVIDIA GPUs, 16-bit dtypes)."""


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """Architecture of `ActionExpert` (see `a3_jax.models.transformer`).

    Attributes:
      horizon: H, the number of action tokens (predicted chunk length).
      action_dim: A, action dimensions (the last `gripper_dims` of them are gripper commands);
        0 = "take it from the data" (filled in by `a3_jax.train.fit`).
      obs_dim: dimensions of the state vector the model reads. 0 = "take it from the data".
      pad_obs: whether shorter state vectors are zero-padded to `obs_dim` (a multi-task model whose
        tasks' states differ in length, trained on zero-padded states; `a3_jax.train.fit` sets it
        when the data needs it). False: a state must have exactly `obs_dim` entries.
      num_tasks: size of the task-embedding table (1 for a single-task policy); 0 = from the data.
      width: token width d.
      depth: number of action-expert blocks (each has its own cross-attention into the prefix).
      heads: attention heads; `width % heads == 0`.
      mlp_ratio: hidden width of each block's MLP is `mlp_ratio · width`.
      prefix_tokens: P, observation tokens made from the state; the prefix is P + 1 tokens long
        (the task-embedding token is the last).
      dtype: computation dtype, one of `DTYPES` (parameters stay float32, softmax runs in float32).
      horizons: the Mixture-of-Horizons option (`a3_jax.models.transformer`, Jing et al. 2025):
        increasing chunk lengths h_1 < … < h_M = H; the shared transformer predicts each horizon's
        chunk from its first h_m actions alone and a linear gate fuses them into the velocity.
        Empty (the default): one horizon, H.
      action_bins: the discrete action head of the AdaHorizon option (EverydayVLA, 2025): bins per
        action dimension of a classifier over the normalised range `[−action_bin_range,
        action_bin_range]`, trained beside the flow; 0 (the default): no discrete head.
      action_bin_range: half-width of the binned range, normalised units (data std), default 3.
      unroll_depth: compile the `depth` blocks as straight-line code instead of a loop over the
        stacked weights (the same parameters and function; on a GPU the loop's per-block launches
        go, at a compile time growing with depth). A compile choice, not part of the architecture.
      attention: one of `ATTENTIONS`, how the blocks compute attention (the same function; the
        attention maps `ActionExpert.attention` returns are always the explicit ones). A compile
        choice too.
      fused_blocks: compute the blocks of a batched velocity call (vmapped over chunks that share
        one context and flow time: A³'s K samples and 2H verification queries) with
        `a3_jax.models.fused`'s Pallas kernels, five a block instead of about twenty XLA ones (the
        same function to the computation dtype's rounding). Inference only (no derivatives); an
        unbatched call, another batching, a quantised verifier or a Mixture-of-Horizons model run
        the ordinary blocks. A compile choice too.

    The options default to off, and `to_dict` leaves out every option at its default, so the
    configs of models without them read and compare exactly as they did before the fields existed.
    """

    horizon: int = 10
    action_dim: int = 0
    obs_dim: int = 0
    pad_obs: bool = False
    num_tasks: int = 0
    width: int = 128
    depth: int = 4
    heads: int = 4
    mlp_ratio: int = 4
    prefix_tokens: int = 4
    dtype: str = "float32"
    horizons: tuple[int, ...] = ()
    action_bins: int = 0
    action_bin_range: float = 3.0
    unroll_depth: bool = False
    attention: str = "einsum"
    fused_blocks: bool = False

    @property
    def head_dim(self) -> int:
        return self.width // self.heads

    @property
    def prefix_length(self) -> int:
        """Tokens in the observation prefix: P state tokens plus one task token."""
        return self.prefix_tokens + 1

    @property
    def complete(self) -> bool:
        """Whether the data-dependent sizes (action_dim, obs_dim, num_tasks) are all set."""
        return self.action_dim > 0 and self.obs_dim > 0 and self.num_tasks > 0

    def validate(self, require_complete: bool = True) -> "ModelConfig":
        """Raises `ValueError` naming the offending field; returns `self` so calls can chain."""
        for name in ("horizon", "width", "depth", "heads", "mlp_ratio", "prefix_tokens"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"ModelConfig.{name} must be a positive int, got {value!r}")
        for name in ("action_dim", "obs_dim", "num_tasks"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 0:
                raise ValueError(f"ModelConfig.{name} must be an int >= 0, got {value!r}")
        if require_complete and not self.complete:
            raise ValueError(
                "ModelConfig needs action_dim, obs_dim and num_tasks > 0 (a3_jax.train.fit fills "
                f"them from the data); got action_dim={self.action_dim}, obs_dim={self.obs_dim}, "
                f"num_tasks={self.num_tasks}")
        if self.width % self.heads:
            raise ValueError(f"ModelConfig.width ({self.width}) must be divisible by heads "
                             f"({self.heads})")
        if self.dtype not in DTYPES:
            raise ValueError(f"ModelConfig.dtype must be one of {DTYPES}, got {self.dtype!r}")
        if self.attention not in ATTENTIONS:
            raise ValueError(f"ModelConfig.attention must be one of {ATTENTIONS}, got {self.attention!r}")
        if self.attention == "cudnn" and self.dtype == "float32":
            raise ValueError("ModelConfig.attention='cudnn' needs a 16-bit dtype (bfloat16 or float16); "
                             "cuDNN's fused attention does not take float32")
        for name in ("pad_obs", "unroll_depth", "fused_blocks"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"ModelConfig.{name} must be true or false, got {getattr(self, name)!r}")
        horizons = self.horizons
        if not isinstance(horizons, tuple) or (horizons and (
                len(horizons) < 2 or any(not isinstance(h, int) or isinstance(h, bool) for h in horizons)
                or list(horizons) != sorted(set(horizons)) or horizons[0] < 1
                or horizons[-1] != self.horizon)):
            raise ValueError(f"ModelConfig.horizons must be empty or a tuple of at least two increasing "
                             f"ints in 1…{self.horizon} ending at horizon={self.horizon}, got {horizons!r}")
        if not isinstance(self.action_bins, int) or isinstance(self.action_bins, bool) or \
                self.action_bins < 0 or self.action_bins == 1:
            raise ValueError(f"ModelConfig.action_bins must be 0 (no discrete head) or an int ≥ 2, "
                             f"got {self.action_bins!r}")
        if not isinstance(self.action_bin_range, (int, float)) or not self.action_bin_range > 0:
            raise ValueError(f"ModelConfig.action_bin_range must be a number > 0, got "
                             f"{self.action_bin_range!r}")
        return self

    def to_dict(self) -> dict[str, Any]:
        """The fields as a JSON-ready dict (`horizons` as a list); each of `OPTIONAL` only when it
        differs from its default, so that the configs of models without those options read and
        compare exactly as they did before the fields existed."""
        out = dataclasses.asdict(self)
        out["horizons"] = list(self.horizons)
        for name, default in OPTIONAL.items():
            if getattr(self, name) == default:
                del out[name]
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "ModelConfig":
        """Inverse of `to_dict`; unknown or missing keys are an error (no silent defaults), except
        the `OPTIONAL` ones, absent at their defaults."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown, missing = set(data) - names, names - set(data) - set(OPTIONAL)
        if unknown or missing:
            raise ValueError(f"ModelConfig fields do not match: unknown {sorted(unknown)}, "
                             f"missing {sorted(missing)}")
        data = dict(data)
        if isinstance(data.get("horizons"), list):
            data["horizons"] = tuple(data["horizons"])
        return cls(**data).validate(require_complete=False)


OPTIONAL = {"pad_obs": False, "horizons": (), "action_bins": 0, "action_bin_range": 3.0, "unroll_depth": False,
            "attention": "einsum", "fused_blocks": False}
"""Fields `to_dict` leaves out at these defaults (and `from_dict` takes as absent)."""


PRESETS: dict[str, ModelConfig] = {
    # For tests and CI: compiles and trains in seconds.
    "tiny": ModelConfig(width=32, depth=2, heads=2, mlp_ratio=2, prefix_tokens=2),
    # The bundled policies: about 0.9 M parameters, ~900 training samples/s on a 2-core CPU.
    "small": ModelConfig(width=128, depth=4, heads=4, mlp_ratio=2, prefix_tokens=4),
    # A realistic action-expert size for the GPU (about 77 M parameters), bf16 compute.
    "large": ModelConfig(width=768, depth=8, heads=12, mlp_ratio=4, prefix_tokens=8,
                         dtype="bfloat16"),
}


def preset(name: str, **overrides: Any) -> ModelConfig:
    """Returns the named preset (`tiny`, `small`, `large`) with `overrides` applied."""
    if name not in PRESETS:
        raise ValueError(f"unknown model preset {name!r}; choose from {sorted(PRESETS)}")
    return dataclasses.replace(PRESETS[name], **overrides).validate(require_complete=False)
