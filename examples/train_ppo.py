"""Train a PPO hover policy on ``nanoflie/Hover-v0`` (ideal-state observations) within a
wall-clock budget, then evaluate its hover RMSE and save a learning curve.

Needs the ``rl`` extra (stable-baselines3) and a CPU build of torch:

    .venv/bin/pip install torch==2.13.0 'stable-baselines3>=2.2'
    nice -n 15 .venv/bin/python examples/train_ppo.py --budget-min 15 --out runs/ppo_hover

By default it trains on one single env (through stable-baselines3's ``DummyVecEnv``).
``--vector N`` trains on N vehicles of the native vector env instead (``gymnasium.make_vec``
with ``vectorization_mode="vector_entry_point"``, through the same-step autoreset adapter in
``examples/sb3_vector.py``), ``--physics freeflight`` with its compiled free-flight step:

    nice -n 15 .venv/bin/python examples/train_ppo.py --vector 32 --physics freeflight \
        --budget-min 10 --eval-every-min 1 --out runs/ppo_hover_vec

Each rollout holds about 2048 steps either way (``--n-steps`` per env, by default 2048 / N).
The evaluation is the same for both: the deterministic policy on the single env.
``--eval-every-min`` also evaluates during training (its time is not counted in the budget).

Writes ``policy.zip``, ``vecnormalize.pkl``, ``learning_curve.png`` and ``summary.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import nanoflie.envs  # noqa: F401  (registers the envs)
from nanoflie.analysis.metrics import hover_metrics

# Thrust mapped to 42000..60000 PWM so that a = 0 is near hover (about 51,000 here): the
# default 0..60000 puts hover at a = 0.7, which makes early exploration fall out of the sky.
TRAIN_CONFIG = {
    "episode_s": 5.0,
    "actions": {"thrust_min_pwm": 42000.0, "thrust_max_pwm": 60000.0},
    "start": {"box_half_m": [0.3, 0.3, 0.3], "max_speed_m_s": 0.2},
}


def make_env(config: dict, seed: int):
    from stable_baselines3.common.monitor import Monitor

    def _make():
        env = gym.make(
            "nanoflie/Hover-v0", action_level="setpoint", observation_source="ideal", config=config
        )
        env = Monitor(env)
        env.reset(seed=seed)
        return env

    return _make


def evaluate(model, vecnorm, episodes: int, episode_s: float, settle_s: float) -> dict:
    """Deterministic policy; RMSE of the true position after ``settle_s`` of each episode."""
    config = {**TRAIN_CONFIG, "episode_s": episode_s}
    env = gym.make(
        "nanoflie/Hover-v0", action_level="setpoint", observation_source="ideal", config=config
    )
    errs, crashes = [], 0
    for ep in range(episodes):
        obs, info = env.reset(seed=10_000 + ep)
        p, ref = [], []
        while True:
            o = vecnorm.normalize_obs(obs[None, :])
            action, _ = model.predict(o, deterministic=True)
            obs, _, term, trunc, info = env.step(action[0])
            if info["t"] > settle_s:
                p.append(info["p_BinW"])
                ref.append(env.unwrapped.goal.p_BinW)
            if term or trunc:
                crashes += int(term)
                break
        if p:
            errs.append(hover_metrics(np.asarray(ref), np.asarray(p))["rmse_cm"])
    keys = ("x", "y", "z", "xyz")
    mean = {k: float(np.mean([e[k] for e in errs])) for k in keys} if errs else None
    return {
        "episodes": episodes,
        "crashes": crashes,
        "episode_s": episode_s,
        "settle_s": settle_s,
        "rmse_cm_mean": mean,
    }


def _budget_callback(budget_s: float, eval_every_s: float | None = None, eval_fn=None):
    """A stable-baselines3 callback that stops at the budget and records the learning curve:
    (timesteps, wall s, episode return, episode length) per finished episode. With
    ``eval_every_s``, it also calls ``eval_fn(model)`` that often and keeps (timesteps, wall s,
    result) in ``evals``; the time the evaluations take is left out of the training clock."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Budget(BaseCallback):
        def __init__(self):
            super().__init__()
            self.t0 = time.perf_counter()
            self.paused_s = 0.0
            self.next_eval_s = eval_every_s
            self.curve: list[tuple[int, float, float, float]] = []
            self.evals: list[dict] = []

        def wall_s(self) -> float:
            return time.perf_counter() - self.t0 - self.paused_s

        def _on_step(self) -> bool:
            wall = self.wall_s()
            for info in self.locals.get("infos", []):
                ep = info.get("episode")
                if ep is not None:
                    self.curve.append((self.num_timesteps, wall, float(ep["r"]), float(ep["l"])))
            if self.next_eval_s is not None and wall >= self.next_eval_s and wall < budget_s:
                t = time.perf_counter()
                result = eval_fn(self.model)
                self.paused_s += time.perf_counter() - t
                self.evals.append({"timesteps": self.num_timesteps, "train_wall_s": wall, **result})
                print(json.dumps(self.evals[-1]), file=sys.stderr, flush=True)
                self.next_eval_s += eval_every_s
            return wall < budget_s

    return Budget()


