"""The environment interface shared by every MJX task: `State`, `ManipulationEnv`, one control step.

Interface (in the spirit of mujoco_playground's `MjxEnv`): an environment is a frozen, hashable
dataclass (so it can be a static `jax.jit` argument) with two pure functions,

    state = env.reset(key)            # key: (2,) uint32 raw PRNG key
    state = env.step(state, action)   # action: (env.action_dim,) float

both jittable and vmappable. `State` is a pytree; see its docstring for the fields and the `info`
keys every task provides.

Action layout, shared by all tasks (delta end-effector commands, then the gripper, LAST):

    (dx, dy, dz, gripper)          tasks without yaw: reach, push
    (dx, dy, dz, dyaw, gripper)    tasks with yaw:    pick_place, stack, peg_insert (+ dynamic)

Each continuous entry is clipped to [-1, 1] and multiplied by `env.action_scale` (metres per unit for
x, y, z; radians per unit for yaw) to give the commanded displacement for this control step. The
hand is kinematic (its joints are prescribed, moving at constant velocity through the physics
substeps), so the end-effector displacement over one control step equals that command exactly,
except where the workspace bounds clamp it: A³'s `cumsum(action * action_scale)` over the continuous
dimensions is the induced end-effector path. The gripper entry is a binary command (scale 1.0):
`gripper > 0` closes the fingers, `gripper <= 0` opens them; the fingers are position-servoed and take
a few control steps to travel.

Non-finite actions are *flagged and held*: if any entry of an action is NaN or +-inf, the whole action
is replaced by "hold": no hand motion and the previous gripper command, and
`info["nonfinite_action"]` is True for that step. The simulation never sees the non-finite values.
An action of the wrong shape raises `ValueError` at trace time.

Episodes end (`done`) on success or when `info["step"]` reaches `episode_length`. Stepping a done
state returns it unchanged (absorbing, `a3_jax.absorbing`), so a batched harness can keep stepping
finished episodes.
Should the simulation ever go non-finite, that step is discarded and the episode ends as a failure
in its last finite state with `info["diverged"]` set.

The end-effector point is the grasp point, midway between the finger pads.
"""

import dataclasses
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import mujoco
from flax import struct
from mujoco import mjx

from a3_jax import absorbing
from a3_jax.envs import scene

_DISTURBED_FIELDS = ("qpos", "qvel", "mocap_pos", "mocap_quat")  # what `_disturb` may change


@struct.dataclass
class State:
    """One environment's state (a pytree; batch it with `jax.vmap`).

    Attributes:
      data: `mjx.Data`, the physics state.
      obs: (obs_dim,) float32, what the policy sees (task-specific layout, see each task's docstring).
      reward: () float32, 1.0 when the task is solved, else 0.0 (sparse; frozen after `done`).
      done: () bool, success or time limit reached; further steps leave the state unchanged.
      success: () bool, the task's success test holds.
      info: dict of arrays. Every task provides
        "step": () int32, control steps taken;
        "phase": () int32, 0 = free-space motion, 1 = contact-critical (grasp, place, insert, push
          contact), computed from the state after the step;
        "episode_key": (2,) uint32, a per-episode key drawn at reset (experts derive their
          per-episode mode from it, so a demonstration's mode is a function of the reset key);
        "nonfinite_action": () bool, the last action had a non-finite entry and was held;
        "diverged": () bool, the physics went non-finite; the step was discarded and the episode
          ended as a failure (never seen with the scripted experts; a guard for learned policies);
        "goal": (3,) float32, where the task wants the end effector / object (m, world frame);
        "disturb_step": () int32, step at which the dynamic variant displaces the world (-1: never);
        "disturbed": () bool, the displacement has happened;
        "disturb_key": (2,) uint32, the key the displacement is drawn from;
        plus task-specific entries documented in each task module, and a wrapper's entries
        (`a3_jax.envs.perturb`), which `step` carries through.
      metrics: dict of () float32 diagnostics (task-specific, e.g. object-to-goal distance).
    """

    data: mjx.Data
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    success: jax.Array
    info: dict[str, Any]
    metrics: dict[str, Any]


