"""The reorientation policy: PPO (stable-baselines3) on true poses; save/load without pickle; rollouts.

Policy folder (`kinefuse manip train --out DIR`):
    policy.safetensors   actor-critic weights (the SB3 MlpPolicy state dict)
    policy.json          architecture, observation/action sizes, steps, wall time, seed, the command
    curve.jsonl          learning curve: one line per PPO rollout (steps, wall s, mean successes and return
                         of the episodes finished in the last rollouts)
    curve.png            the curve as a plot
    train_state/         resumable state: optimizer state (torch, weights_only), step count
    tb/                  TensorBoard events of SB3
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from kinefuse.control.env import OBS_CLIP
from kinefuse.errors import InputError
from kinefuse.fileio import atomic_output, atomic_write_json

SHIPPED = Path(__file__).parent / "policies"


@dataclass
class PPOConfig:
    """PPO hyper-parameters (stable-baselines3 names) and the run length."""

    timesteps: int = 401_408  # the shipped reorient-cpu policy (98 rollouts of 4 x 1024 steps)
    n_envs: int = 4
    n_steps: int = 1024
    batch_size: int = 512
    n_epochs: int = 5
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    log_std_init: float = -1.0
    net_arch: list[int] = field(default_factory=lambda: [256, 256])
    seed: int = 0
    checkpoint_every: int = 200_000
    pose_source: str = "gt"  # what the actor sees in training: "gt", or "noise-range:CM,DEG" (pose-robust)
    asymmetric: bool = False  # the critic also sees the true pose (asymmetric actor-critic)
    init: str | None = None  # warm start from this policy folder or shipped name

    def __post_init__(self) -> None:
        for name in ("timesteps", "n_envs", "n_steps", "batch_size", "n_epochs", "checkpoint_every"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InputError(f"{name}: must be a positive int, got {v!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise InputError(f"seed: must be an int >= 0, got {self.seed!r}")


def _make_env(rank: int, seed: int, pose_source: str = "gt", privileged: bool = False):
    def thunk():
        from stable_baselines3.common.monitor import Monitor

        from kinefuse.control.env import ToolTipReorientEnv

        env = Monitor(
            ToolTipReorientEnv(pose_source, privileged=privileged), info_keywords=("successes", "lost")
        )
        env.reset(seed=seed + rank)
        return env

    return thunk


def _policy_class(n_actor_obs: int | None):
    """SB3's ActorCriticPolicy, or for an asymmetric actor-critic a subclass whose actor reads only the first
    `n_actor_obs` observation entries (the rest, the true pose, is zeroed before the actor's network)."""
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.torch_layers import FlattenExtractor

    if n_actor_obs is None:
        return ActorCriticPolicy

    class ActorView(FlattenExtractor):
        def __init__(self, observation_space):
            super().__init__(observation_space)
            mask = torch.zeros(int(np.prod(observation_space.shape)))
            mask[:n_actor_obs] = 1.0
            self.register_buffer("actor_mask", mask, persistent=False)  # rebuilt from n_actor_obs

        def forward(self, obs):
            return super().forward(obs) * self.actor_mask

    class AsymmetricActorCritic(ActorCriticPolicy):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, share_features_extractor=False, **kwargs)
            self.pi_features_extractor = self.features_extractor = ActorView(self.observation_space)

    return AsymmetricActorCritic


def _build_policy(env_or_spaces, net_arch, log_std_init, n_actor_obs: int | None = None):
    obs_space, act_space = env_or_spaces
    return _policy_class(n_actor_obs)(
        obs_space,
        act_space,
        lambda _: 0.0,
        net_arch=list(net_arch),
        log_std_init=log_std_init,
    )


def _warm_start(policy, init: str, n_actor_obs: int | None) -> None:
    """Load a ground-truth policy's weights into `policy`. For an asymmetric policy the first layers grow by
    the true-pose block: the actor keeps its weights on the observed pose, the critic reads the same weights
    from the true pose (it was trained where the two are equal)."""
    import torch
    from safetensors.torch import load_file

    from kinefuse.control.env import N_POSE_OBS

    old = load_file(str(resolve_policy(init) / "policy.safetensors"))
    new = policy.state_dict()
    for k, w in old.items():
        if k not in new:
            raise InputError(f"--init {init}: its weights do not fit this policy ({k})")
        if new[k].shape == w.shape:
            new[k] = w
            continue
        if n_actor_obs is None or w.ndim != 2 or new[k].shape[1] != w.shape[1] + N_POSE_OBS:
            raise InputError(
                f"--init {init}: {k} has shape {tuple(w.shape)}, this policy {tuple(new[k].shape)}"
            )
        grown = torch.zeros_like(new[k])
        pose = slice(n_actor_obs - N_POSE_OBS, n_actor_obs)
        if k.startswith("mlp_extractor.value_net"):
            grown[:, : n_actor_obs - N_POSE_OBS] = w[:, : n_actor_obs - N_POSE_OBS]
            grown[:, n_actor_obs:] = w[:, pose]
        else:
            grown[:, :n_actor_obs] = w
        new[k] = grown
    policy.load_state_dict(new)


