"""Task names known without importing MuJoCo or MetaWorld (the `a3` help lists them): the MJX
suite's, and how MetaWorld's are written.

`a3_jax.envs` builds the registry itself; tests/test_envs.py checks that it registers exactly
`NAMES`, in this order, so a task added there must be named here too.
"""

NOMINAL = ("reach", "push", "pick_place", "stack", "peg_insert")
DYNAMIC = ("push_dynamic", "pick_place_dynamic", "stack_dynamic", "peg_insert_dynamic")
NAMES = NOMINAL + DYNAMIC  # the order of `a3_jax.envs.names()`: nominal tasks first

METAWORLD_PREFIX = "metaworld/"
"""a3_jax's names of MetaWorld tasks are `metaworld/<MetaWorld's name>`, e.g. `metaworld/reach-v3`."""
MT10_NAME = "mt10"
"""What `a3 collect` / `a3 eval --task` call MetaWorld's ten MT10 tasks together."""
