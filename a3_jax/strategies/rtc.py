"""`RTC(policy, horizon)`: real-time chunking (Black et al. 2025, "Real-Time Execution of Action
Chunking Flow Policies"), the inpainting baseline under inference delay.

While a decision is computed the robot executes the d actions the previous decision left for that
time (`a3_jax.frozen`); the new chunk is sampled with those d actions frozen into it by inpainting,
so that what executes after them continues them, and the chunk then executes from position d up to
the fixed end `horizon` (an end position counted from the observation, like `Fixed`'s l: `horizon −
d` new actions a decision, at least d, see `a3_jax.eval.delay`).

Inpainting: `"guided"` (default, RTC's: guidance on the one-step denoised estimate through
`jax.vjp`, weight clipped at `max_guidance`) or `"hard"` (replacement of the d frozen actions).
Guided, the target is the previous chunk aligned to this one (`Frozen.overlap`) with RTC's soft mask
`overlap` (its Eq. 5, `a3_jax.frozen.weights`): weight 1 on the d frozen actions, `"exp"` (default,
RTC's) or `"linear"` decay over the rest of the overlap, 0 after it; `"none"` is RTC's hard masking
(the frozen actions only). Hard replacement holds exactly the frozen actions whatever `overlap` says.

Without delay nothing is frozen, and `plan` is `Fixed(policy, horizon).plan`, bit for bit.
NFE per decision: `num_steps` (the vector-Jacobian products of guidance are not counted, as for
`A3Config.inpainting="guided"`).
"""

import dataclasses
from typing import Any, ClassVar

import jax
import jax.numpy as jnp

from a3_jax.commitment import Commitment, SampleInfo
from a3_jax.frozen import INPAINTINGS, OVERLAPS, Frozen, context, guidance, hold, sample_with_prefix
from a3_jax.policy import FlowPolicy, normalization
from a3_jax.strategies.base import Named, check_num_steps
from a3_jax.strategies.fixed import Fixed

Array = jax.Array


@dataclasses.dataclass(frozen=True)
class RTC(Named):
    """Real-time chunking: the frozen actions inpainted, a fixed end position.

    Attributes:
      policy: the `FlowPolicy`.
      horizon: l in 1 … H, the committed end position counted from the observation's time.
      num_steps: Euler steps per chunk.
      inpainting: `"guided"` (RTC's) or `"hard"`.
      max_guidance: β, the clip on the guidance weight (RTC's default 5).
      overlap: the guided variant's weights on the previous chunk past the frozen actions: `"exp"`
        (RTC's soft mask), `"linear"`, or `"none"` (hard masking).
      label: the display name (`spec.parse` sets it); default the canonical `rtc:L[…]`.
    """

    policy: FlowPolicy
    horizon: int
    num_steps: int = 10
    inpainting: str = "guided"
    max_guidance: float = 5.0
    overlap: str = "exp"
    label: str | None = dataclasses.field(default=None, compare=False)

    kind: ClassVar[str] = "rtc"

    def __post_init__(self):
        h = self.policy.horizon
        if not (isinstance(self.horizon, int) and 1 <= self.horizon <= h):
            raise ValueError(f"rtc horizon must be an int in 1…{h} (the policy's H), got {self.horizon!r}")
        check_num_steps(self.num_steps)
        if self.inpainting not in INPAINTINGS:
            raise ValueError(f"rtc inpainting must be one of {INPAINTINGS}, got {self.inpainting!r}")
        if not (isinstance(self.max_guidance, (int, float)) and self.max_guidance > 0):
            raise ValueError(f"rtc max_guidance must be a number > 0, got {self.max_guidance!r}")
        if self.overlap not in OVERLAPS:
            raise ValueError(f"rtc overlap must be one of {OVERLAPS}, got {self.overlap!r}")
        object.__setattr__(self, "max_guidance", float(self.max_guidance))

    @property
    def params(self) -> dict[str, Any]:
        """What a results row records: horizon, num_steps, inpainting, max_guidance, overlap."""
        return {"horizon": self.horizon, "num_steps": self.num_steps, "inpainting": self.inpainting,
                "max_guidance": self.max_guidance, "overlap": self.overlap}

    def init(self) -> tuple:
        """No memory: `()`."""
        return ()

    def plan(self, params, obs, key: Array, state: tuple) -> tuple[Commitment, tuple]:
        """Without delay: `Fixed(policy, horizon)`'s decision."""
        commitment, _ = Fixed(self.policy, self.horizon, self.num_steps).plan(
            params, obs, key, Fixed(self.policy, self.horizon).init())
        return commitment, state

    def plan_delayed(self, params, obs, key: Array, state: tuple, frozen: Frozen) -> tuple[Commitment, tuple]:
        """One chunk inpainted on the `frozen` actions (held exactly in the result) and, guided, pulled
        toward the previous chunk's overlap by the soft mask; end `horizon`."""
        policy = self.policy
        norm = normalization(policy, params)
        ctx = policy.encode(params, obs)
        known, held = context(frozen, policy.horizon, norm)
        guide = None
        if self.inpainting == "guided":
            known, guide = guidance(frozen, policy.horizon, norm, self.overlap)
        chunk = sample_with_prefix(lambda x, t: policy.velocity(params, ctx, x, t), key, 1, known, held,
                                   self.num_steps, self.inpainting, self.max_guidance, guide=guide)[0]
        actions = hold(norm.denormalize(chunk), frozen)
        mask = jnp.arange(policy.horizon) < self.horizon
        return Commitment(actions, jnp.int32(self.horizon), mask, SampleInfo(jnp.int32(self.num_steps))), state