def save_policy(policy, out: Path, meta: dict) -> None:
    from kinefuse.train.checkpoint import save_weights

    out.mkdir(parents=True, exist_ok=True)
    save_weights(out / "policy.safetensors", policy)
    atomic_write_json(out / "policy.json", meta)


def resolve_policy(path: str | Path) -> Path:
    """The policy folder of a path or a shipped policy's name ("reorient-cpu"); InputError if neither."""
    p = Path(path)
    if not p.exists() and (SHIPPED / str(path)).is_dir():
        p = SHIPPED / str(path)
    if not (p / "policy.safetensors").is_file() or not (p / "policy.json").is_file():
        shipped = sorted(q.name for q in SHIPPED.iterdir()) if SHIPPED.is_dir() else []
        raise InputError(
            f"--policy {path}: not a policy folder (needs policy.safetensors and policy.json); "
            f"shipped: {', '.join(shipped) or 'none'}"
        )
    return p


def load_policy(path: str | Path):
    """(policy, meta) from a policy folder or a shipped policy's name ("reorient-cpu")."""
    from gymnasium import spaces
    from safetensors.torch import load_file

    p = resolve_policy(path)
    meta = json.loads((p / "policy.json").read_text())
    obs = spaces.Box(-OBS_CLIP, OBS_CLIP, shape=(int(meta["obs_dim"]),), dtype=np.float32)
    act = spaces.Box(-1.0, 1.0, shape=(int(meta["act_dim"]),), dtype=np.float32)
    policy = _build_policy((obs, act), meta["net_arch"], meta["log_std_init"], meta.get("n_actor_obs"))
    policy.load_state_dict(load_file(str(p / "policy.safetensors")))
    policy.set_training_mode(False)
    policy.kinefuse_privileged = meta.get("n_actor_obs") is not None  # its env appends the true pose
    policy.kinefuse_hand = meta.get("hand")  # the hand it was trained for (None: ours, older policies)
    policy.kinefuse_source = str(path)
    return policy, meta


def check_policy_env(policy, env) -> None:
    """Refuse an environment the policy was not trained for: another hand (the policy.json "hand" record;
    ours for policies without one: `kinefuse.hand.signature_difference`), or other action or observation
    sizes.

    Raises:
        InputError: one line naming the policy and the difference.
    """
    from kinefuse.hand import hand_signature, record_signature, signature_difference

    name = getattr(policy, "kinefuse_source", "policy")
    diff = signature_difference(
        record_signature(getattr(policy, "kinefuse_hand", None)), hand_signature(env.hand)
    )
    if diff is not None:
        diff = diff.replace("the model was trained on", "the policy was trained for")
        raise InputError(f"--policy {name}: {diff}")
    for what, mine, theirs in (
        ("actions", policy.action_space.shape, env.action_space.shape),
        ("observations", policy.observation_space.shape, env.observation_space.shape),
    ):
        if tuple(mine) != tuple(theirs):
            raise InputError(
                f"--policy {name}: {what} of shape {tuple(mine)}, the environment's are {tuple(theirs)}"
            )