@dataclasses.dataclass(frozen=True)
class ManipulationEnv:
    """Base of every task: a free-floating parallel gripper above a table, simulated by MJX.

    A task is one subclass in one module: it sets the class constants and implements `_init`,
    `_obs`, `_success`, `_phase`, `_metrics`, its scripted expert `expert_action` and, for the
    dynamic variant, `_disturb`. Fields are the overridable configuration
    (`a3_jax.envs.make(name, **overrides)`), except `dynamic`, which the registry fixes.

    Attributes:
      episode_length: time limit, control steps.
      substeps: physics steps per control step.
      timestep: physics timestep (s); `control_dt = substeps * timestep`.
      xyz_scale: metres of end-effector motion per unit of action, per control step.
      yaw_scale: radians of yaw per unit of action, per control step (tasks with yaw).
      solver_iterations: constraint-solver (Newton) iterations per physics step.
      ls_iterations: line-search iterations.
      dynamic: whether the world is displaced once during the episode (the `_dynamic` variants).
      disturb_window: (first, last) control step, inclusive, between which the displacement happens.
    """

    episode_length: int
    substeps: int = 4
    timestep: float = 0.01
    xyz_scale: float = 0.02
    yaw_scale: float = 0.1
    solver_iterations: int = 2
    ls_iterations: int = 4
    dynamic: bool = False
    disturb_window: tuple[int, int] = (20, 45)

    TASK: ClassVar[str]  # the nominal task's name
    XML: ClassVar[str]
    OBS_DIM: ClassVar[int]
    USE_YAW: ClassVar[bool]
    HAS_DYNAMIC: ClassVar[bool] = False  # the registry adds a `_dynamic` variant (needs `_disturb`)
    FIXED: ClassVar[tuple[str, ...]] = ("dynamic",)

    def __post_init__(self):
        if self.episode_length < 1:
            raise ValueError(f"episode_length must be >= 1, got {self.episode_length}")
        if self.substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {self.substeps}")
        if not self.timestep > 0:
            raise ValueError(f"timestep must be > 0, got {self.timestep}")
        if not (self.xyz_scale > 0 and self.yaw_scale > 0):
            raise ValueError(f"action scales must be > 0, got {self.xyz_scale}, {self.yaw_scale}")
        if self.solver_iterations < 1 or self.ls_iterations < 1:
            raise ValueError("solver_iterations and ls_iterations must be >= 1")
        lo, hi = self.disturb_window
        if not 0 <= lo <= hi:
            raise ValueError(f"disturb_window must be 0 <= first <= last, got {self.disturb_window}")

    # ----------------------------------------------------------------------------------- attributes
    @property
    def name(self) -> str:
        """Registered name: the task's, with `_dynamic` appended for the dynamic variant."""
        return f"{self.TASK}_dynamic" if self.dynamic else self.TASK

    @property
    def nominal_name(self) -> str:
        """The nominal task's name, also for its dynamic variant (`push_dynamic` -> `push`)."""
        return self.TASK

    @property
    def obs_dim(self) -> int:
        return self.OBS_DIM

    @property
    def action_dim(self) -> int:
        return 5 if self.USE_YAW else 4

    @property
    def gripper_dims(self) -> int:
        return 1

    @property
    def action_scale(self) -> tuple[float, ...]:
        """Execution units per action unit: (m, m, m[, rad], 1.0 for the gripper)."""
        xyz = (self.xyz_scale,) * 3
        return xyz + ((self.yaw_scale,) if self.USE_YAW else ()) + (1.0,)

    @property
    def unwrapped(self) -> "ManipulationEnv":
        """The task itself (wrappers in `a3_jax.envs.perturb` return their inner env)."""
        return self

    @property
    def control_dt(self) -> float:
        return self.substeps * self.timestep

    @property
    def mj_model(self) -> mujoco.MjModel:
        """The CPU `mujoco.MjModel` of this task (same scene and options as the MJX model)."""
        return scene.load_mj_model(self.XML, self.timestep, self.solver_iterations, self.ls_iterations)

    @property
    def mjx_model(self) -> mjx.Model:
        return scene.mjx_model_and_data(self.XML, self.timestep, self.solver_iterations, self.ls_iterations)[0]

    def _template_data(self) -> mjx.Data:
        return scene.mjx_model_and_data(self.XML, self.timestep, self.solver_iterations, self.ls_iterations)[1]

    # ---------------------------------------------------------------------------------- task hooks
    def _init(self, key: jax.Array, data: mjx.Data) -> tuple[mjx.Data, dict[str, jax.Array]]:
        """Randomises the initial physics state; returns it and the task's info entries."""
        raise NotImplementedError

    def _obs(self, data: mjx.Data, info: dict[str, jax.Array]) -> jax.Array:
        raise NotImplementedError

    def _success(self, data: mjx.Data, info: dict[str, jax.Array]) -> jax.Array:
        raise NotImplementedError

    def _phase(self, data: mjx.Data, info: dict[str, jax.Array]) -> jax.Array:
        raise NotImplementedError

    def _metrics(self, data: mjx.Data, info: dict[str, jax.Array]) -> dict[str, jax.Array]:
        return {}

    def _update_info(self, data: mjx.Data, info: dict[str, jax.Array]) -> dict[str, jax.Array]:
        """Task info that follows the physics (e.g. a goal on a movable block), after each step."""
        return info

    def _disturb(self, data: mjx.Data, info: dict[str, jax.Array]) -> tuple[mjx.Data, dict[str, jax.Array]]:
        """The dynamic variant's one-off displacement of the world (target, object or fixture).

        May change only `_DISTURBED_FIELDS` of `data` and existing `info` entries.
        """
        return data, info

    def expert_action(self, state: State, mode: Any) -> jax.Array:
        """The task's scripted expert (`a3_jax.envs.experts`): a state-feedback controller.

        Args:
          state: unbatched `State`; only `state.data` and `state.info` are read, never `state.obs`.
          mode: the episode's `a3_jax.envs.controllers.Mode`.

        Returns:
          (action_dim,) float32 action in [-1, 1], gripper entry +-1.
        """
        raise NotImplementedError(f"{type(self).__name__} has no scripted expert")

    # --------------------------------------------------------------------------------- interface
    def reset(self, key: jax.Array) -> State:
        """Starts an episode.

        Args:
          key: a PRNG key: raw (2,) uint32 (`jax.random.PRNGKey(seed)`) or typed
            (`jax.random.key(seed)`, used as its raw key data); the same key gives the same episode.

        Returns:
          The initial `State` (`info["step"] == 0`, not done).
        """
        if jax.dtypes.issubdtype(jnp.asarray(key).dtype, jax.dtypes.prng_key):
            key = jax.random.key_data(key)
        key = jnp.asarray(key)
        if key.shape != (2,) or key.dtype != jnp.uint32:
            raise ValueError(
                f"{self.name}.reset expects a PRNG key (raw (2,) uint32 or a typed key), "
                f"got shape {key.shape} dtype {key.dtype}"
            )
        k_init, k_episode, k_step, k_dist = jax.random.split(key, 4)
        data = self._template_data()
        data, task_info = self._init(k_init, data)
        lo, hi = self.disturb_window
        disturb_step = jax.random.randint(k_step, (), lo, hi + 1) if self.dynamic else jnp.asarray(-1)
        info = {
            "step": jnp.zeros((), jnp.int32),
            "phase": jnp.zeros((), jnp.int32),
            "episode_key": k_episode,
            "nonfinite_action": jnp.zeros((), bool),
            "diverged": jnp.zeros((), bool),
            "disturb_step": disturb_step.astype(jnp.int32),
            "disturbed": jnp.zeros((), bool),
            "disturb_key": k_dist,
            **task_info,
        }
        info["phase"] = self._phase(data, info).astype(jnp.int32)
        success = self._success(data, info)
        return State(
            data=data,
            obs=self._obs(data, info).astype(jnp.float32),
            reward=success.astype(jnp.float32),
            done=success,
            success=success,
            info=info,
            metrics=self._metrics(data, info),
        )

    def step(self, state: State, action: jax.Array) -> State:
        """Advances one control step (`substeps` physics steps).

        Args:
          state: current `State` (unbatched; use `jax.vmap` for batches).
          action: (action_dim,) real, layout and units in the module docstring.

        Returns:
          The next `State`; `state` itself if `state.done`. Info entries the env does not know
          (e.g. a wrapper's) are carried through unchanged.
        """
        action = jnp.asarray(action)
        if action.shape != (self.action_dim,):
            raise ValueError(
                f"{self.name}.step expects an action of shape ({self.action_dim},) "
                f"(layout {'(dx, dy, dz, dyaw, gripper)' if self.USE_YAW else '(dx, dy, dz, gripper)'}), "
                f"got {action.shape}; batch with jax.vmap"
            )
        if not (jnp.issubdtype(action.dtype, jnp.floating) or jnp.issubdtype(action.dtype, jnp.integer)):
            raise TypeError(f"{self.name}.step expects a real action, got dtype {action.dtype}")
        action = action.astype(jnp.float32)
        finite = jnp.all(jnp.isfinite(action))
        action = jnp.where(finite, jnp.clip(action, -1.0, 1.0), 0.0)

        data, info = state.data, state.info
        # The dynamic variants' one-off displacement. Traced for every env (it never fires when
        # info["disturb_step"] is -1), so a task and its dynamic variant share one step program.
        hit = (info["step"] == info["disturb_step"]) & ~info["disturbed"]
        moved, moved_info = self._disturb(data, info)
        data = data.replace(**{f: jnp.where(hit, getattr(moved, f), getattr(data, f)) for f in _DISTURBED_FIELDS})
        info = jax.tree_util.tree_map(lambda m, o: jnp.where(hit, m, o), moved_info, info)
        info = {**info, "disturbed": info["disturbed"] | hit}

        hand0 = data.qpos[scene.HAND_QPOS]
        low, high = jnp.asarray(scene.WORKSPACE_LOW), jnp.asarray(scene.WORKSPACE_HIGH)
        pos1 = jnp.clip(hand0[:3] + action[:3] * self.xyz_scale, low, high)
        yaw1 = hand0[3]
        if self.USE_YAW:
            yaw1 = jnp.clip(hand0[3] + action[3] * self.yaw_scale, -scene.YAW_LIMIT, scene.YAW_LIMIT)
        hand1 = jnp.concatenate([pos1, yaw1[None]])
        target = jnp.where(action[-1] > 0, scene.FINGER_CLOSED, scene.FINGER_OPEN)
        ctrl = jnp.where(finite, jnp.full_like(data.ctrl, target), data.ctrl)
        simulated = self._simulate(data.replace(ctrl=ctrl), hand0, hand1)
        # A diverged simulation (non-finite positions or velocities) is discarded: the episode ends
        # as a failure in the last finite state, flagged, so NaNs never reach a harness.
        diverged = ~(jnp.all(jnp.isfinite(simulated.qpos)) & jnp.all(jnp.isfinite(simulated.qvel)))
        data = jax.tree_util.tree_map(lambda old, new: jnp.where(diverged, old, new), state.data, simulated)

        info = {**info, "step": info["step"] + 1, "nonfinite_action": ~finite, "diverged": diverged}
        info = self._update_info(data, info)
        info["phase"] = self._phase(data, info).astype(jnp.int32)
        success = self._success(data, info) & ~diverged
        done = success | diverged | (info["step"] >= self.episode_length)
        new_state = State(
            data=data,
            obs=self._obs(data, info).astype(jnp.float32),
            reward=success.astype(jnp.float32),
            done=done,
            success=success,
            info=info,
            metrics=self._metrics(data, info),
        )
        return absorbing.hold_finished(state.done, state, new_state)

    def _simulate(self, data: mjx.Data, hand0: jax.Array, hand1: jax.Array) -> mjx.Data:
        """Runs `substeps` physics steps with the hand moving at constant velocity from hand0 to hand1."""
        model = self.mjx_model
        velocity = (hand1 - hand0) / self.control_dt

        def substep(data, i):
            hand = hand0 + (i / self.substeps) * (hand1 - hand0)
            data = data.replace(
                qpos=data.qpos.at[scene.HAND_QPOS].set(hand),
                qvel=data.qvel.at[scene.HAND_QPOS].set(velocity),
            )
            return mjx.step(model, data), None

        data, _ = jax.lax.scan(substep, data, jnp.arange(self.substeps, dtype=jnp.float32))
        hand = scene.HAND_QPOS
        return data.replace(qpos=data.qpos.at[hand].set(hand1), qvel=data.qvel.at[hand].set(velocity))
