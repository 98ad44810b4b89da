"""Task pictures for the docs: `MUJOCO_GL=osmesa python benchmarks/render_tasks.py [--out docs/tasks]`.

For every task, one PNG: the initial state, then four frames of a scripted-expert episode with the
end-effector path drawn so far (blue: free-space motion, orange: contact-critical phase).
Logic: `a3_jax.envs.render`. Use MUJOCO_GL=egl on an NVIDIA machine.
"""

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "osmesa")

import a3_jax  # noqa: E402
import jax  # noqa: E402
import matplotlib  # noqa: E402
import numpy as np  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from a3_jax import envs  # noqa: E402
from a3_jax.envs import experts, qpos, render  # noqa: E402


def figure(name: str, seed: int, out: str) -> str:
    env = envs.make(name)
    states = render.episode(env, experts.make(env), jax.random.PRNGKey(seed))
    path = np.stack([np.asarray(qpos.hand_pos(s.data)) for s in states])
    phases = np.array([int(s.info["phase"]) for s in states])
    last = len(states) - 1
    picks = [0] + [int(round(f * last)) for f in (0.3, 0.55, 0.8, 1.0)]
    fig, axes = plt.subplots(1, len(picks), figsize=(3.6 * len(picks), 3.0))
    for ax, t in zip(axes, picks):
        image = render.render(env, states[t], path[: t + 1], phases[: t + 1], size=(300, 400))
        ax.imshow(image)
        ax.set_axis_off()
        title = "initial state" if t == 0 else f"step {t}" + (" (success)" if bool(states[t].success) else "")
        if bool(states[t].info["disturbed"]) and not bool(states[picks[picks.index(t) - 1]].info["disturbed"]):
            title += ", displaced"
        ax.set_title(title, fontsize=9)
    outcome = "success" if bool(states[-1].success) else "failure"
    fig.suptitle(f"{name}: scripted expert, seed {seed}, {last} steps, {outcome}", fontsize=10)
    fig.tight_layout()
    file = os.path.join(out, f"{name}.png")
    fig.savefig(file, dpi=90)
    plt.close(fig)
    return file


def main() -> None:
    a3_jax.set_cpu_flags()  # before JAX creates its CPU backend
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="docs/tasks")
    parser.add_argument("--tasks", nargs="+", default=list(envs.names()), choices=envs.names(), metavar="TASK")
    parser.add_argument("--seed", type=int, default=3)
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)
    for name in args.tasks:
        print(figure(name, args.seed, args.out), flush=True)


if __name__ == "__main__":
    main()