def _plot_curve(curve: list[dict], out: Path, title: str = "PPO, ground truth") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not curve:
        return
    steps = np.array([c["steps"] for c in curve]) / 1e6
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
    ax[0].plot(steps, [c["successes_mean"] for c in curve])
    ax[0].set(xlabel="environment steps (millions)", ylabel="successes / episode", title=title)
    ax[1].plot(steps, [c["return_mean"] for c in curve])
    ax[1].set(xlabel="environment steps (millions)", ylabel="episode return")
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_output(out) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def train_policy(out: str | Path, cfg: PPOConfig, resume: bool = False, log=print, command: str = "") -> dict:
    """Train the PPO policy on ground-truth poses into `out` (resumable with resume=True)."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    out = Path(out)
    state_dir = out / "train_state"
    if (out / "policy.json").exists() and not resume:
        raise InputError(f"--out {out}: a policy is already there (use --resume to continue it)")
    if resume and not ((out / "policy.json").exists() or (state_dir / "state.json").is_file()):
        raise InputError(f"--resume: --out {out} holds no policy run to resume; start it without --resume")
    out.mkdir(parents=True, exist_ok=True)
    model, venv, n_actor_obs = _new_ppo(out, cfg)
    done_steps, wall_before, curve = 0, 0.0, []
    if resume and (state_dir / "state.json").is_file():
        done_steps, wall_before, curve = _resume_ppo(model, out, state_dir, log)
    t0 = time.perf_counter()
    from kinefuse.hand import hand_record, load_hand

    hand_entry = hand_record(load_hand())  # the training environments' hand (ours)

    def wall_s() -> float:
        return round(wall_before + time.perf_counter() - t0, 1)

    def meta(steps: int) -> dict:
        return {
            "obs_dim": int(venv.observation_space.shape[0]),
            "act_dim": int(venv.action_space.shape[0]),
            "net_arch": list(cfg.net_arch),
            "log_std_init": cfg.log_std_init,
            "env": "kinefuse/ToolTipReorient-v0",
            "pose_source": cfg.pose_source,
            "n_actor_obs": n_actor_obs,
            "steps": int(steps),
            "wall_s": wall_s(),
            "config": asdict(cfg),
            "command": command,
            "cpu_count": os.cpu_count(),
            "hand": hand_entry,
        }

    def checkpoint(steps: int) -> None:
        from kinefuse.train.checkpoint import save_weights

        state_dir.mkdir(parents=True, exist_ok=True)
        save_weights(state_dir / "policy.safetensors", model.policy)
        with atomic_output(state_dir / "optimizer.pt") as tmp:
            torch.save(model.policy.optimizer.state_dict(), tmp)
        with atomic_output(out / "curve.jsonl") as tmp:
            Path(tmp).write_text("".join(json.dumps(c) + "\n" for c in curve))
        atomic_write_json(state_dir / "state.json", {"steps": int(steps), "wall_s": meta(steps)["wall_s"]})
        title = "PPO, ground truth" if cfg.pose_source == "gt" else f"PPO, actor sees {cfg.pose_source}"
        _plot_curve(curve, out / "curve.png", title + (" (asymmetric critic)" if cfg.asymmetric else ""))

    from tqdm import tqdm

    bar = tqdm(total=cfg.timesteps, initial=done_steps, desc="ppo", unit="step", unit_scale=True)
    rollout_ends: list[tuple[int, float]] = []  # (steps, time) at each rollout's end, for the throughput
    callback = _curve_callback(BaseCallback, cfg, bar, done_steps, wall_s, curve, rollout_ends, checkpoint)
    remaining = cfg.timesteps - done_steps
    if remaining > 0:
        model.learn(remaining, callback=callback, reset_num_timesteps=done_steps == 0, progress_bar=False)
    bar.close()
    checkpoint(model.num_timesteps)
    m = meta(model.num_timesteps)
    m["final_successes_mean"] = curve[-1]["successes_mean"] if curve else None
    if len(rollout_ends) >= 2:  # environment steps/s of training, policy updates included, start excluded
        (s0, t0_), (s1, t1_) = rollout_ends[0], rollout_ends[-1]
        m["train_steps_per_s"] = round((s1 - s0) / max(t1_ - t0_, 1e-9), 1)
    save_policy(model.policy, out, m)
    venv.close()
    log(f"policy: {model.num_timesteps:,} steps in {m['wall_s']:.0f} s -> {out}")
    return m


def _new_ppo(out: Path, cfg: PPOConfig):
    """A fresh PPO model (seeded; warm-started from `cfg.init` if given) on `cfg.n_envs` training
    environments, logging to `out`/tb. Returns (model, vec env, actor observations of an asymmetric critic's
    policy or None)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    torch.set_num_threads(1)
    torch.manual_seed(cfg.seed)
    from kinefuse.control.pose_sources import make_pose_source

    make_pose_source(cfg.pose_source)  # a bad spec fails here, not in a subprocess
    fns = [_make_env(i, cfg.seed * 1000, cfg.pose_source, cfg.asymmetric) for i in range(cfg.n_envs)]
    venv = SubprocVecEnv(fns, start_method="forkserver") if cfg.n_envs > 1 else DummyVecEnv(fns)
    venv.seed(cfg.seed * 1000)
    n_actor_obs = None
    if cfg.asymmetric:
        from kinefuse.control.env import N_POSE_OBS

        n_actor_obs = int(venv.observation_space.shape[0]) - N_POSE_OBS
    model = PPO(
        _policy_class(n_actor_obs),
        venv,
        n_steps=cfg.n_steps,
        batch_size=cfg.batch_size,
        n_epochs=cfg.n_epochs,
        learning_rate=cfg.learning_rate,
        gamma=cfg.gamma,
        gae_lambda=cfg.gae_lambda,
        clip_range=cfg.clip_range,
        ent_coef=cfg.ent_coef,
        policy_kwargs={"net_arch": list(cfg.net_arch), "log_std_init": cfg.log_std_init},
        seed=cfg.seed,
        device="cpu",
        tensorboard_log=str(out / "tb"),
        verbose=0,
    )
    if cfg.init is not None:
        _warm_start(model.policy, cfg.init, n_actor_obs)
    return model, venv, n_actor_obs


