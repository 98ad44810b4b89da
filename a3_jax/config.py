"""`A3Config`: A³'s settings, one frozen dataclass shared by `commit`, the strategies and the spec grammar.

Defaults follow the paper; `A3Config.paper()` and `A3Config.released()` are the two named presets
(the strategy names `a3-paper`, `a3-released`, see `a3_jax.strategies.spec`).
"""

import dataclasses
import numbers
from typing import Any

from a3_jax import cluster, integrate, verify

CONSENSUS = ("mode", "mahalanobis")
MODE_SCALES = ("auto", "policy", "decision", "fixed")
_INTS = ("num_samples", "num_steps", "verify_steps", "window", "gripper_dims", "min_horizon",
         "suffix_rounds", "verifier_bits", "devices")
_REALS = ("temperature", "cluster_threshold", "distance_scale", "delta_scale", "max_guidance")
_STRS = ("cluster_method", "mode_scale", "medoid", "rotation", "consensus", "verification",
         "inpainting", "checks")
_BOOLS = ("absolute", "bonus_action", "shared_verify_noise", "unroll")


def _is_int(x) -> bool:
    return isinstance(x, numbers.Integral) and not isinstance(x, bool)


def _is_real(x) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def _type_problem(config: "A3Config") -> str | None:
    """The first field of the wrong type, as a message; None if every field has its type."""
    for names, ok, kind in ((_INTS, _is_int, "an int"), (_REALS, _is_real, "a number"),
                            (_STRS, lambda x: isinstance(x, str), "a string"),
                            (_BOOLS, lambda x: isinstance(x, bool), "true or false")):
        for name in names:
            if not ok(getattr(config, name)):
                return f"{name} must be {kind}, got {getattr(config, name)!r}"
    if not (config.max_horizon is None or _is_int(config.max_horizon)):
        return f"max_horizon must be an int or None, got {config.max_horizon!r}"
    return None


