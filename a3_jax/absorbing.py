"""The absorbing-state rule every episode loop shares: a finished episode stops changing.

Once an episode is `done` (success or time limit), stepping it returns the same state, and its
success, once reached, stays reached. The environments apply the rule in `step` (so a batched scan
can keep stepping finished episodes), observation wrappers re-apply it around their own changes,
and the evaluation harnesses (`a3_jax.eval.rollout`, `.diagnose`, `.host`) apply it again to the
environments they step, so environments that are not absorbing themselves (test doubles, external
simulators) are treated alike. These two functions are the rule;
nothing else writes it out. Pure and MuJoCo-free (`a3_jax.eval` imports it).
"""

from typing import Any

import jax
import jax.numpy as jnp

Array = jax.Array


def hold_finished(done: Array, before: Any, after: Any) -> Any:
    """`before` where the episode had already ended, `after` elsewhere: the state after a step.

    Args:
      done: bool, `()` for one episode or `(N,)` for a batch: `done` of the state that was stepped.
      before: the pytree that was stepped (leaves lead with `done`'s shape).
      after: the pytree the step produced, same structure.

    Returns:
      The pytree of the state after the step, per leaf `where(done, before, after)` (`done`
      broadcast over each leaf's trailing axes).
    """
    def pick(old, new):
        return jnp.where(jnp.reshape(done, done.shape + (1,) * (new.ndim - done.ndim)), old, new)

    return jax.tree_util.tree_map(pick, before, after)


def latch_success(success: Array, done: Array, now: Array) -> Array:
    """Success so far after one more step: `success | (~done & now)` (JAX or NumPy booleans).

    Args:
      success: bool, success reached before this step.
      done: bool, the episode had ended before this step (its later states do not count).
      now: bool, the success test of the state after this step.
    """
    return success | (~done & now)