def _resume_ppo(model, out: Path, state_dir: Path, log) -> tuple[int, float, list[dict]]:
    """Load the last checkpoint (weights, optimizer, step count) into `model`; returns the steps done, the
    wall time spent so far and the learning curve."""
    import torch
    from safetensors.torch import load_file

    st = json.loads((state_dir / "state.json").read_text())
    model.policy.load_state_dict(load_file(str(state_dir / "policy.safetensors")))
    model.policy.optimizer.load_state_dict(torch.load(state_dir / "optimizer.pt", weights_only=True))
    done_steps, wall_before = int(st["steps"]), float(st["wall_s"])
    model.num_timesteps = done_steps
    curve = []
    if (out / "curve.jsonl").is_file():
        curve = [json.loads(s) for s in (out / "curve.jsonl").read_text().splitlines() if s.strip()]
    log(f"resuming at step {done_steps:,}")
    return done_steps, wall_before, curve


def _curve_callback(
    base, cfg: PPOConfig, bar, done_steps: int, wall_s, curve: list, rollout_ends: list, checkpoint
):
    """The training callback (a `base`: stable_baselines3's BaseCallback): moves the progress bar, appends a
    point to `curve` and the time to `rollout_ends` at each rollout's end, logs the successes and lost share
    to TensorBoard and calls `checkpoint(steps)` every `cfg.checkpoint_every` steps."""

    class Curve(base):
        def __init__(self):
            super().__init__()
            self._last_ckpt = done_steps

        def _on_step(self) -> bool:
            bar.n = self.num_timesteps
            return True

        def _on_rollout_end(self) -> None:
            rollout_ends.append((int(self.num_timesteps), time.perf_counter()))
            eps = list(self.model.ep_info_buffer)
            if eps:
                c = {
                    "steps": int(self.num_timesteps),
                    "wall_s": wall_s(),
                    "successes_mean": float(np.mean([e["successes"] for e in eps])),
                    "return_mean": float(np.mean([e["r"] for e in eps])),
                    "length_mean": float(np.mean([e["l"] for e in eps])),
                    "lost_share": float(np.mean([e["lost"] for e in eps])),
                    "episodes": len(eps),
                }
                curve.append(c)
                self.logger.record("kinefuse/successes_per_episode", c["successes_mean"])
                self.logger.record("kinefuse/lost_share", c["lost_share"])
                bar.set_postfix(succ=f"{c['successes_mean']:.2f}", ret=f"{c['return_mean']:.0f}")
                bar.refresh()
            if self.num_timesteps - self._last_ckpt >= cfg.checkpoint_every:
                checkpoint(self.num_timesteps)
                self._last_ckpt = self.num_timesteps

    return Curve()


def rollout(policy, env, seed: int, deterministic: bool = True) -> dict:
    """One episode of `policy` in `env` from reset(seed): successes, steps, lost, mean pose error."""
    obs, info = env.reset(seed=seed)
    pos_err, ang_err = [], []
    while True:
        action, _ = policy.predict(obs, deterministic=deterministic)
        obs, _, terminated, truncated, info = env.step(action)
        pos_err.append(info["pose_error_m"])
        ang_err.append(info["pose_error_deg"])
        if terminated or truncated:
            break
    return {
        "successes": int(info["successes"]),
        "steps": int(info["steps"]),
        "lost": bool(terminated),
        "pose_error_cm": 100.0 * float(np.mean(pos_err)),
        "pose_error_deg": float(np.mean(ang_err)),
    }
