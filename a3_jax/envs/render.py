"""Pictures of env states with MuJoCo's offscreen renderer (the docs' task figures).

Needs an OpenGL backend: on a headless CPU machine `MUJOCO_GL=osmesa` (package libosmesa6), on an
NVIDIA machine `MUJOCO_GL=egl`; set it before `mujoco` is imported.
"""

import jax
import mujoco
import numpy as np

from a3_jax.envs import base

PHASE_COLORS = ((0.15, 0.45, 0.95, 1.0), (0.95, 0.45, 0.1, 1.0))  # free space, contact-critical


def to_mj_data(env, state: base.State) -> mujoco.MjData:
    """A CPU `MjData` holding an (unbatched) state's physics, kinematics computed."""
    model = env.unwrapped.mj_model
    data = mujoco.MjData(model)
    data.qpos[:] = np.asarray(state.data.qpos)
    data.qvel[:] = np.asarray(state.data.qvel)
    data.ctrl[:] = np.asarray(state.data.ctrl)
    if model.nmocap:
        data.mocap_pos[:] = np.asarray(state.data.mocap_pos)
        data.mocap_quat[:] = np.asarray(state.data.mocap_quat)
    mujoco.mj_forward(model, data)
    return data


def camera(lookat=(0.0, 0.0, 0.05), distance=0.62, azimuth=135.0, elevation=-35.0) -> mujoco.MjvCamera:
    """A free camera looking at the table (metres, degrees)."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = lookat
    cam.distance, cam.azimuth, cam.elevation = distance, azimuth, elevation
    return cam


def render(env, state: base.State, path=(), phases=(), size=(360, 480), cam=None) -> np.ndarray:
    """Renders a state, optionally with an end-effector path drawn as small spheres.

    Args:
      env: the environment (or a wrapper) the state belongs to.
      state: an unbatched `State`.
      path: (N, 3) end-effector positions to mark, m.
      phases: (N,) phase of each marked point (0 blue: free space, 1 orange: contact-critical).
      size: (height, width) pixels.
      cam: a `mujoco.MjvCamera` (default `camera()`).

    Returns:
      (height, width, 3) uint8 image.
    """
    model = env.unwrapped.mj_model
    data = to_mj_data(env, state)
    with mujoco.Renderer(model, *size) as renderer:
        renderer.update_scene(data, camera=cam or camera())
        scene = renderer.scene
        phases = list(phases) or [0] * len(path)
        for point, phase in zip(np.asarray(path).reshape(-1, 3), phases):
            if scene.ngeom >= scene.maxgeom:
                break
            mujoco.mjv_initGeom(
                scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, np.array([0.004, 0, 0]),
                point.astype(np.float64), np.eye(3).ravel(), np.array(PHASE_COLORS[int(phase)], np.float32),
            )
            scene.ngeom += 1
        return renderer.render().copy()


def episode(env, policy, key: jax.Array) -> list[base.State]:
    """Runs one episode on the host (jitted step and policy) and returns its states, reset first."""
    reset, step, act = jax.jit(env.reset), jax.jit(env.step), jax.jit(policy)
    state = reset(jax.random.fold_in(key, 0))
    states = [state]
    step_keys = jax.random.split(jax.random.fold_in(key, 1), env.episode_length)
    for k in step_keys:
        if bool(state.done):
            break
        state = step(state, act(state, k))
        states.append(state)
    return states