def _plot_learning_curve(curve: np.ndarray, path: Path) -> None:
    """Episode return (raw and a running mean) and episode length against env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    if len(curve):
        k = max(1, len(curve) // 50)
        smooth = np.convolve(curve[:, 2], np.ones(k) / k, mode="valid")
        ax[0].plot(curve[:, 0], curve[:, 2], ".", alpha=0.2, label="episode return")
        ax[0].plot(curve[k - 1 :, 0], smooth, label=f"mean of {k}")
        ax[1].plot(curve[:, 0], curve[:, 3] * 0.02, ".", alpha=0.3)
    ax[0].set(xlabel="env steps", ylabel="return", title="PPO on nanoflie/Hover-v0")
    ax[0].legend()
    ax[1].set(xlabel="env steps", ylabel="episode length (s)", title="time to crash or limit")
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def _training_env(args):
    """The VecNormalize'd training env: one single env, or ``--vector`` N of the vector env."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

    if args.vector:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from sb3_vector import SB3VectorEnv

        vec = gym.make_vec(
            "nanoflie/Hover-v0",
            num_envs=args.vector,
            vectorization_mode="vector_entry_point",
            action_level="setpoint",
            observation_source="ideal",
            config=TRAIN_CONFIG,
            physics=args.physics,
        )
        base = SB3VectorEnv(vec)
        base.seed(args.seed)
        base = VecMonitor(base)
    else:
        base = DummyVecEnv([make_env(TRAIN_CONFIG, args.seed)])
    return VecNormalize(base, norm_obs=True, norm_reward=False, clip_obs=10.0)


def _parse(argv: list[str] | None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget-min", type=float, default=15.0, help="training wall-clock budget")
    ap.add_argument("--out", default="runs/ppo_hover")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--eval-episodes", type=int, default=5)
    ap.add_argument(
        "--vector",
        type=int,
        default=0,
        metavar="N",
        help="train on N vehicles of the native vector env (0: one single env)",
    )
    ap.add_argument(
        "--physics",
        choices=("mujoco", "freeflight", "jax"),
        default="mujoco",
        help="the vector env's physics (with --vector; jax needs nanoflie[accel])",
    )
    ap.add_argument(
        "--n-steps",
        type=int,
        default=None,
        help="rollout steps per env (default 2048 / number of envs)",
    )
    ap.add_argument(
        "--eval-every-min",
        type=float,
        default=None,
        help="also evaluate during training, every this many training minutes",
    )
    args = ap.parse_args(argv)
    if args.vector < 0:
        ap.error("--vector must be >= 0")
    if args.physics != "mujoco" and not args.vector:
        ap.error("--physics needs --vector")
    return args


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)

    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    venv = _training_env(args)
    n_steps = args.n_steps or max(16, 2048 // venv.num_envs)
    model = PPO(
        "MlpPolicy",
        venv,
        seed=args.seed,
        n_steps=n_steps,
        batch_size=128,
        n_epochs=10,
        learning_rate=3e-4,
        gamma=0.99,
        gae_lambda=0.95,
        clip_range=0.2,
        ent_coef=0.0,
        policy_kwargs={"net_arch": [64, 64]},
        verbose=0,
    )

    def eval_fn(m):
        return evaluate(m, venv, args.eval_episodes, episode_s=20.0, settle_s=5.0)

    every = 60.0 * args.eval_every_min if args.eval_every_min else None
    budget = _budget_callback(60.0 * args.budget_min, every, eval_fn)
    t0 = time.perf_counter()
    model.learn(total_timesteps=10**9, callback=budget)
    train_s = time.perf_counter() - t0 - budget.paused_s
    model.save(out / "policy.zip")
    venv.save(str(out / "vecnormalize.pkl"))
    venv.training = False

    result = eval_fn(model)
    curve = np.array(budget.curve) if budget.curve else np.zeros((0, 4))
    _plot_learning_curve(curve, out / "learning_curve.png")
    summary = {
        "env": (
            f"vector N={args.vector} physics={args.physics}"
            if args.vector
            else "single (DummyVecEnv)"
        ),
        "n_steps_per_env": n_steps,
        "timesteps": int(model.num_timesteps),
        "train_wall_s": train_s,
        "train_steps_per_s": model.num_timesteps / train_s,
        "episodes": len(curve),
        "final_mean_return_last20": float(np.mean(curve[-20:, 2])) if len(curve) else None,
        "evaluations_during_training": budget.evals,
        "evaluation": result,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