@dataclasses.dataclass(frozen=True)
class A3Config:
    """A³ settings; frozen and hashable, a static argument of `commit`. Defaults follow the paper.

    Attributes:
      num_samples: K, candidate chunks (paper: 8).
      num_steps: Euler steps to sample each candidate.
      verify_steps: Euler steps of each verification query (paper: 5 for π0/π0.5; `released()`: 10).
      window: w, the time-alignment window of the distance, in steps (≥ 0).
      temperature: τ of the cluster score `S_c = p_c·exp(−Disp(c)/τ)`, in units of the mode scale
        (see `a3_jax.commit.mode_scale`); Disp is the mean pairwise D̄ of the cluster (see `a3_jax.cluster`). The
        default τ = 2ε makes a pair at the linking threshold outscore a singleton (2·e^{−1/2} > 1).
      cluster_method: `"components"` (single linkage: connected components of `D̄ ≤ ε`),
        `"average"` (average-linkage agglomerative merging while the closest pair is ≤ ε) or
        `"none"` (no clustering: every finite sample in one mode, the paper's medoid and R_j over
        all K; the ablation "consensus without clustering"; ε and τ unused).
      cluster_threshold: ε, in units of the mode scale: samples whose mean per-step squared
        separation D̄ is within ε typical nearest-neighbour distances share a mode.
      mode_scale: the unit of ε and τ. `"policy"`: the policy's calibrated typical nearest-neighbour
        D̄ between its own K samples (`policy.mode_scale`, stored with the checkpoint, see
        `a3_jax.calibrate`); `"decision"`: that of this decision's samples; `"fixed"`: 1, i.e. ε and
        τ in raw D̄ units (σ² per step); `"auto"`: the policy's when it has one, else the decision's.
      medoid: `"paper"`: `argmin_k Σ_k' D(k, k')` on the paper's D; `"symmetric"`: on D̄.
      distance_scale: the induced-state unit is `distance_scale · σ_d` per dimension.
      delta_scale: δ = `delta_scale · σ_d`; the paper's default δ = σ is 1.0 (ablated: 0.5–1.5).
      gripper_dims: trailing binary gripper dims, excluded from integration and verification.
      rotation: `"none"` or `"so3"`, see `integrate.induced_states`.
      absolute: actions are absolute targets, not deltas.
      action_scale: execution units per denormalised action unit, per dim (e.g. an environment's
        metres per action unit); None = 1. Matters for SO(3) composition, which needs radians.
      min_horizon, max_horizon: clamp of the committed horizon; max_horizon None = H.
      consensus: `"mode"` (paper: clustering, medoid, Eq. 5) or `"mahalanobis"` (released code).
      verification: `"paper"` (2H queries) or `"released"` (position 0 always accepted and held in
        every context, 2(H−1) queries, each list stopped at its first failure).
      checks: which verification lists run: `"both"` (A³), `"invariance"` (consensus-ordered
        conditional invariance alone, the paper's ablation Table 3, H queries) or `"sequential"`
        (prefix-closed sequential consistency alone); l* is the leading run of the lists that run.
      bonus_action: released code: at the first failed position commit the verifier's re-decoded
        action as one extra step, from the list that binds (see `bonus_action`).
      suffix_rounds: beyond the paper: rounds of suffix re-verification after the first failure
        (`a3_jax.suffix`: re-plan the suffix on the accepted prefix, re-verify it, extend while it
        passes); each costs 2H·verify_steps. 0 (default): the paper's rule. Needs the paper's
        verification with both checks and no bonus action.
      shared_verify_noise: one noise for all verification queries (default: fresh per query).
      inpainting: how a verification query holds its context at the draft: `"hard"` (replacement
        before every velocity call, DESIGN §4.4) or `"guided"` (real-time-chunking guidance on the
        one-step denoised estimate; one vector-Jacobian product per step, not counted in `nfe`).
        See `a3_jax.verify` and docs/algorithm.md, "Verification inpainting".
      max_guidance: β, the clip on the guidance weight of `"guided"` (RTC's default 5).
      unroll: unroll both Euler loops into straight-line code (fewer kernel launches on a GPU,
        longer compiles; results are identical).
      verifier_bits: 0 (default): stage 4 runs the policy itself. 2 … 16: it runs the policy with
        every linear layer's weights and inputs rounded to that many bits (`policy.quantized(bits)`,
        `a3_jax.quantize`; simulated, its own `encode`), the paper's W4A4 verifier at 4. The
        candidates are always the full-precision policy's.
      devices: local devices that share the K samples and the verification queries of one
        decision (`a3_jax.spread`; the same decision to float rounding). 1 (default) everywhere but
        a multi-core CPU deciding for one robot: there 2 nearly halves the two stages' time
        (`jax.config.update("jax_num_cpu_devices", 2)` first). Not for a vmapped or sharded
        evaluation, whose batch of environments already fills the device.
    """

    num_samples: int = 8
    num_steps: int = 10
    verify_steps: int = 5
    window: int = 1
    temperature: float = 4.0
    cluster_method: str = "components"
    cluster_threshold: float = 2.0
    mode_scale: str = "auto"
    medoid: str = "paper"
    distance_scale: float = 1.0
    delta_scale: float = 1.0
    gripper_dims: int = 1
    rotation: str = "none"
    absolute: bool = False
    action_scale: tuple[float, ...] | None = None
    min_horizon: int = 1
    max_horizon: int | None = None
    consensus: str = "mode"
    verification: str = "paper"
    checks: str = "both"
    bonus_action: bool = False
    suffix_rounds: int = 0
    shared_verify_noise: bool = False
    inpainting: str = "hard"
    max_guidance: float = 5.0
    unroll: bool = False
    verifier_bits: int = 0
    devices: int = 1

    def __post_init__(self):
        problem = _type_problem(self)
        if problem:
            raise TypeError(f"A3Config: {problem}")
        if self.action_scale is not None:
            scale = self.action_scale
            if isinstance(scale, (str, bytes)) or not hasattr(scale, "__iter__") or not all(
                    _is_real(s) for s in scale):
                raise TypeError(f"A3Config: action_scale must be None or a sequence of numbers, "
                                f"got {scale!r}")
            object.__setattr__(self, "action_scale", tuple(float(s) for s in scale))
        checks = [
            (self.num_samples >= 1, f"num_samples (K) must be ≥ 1, got {self.num_samples}"),
            (self.num_steps >= 1, f"num_steps must be ≥ 1, got {self.num_steps}"),
            (self.verify_steps >= 1, f"verify_steps must be ≥ 1, got {self.verify_steps}"),
            (self.window >= 0, f"window must be ≥ 0, got {self.window}"),
            (self.temperature > 0, f"temperature must be > 0, got {self.temperature}"),
            (self.cluster_threshold >= 0, f"cluster_threshold must be ≥ 0, got {self.cluster_threshold}"),
            (self.distance_scale > 0, f"distance_scale must be > 0, got {self.distance_scale}"),
            (self.delta_scale > 0, f"delta_scale must be > 0, got {self.delta_scale}"),
            (self.gripper_dims >= 0, f"gripper_dims must be ≥ 0, got {self.gripper_dims}"),
            (self.min_horizon >= 1, f"min_horizon must be ≥ 1, got {self.min_horizon}"),
            (self.max_horizon is None or self.max_horizon >= self.min_horizon,
             f"min_horizon ({self.min_horizon}) > max_horizon ({self.max_horizon})"),
            (self.cluster_method in cluster.METHODS,
             f"cluster_method must be one of {cluster.METHODS}, got {self.cluster_method!r}"),
            (self.rotation in integrate.ROTATIONS,
             f"rotation must be one of {integrate.ROTATIONS}, got {self.rotation!r}"),
            (self.consensus in CONSENSUS, f"consensus must be one of {CONSENSUS}, got {self.consensus!r}"),
            (self.mode_scale in MODE_SCALES,
             f"mode_scale must be one of {MODE_SCALES}, got {self.mode_scale!r}"),
            (self.medoid in cluster.MEDOIDS, f"medoid must be one of {cluster.MEDOIDS}, got {self.medoid!r}"),
            (self.verification in verify.VERIFICATIONS,
             f"verification must be one of {verify.VERIFICATIONS}, got {self.verification!r}"),
            (self.checks in verify.CHECKS, f"checks must be one of {verify.CHECKS}, got {self.checks!r}"),
            (self.inpainting in verify.INPAINTINGS,
             f"inpainting must be one of {verify.INPAINTINGS}, got {self.inpainting!r}"),
            (self.max_guidance > 0, f"max_guidance must be > 0, got {self.max_guidance}"),
            (self.suffix_rounds >= 0, f"suffix_rounds must be ≥ 0, got {self.suffix_rounds}"),
            (self.verifier_bits == 0 or 2 <= self.verifier_bits <= 16,
             f"verifier_bits must be 0 (off) or in 2…16, got {self.verifier_bits}"),
            (self.devices >= 1, f"devices must be ≥ 1, got {self.devices}"),
            (self.suffix_rounds == 0 or (self.verification == "paper" and self.checks == "both"
                                         and not self.bonus_action),
             "suffix_rounds needs verification='paper', checks='both' and no bonus_action (the "
             "bonus commits the re-decoded action at the first failure unverified; the suffix "
             "rounds verify it)"),
            (self.action_scale is None or all(s > 0 for s in self.action_scale),
             f"action_scale entries must be > 0, got {self.action_scale}"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"A3Config: {message}")

    @classmethod
    def paper(cls, **overrides) -> "A3Config":
        """The paper read literally: fixed ε = 1, τ = 2 in D̄ units (σ² per step; the paper gives no
        values), the paper's medoid, hard-replacement verification with 5 steps. Its verifier is
        the full-precision policy: the paper's W4A4 verifier is `verifier_bits=4`."""
        return cls(**{"mode_scale": "fixed", "cluster_threshold": 1.0, "temperature": 2.0,
                      "medoid": "paper", **overrides})

    @classmethod
    def released(cls, **overrides) -> "A3Config":
        """The authors' released code: Mahalanobis consensus, released verification, bonus action,
        and 10 verification steps (its π0.5 LIBERO configs' `spec_diffusion_num_steps`, which sets
        drafting and verification alike)."""
        return cls(**{"consensus": "mahalanobis", "verification": "released", "bonus_action": True,
                      "verify_steps": 10, **overrides})

    def max_horizon_for(self, horizon: int) -> int:
        """The effective max horizon for a policy of chunk length H; ValueError if a bound exceeds H."""
        max_horizon = horizon if self.max_horizon is None else self.max_horizon
        for name, value in (("min_horizon", self.min_horizon), ("max_horizon", max_horizon)):
            if value > horizon:
                raise ValueError(f"{name} must be in 1…{horizon} (the policy's H), got {value}")
        return max_horizon

    def num_queries(self, horizon: int) -> int:
        """Verification queries per decision: 2H (paper) or 2(H − 1) (released); half of that when
        only one list runs (`checks`)."""
        return (1 + (self.checks == "both")) * (horizon - (self.verification == "released"))

    def nfe(self, horizon: int) -> int:
        """Velocity evaluations per decision: `K·num_steps + (1 + suffix_rounds)·queries·verify_steps`."""
        return (self.num_samples * self.num_steps
                + (1 + self.suffix_rounds) * self.num_queries(horizon) * self.verify_steps)

    def non_defaults(self) -> dict[str, Any]:
        """The fields that differ from `A3Config()`, in field order, JSON-ready (tuples as lists);
        what a results row records of the config (e.g. `{"inpainting": "guided"}`)."""
        default = A3Config()
        return {f.name: list(v) if isinstance(v, tuple) else v
                for f in dataclasses.fields(self)
                if (v := getattr(self, f.name)) != getattr(default, f.name)}
