"""The MJX suite's task names, known without importing MuJoCo (the `a3` help lists them).

`a3_jax.envs` builds the registry itself; tests/test_envs.py checks that it registers exactly
`NAMES`, in this order, so a task added there must be named here too.
"""

NOMINAL = ("reach", "push", "pick_place", "stack", "peg_insert")
DYNAMIC = ("push_dynamic", "pick_place_dynamic", "stack_dynamic", "peg_insert_dynamic")
NAMES = NOMINAL + DYNAMIC  # the order of `a3_jax.envs.names()`: nominal tasks first
