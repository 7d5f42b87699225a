"""``uav-pretrain``: DAgger warm start of the CNN-LSTM actor-critic from a scripted expert.

RecurrentPPO from a random policy needs millions of steps before it reaches the goal
reliably (on these 2 cores our first 1.13 M steps reached 10 %). This command gives PPO a
starting point instead: it clones a scripted ``expert`` (default ``goal-shield``: fly at the goal, the shield avoids;
the shipped policy's recipe, ``pretrain-ctg.toml``, the privileged ``cost-to-go`` planner) into the *same* SB3 policy that ``uav-train`` optimises, then hands it over
as a resume directory, so PPO fine-tunes it with the shield and its reward in the loop.

DAgger (Ross et al., 2011): in round ``k`` each episode is flown by the expert with
probability ``expert_fraction[k]`` and by the current learner otherwise; every step is
labelled with the expert's action for the observation the learner saw; the data of all
rounds is kept and the network is trained on it with

* the actor's Gaussian mean regressed on the expert action (MSE), and
* the critic regressed on the discounted Monte-Carlo return of the flown episode
  (normalised by the returns' standard deviation), so PPO starts with a useful baseline.
  The returns are taken in the reward units of the fine-tuning config the resume directory
  carries (its ``reward_scale``), so the critic predicts what ``uav-train --resume`` feeds it.

The fused layer after the CNN sees 5,760 LiDAR features and 15 state values (goal, velocity,
previous action, aux) under one default initialisation, so the goal starts as a whisper: a
clone trained that way flew "forward-ish" whatever the goal said (seen: goal behind → full
speed ahead; goal above → no climb). ``state_init_gain`` scales the state columns of that
layer's initial weights (an initialisation only; architecture and parameter count unchanged).

The executed action carries Gaussian noise (``action_noise``, DART, Laskey et al. 2017)
while the label stays the expert's clean action. Without it the observation's previous
action equals the previous label on expert-driven steps, and the network learns to copy it
(the "copycat" shortcut of behaviour cloning with action history): a low training loss,
and in closed loop a policy that repeats itself instead of following the goal. A teacher
whose labels change slowly along a path (cost-to-go) makes a_{t−1} a good predictor even
through that noise; ``prev_action_noise`` also perturbs the *observed* previous action in
the training batches (fresh noise each epoch, labels and stored data untouched).

Training sees episodes in chunks of ``seq_len`` steps; each chunk starts from the LSTM
state the *current* network has at that step: before every epoch the states are recomputed
by running each episode from its start (:func:`refresh_states`), so the LSTM learns on
states it will meet in flight, not on stale ones from the network that collected the data.

Every network variant goes through it: the feedforward ones (``no-lstm``, and ``ppo``, the
single-frame baseline) train on the same chunks step by step, with no state to carry, so
an ablation differs from the shipped policy in its network only, not in its training.

Any exported actor becomes a PPO warm start the same way: ``init_actor`` loads it (the
critic starts fresh) and ``fit = "critic"`` freezes the actor path, so the rounds — flown by
that actor, with the action noise PPO will explore with — only fit the critic to its returns
(``policies/configs/critic-fit.toml``; how the ablations and the PPO baseline were fine-tuned).

Writes to ``--out`` (default ``runs/pretrain``): ``resume/`` (a train-state directory whose
config is the PPO fine-tuning config: continue with ``uav-train --resume <out>/resume``),
``pretrain.safetensors`` (+ ``.json``, the actor, loadable by ``policies.runtime.runner``),
``rounds.json`` (validation after each round) and ``config.json``.

    uav-pretrain --out runs/pretrain
    uav-pretrain --set steps_per_round=[20000] --set expert_fraction=[1.0] --set epochs_per_round=[1] \\
                 --set validation=false
    uav-train --resume runs/pretrain/resume --out runs/finetune
"""

from __future__ import annotations

import json
import logging
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, get_args

import gymnasium as gym
import numpy as np
import torch
from sb3_contrib.common.recurrent.type_aliases import RNNStates
from stable_baselines3.common.vec_env import DummyVecEnv

import simulator  # noqa: F401  (registers UAVNav-v0)
from companion.core import action as action_mod
from companion.core.cli_args import ProgressLine
from companion.core.errors import ConfigError
from companion.core.policy import Policy
from companion.core.shield import Shield
from companion.core.spec import ACTION
from policies.net.model import actor_from_policy, build_model, load_actor_into_policy, variant_spec
from policies.net.network import SB3_ACTOR_PREFIXES
from policies.runtime.runner import PolicyRunner
from policies.training.config import TrainConfig
from policies.training.export import export_actor
from policies.training.pretrain_config import PretrainConfig
from policies.training.train_state import TrainState, load_policy_weights, save_train_state
from policies.training.validation import episode_set, evaluate

logger = logging.getLogger(__name__)


# ------------------------------------------------------------------------------ the data

@dataclass
class Chunk:
    """Up to ``seq_len`` consecutive steps of one episode, with the learner's LSTM state
    (actor h, c, critic h, c; each (256,)) before the first of them."""

    lidar: np.ndarray   # (L, frames, 5, 72) float32
    state: np.ndarray   # (L, 15) float32
    target: np.ndarray  # (L, 3) expert action
    ret: np.ndarray     # (L,) discounted return from each step
    h0: np.ndarray      # (4, hidden) float32

    def __len__(self) -> int:
        return len(self.target)


@dataclass
class RoundStats:
    steps: int
    episodes: int
    expert_episodes: int
    success_rate: float
    collision_rate: float
    learner_success_rate: float


def _expert(name: str, through_shield: bool = False) -> Policy:
    from policies.evaluation.methods import make_policy

    if name not in get_args(PretrainConfig.model_fields["expert"].annotation):
        raise ConfigError(f"pretrain.expert: unknown expert {name!r}")
    expert = make_policy(name)
    return ShieldedExpert(expert) if through_shield else expert


class ShieldedExpert:
    """An expert whose label already carries the shield's correction, for the ``no-shield``
    ablation: the env there has no shield, and the scripted experts lean on it (goal-shield
    flies straight at the goal and lets the shield avoid). The label is the action whose
    mapped velocity is the shielded velocity, so the learner has to do the avoiding itself.

    The shield sees the observation's current frame (pooled ranges / max range, float32), the
    same ranges the env's shield would use up to float32 rounding.
    """

    def __init__(self, inner: Policy) -> None:
        self.inner = inner
        self.name = f"{inner.name}+shield"
        self.frames = inner.frames
        self._shield = Shield()
        self._max_range = self._shield.geometry.max_range_m

    def reset(self) -> None:
        self.inner.reset()

    def begin_episode(self, episode: Any) -> None:
        begin = getattr(self.inner, "begin_episode", None)
        if begin is not None:
            begin(episode)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        a = action_mod.clip_action(self.inner.act(obs))
        pooled = np.asarray(obs["lidar"][0], dtype=np.float64) * self._max_range
        vx, vy, vz = self._shield.apply(action_mod.clipped_to_velocity(a), pooled).velocity_m_s.tolist()
        vm = ACTION.v_max_m_s
        return action_mod.clip_action(np.array([vx / vm, vy / vm, vz / (vm * ACTION.vertical_scale)]))


def _begin(expert: Policy, env: gym.Env) -> None:
    expert.reset()
    begin = getattr(expert, "begin_episode", None)
    if begin is not None:
        begin(env.unwrapped.episode)


def discounted_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    out = np.empty_like(rewards, dtype=np.float64)
    acc = 0.0
    for i in range(len(rewards) - 1, -1, -1):
        acc = float(rewards[i]) + gamma * acc
        out[i] = acc
    return out


class _Episode:
    def __init__(self, expert_driven: bool) -> None:
        self.expert_driven = expert_driven
        self.lidar: list[np.ndarray] = []
        self.state: list[np.ndarray] = []
        self.target: list[np.ndarray] = []
        self.reward: list[float] = []
        self.h0: list[np.ndarray] = []  # one per chunk

    def chunks(self, seq_len: int, gamma: float, reward_scale: float = 1.0) -> list[Chunk]:
        ret = discounted_returns(np.asarray(self.reward) * reward_scale, gamma).astype(np.float32)
        lidar = np.stack(self.lidar)
        state = np.stack(self.state)
        target = np.stack(self.target).astype(np.float32)
        return [Chunk(lidar[i:i + seq_len], state[i:i + seq_len], target[i:i + seq_len],
                      ret[i:i + seq_len], self.h0[k])
                for k, i in enumerate(range(0, len(ret), seq_len))]


def _obs_tensors(obs: list[dict[str, np.ndarray]]) -> dict[str, torch.Tensor]:
    return {"lidar": torch.from_numpy(np.stack([o["lidar"] for o in obs]).astype(np.float32)),
            "state": torch.from_numpy(np.stack([o["state"] for o in obs]).astype(np.float32))}


@torch.no_grad()
def collect(policy: Any, envs: list[gym.Env], experts: list[Policy], steps: int,
            expert_fraction: float, cfg: PretrainConfig, rng: np.random.Generator,
            reward_scale: float = 1.0, progress: ProgressLine | None = None) -> tuple[list[list[Chunk]], RoundStats]:
    """Fly ``steps`` env steps over ``envs``; every step labelled by that env's expert.
    Returns the data as episodes, each a list of consecutive chunks; their returns are in
    ``reward_scale`` units (the fine-tuning config's, see the module doc); ``progress`` counts the steps."""
    policy.set_training_mode(False)
    n = len(envs)
    recurrent = is_recurrent(policy)
    hidden = policy.lstm_actor.hidden_size if recurrent else 0
    zeros = torch.zeros(1, n, hidden)
    states = RNNStates((zeros.clone(), zeros.clone()), (zeros.clone(), zeros.clone()))
    obs = [env.reset(seed=int(rng.integers(2**31 - 1)))[0] for env in envs]
    for expert, env in zip(experts, envs, strict=True):
        _begin(expert, env)
    episodes = [_Episode(bool(rng.random() < expert_fraction)) for _ in envs]
    starts = torch.ones(n)
    chunks: list[list[Chunk]] = []
    outcomes: list[tuple[bool, str]] = []
    for t in range(math.ceil(steps / n)):
        if progress is not None:
            progress.update(t * n, note=f"{len(outcomes)} episodes")
        obs_t = _obs_tensors(obs)
        before = torch.cat([states.pi[0], states.pi[1], states.vf[0], states.vf[1]], dim=0)  # (4, n, H)
        if recurrent:
            learner, _, _, states = policy(obs_t, states, starts, deterministic=True)
        else:
            learner, _, _ = policy(obs_t, deterministic=True)
        learner = learner.clamp(-1.0, 1.0).numpy()
        starts = torch.zeros(n)
        for i, env in enumerate(envs):
            ep = episodes[i]
            label = np.asarray(experts[i].act(obs[i]), dtype=np.float32)
            if len(ep.reward) % cfg.seq_len == 0:
                ep.h0.append(before[:, i, :].numpy().copy())
            ep.lidar.append(obs[i]["lidar"].astype(np.float32))
            ep.state.append(obs[i]["state"].astype(np.float32))
            ep.target.append(label)
            action = label if ep.expert_driven else learner[i]
            if cfg.action_noise > 0.0:
                action = np.clip(action + rng.normal(0.0, cfg.action_noise, 3), -1.0, 1.0)
            obs[i], reward, terminated, truncated, info = env.step(action)
            ep.reward.append(float(reward))
            if terminated or truncated:
                chunks.append(ep.chunks(cfg.seq_len, cfg.gamma, reward_scale))
                outcomes.append((ep.expert_driven, str(info["outcome"])))
                obs[i] = env.reset()[0]
                _begin(experts[i], env)
                episodes[i] = _Episode(bool(rng.random() < expert_fraction))
                starts[i] = 1.0
                for t in (states.pi[0], states.pi[1], states.vf[0], states.vf[1]):
                    t[:, i, :] = 0.0
    # unfinished episodes: keep their steps as data (returns truncated at the cut)
    for ep in episodes:
        if ep.reward:
            chunks.append(ep.chunks(cfg.seq_len, cfg.gamma, reward_scale))
    learner_runs = [o for e, o in outcomes if not e]
    stats = RoundStats(
        steps=int(sum(len(c) for ep in chunks for c in ep)), episodes=len(outcomes),
        expert_episodes=sum(e for e, _ in outcomes),
        success_rate=float(np.mean([o == "goal" for _, o in outcomes])) if outcomes else float("nan"),
        collision_rate=float(np.mean([o == "collision" for _, o in outcomes])) if outcomes else float("nan"),
        learner_success_rate=float(np.mean([o == "goal" for o in learner_runs])) if learner_runs else float("nan"),
    )
    return chunks, stats


# ------------------------------------------------------------------------------ training

#: a_{t-1} in the observation's state vector: [goal (3), v (3), a_{t-1} (3), m_t (6)] (docs/design.md §6.1)
PREV_ACTION = slice(6, 9)


def _batch(chunks: list[Chunk], seq_len: int) -> dict[str, torch.Tensor]:
    b = len(chunks)
    c0 = chunks[0]
    lidar = np.zeros((b, seq_len, *c0.lidar.shape[1:]), np.float32)
    state = np.zeros((b, seq_len, c0.state.shape[1]), np.float32)
    target = np.zeros((b, seq_len, 3), np.float32)
    ret = np.zeros((b, seq_len), np.float32)
    mask = np.zeros((b, seq_len), np.float32)
    for k, c in enumerate(chunks):
        n = len(c)
        lidar[k, :n], state[k, :n], target[k, :n], ret[k, :n], mask[k, :n] = (
            c.lidar, c.state, c.target, c.ret, 1.0)
    h0 = torch.from_numpy(np.stack([c.h0 for c in chunks], axis=1))  # (4, b, H)
    flat = (b * seq_len,)
    return {"lidar": torch.from_numpy(lidar).reshape(*flat, *c0.lidar.shape[1:]),
            "state": torch.from_numpy(state).reshape(*flat, -1),
            "target": torch.from_numpy(target).reshape(*flat, 3),
            "ret": torch.from_numpy(ret).reshape(flat), "mask": torch.from_numpy(mask).reshape(flat),
            "h0": h0}


def is_recurrent(policy: Any) -> bool:
    """RecurrentPPO's policy (an actor and a critic LSTM) rather than PPO's feedforward one."""
    return hasattr(policy, "lstm_actor")


def policy_outputs(policy: Any, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """Actor mean (N, 3) and value (N,) for sequence-major flattened chunks."""
    obs = {"lidar": batch["lidar"], "state": batch["state"]}
    if not is_recurrent(policy):  # the no-lstm / ppo variants: each step on its own
        latent_pi, latent_vf = policy.mlp_extractor(policy.extract_features(obs))
        return policy.action_net(latent_pi), policy.value_net(latent_vf).squeeze(-1)
    features = policy.extract_features(obs, policy.features_extractor)
    h0 = batch["h0"]
    starts = torch.zeros(features.shape[0])
    latent_pi, _ = policy._process_sequence(features, (h0[0:1], h0[1:2]), starts, policy.lstm_actor)
    latent_vf, _ = policy._process_sequence(features, (h0[2:3], h0[3:4]), starts, policy.lstm_critic)
    mean = policy.action_net(policy.mlp_extractor.forward_actor(latent_pi))
    value = policy.value_net(policy.mlp_extractor.forward_critic(latent_vf)).squeeze(-1)
    return mean, value


@torch.no_grad()
def refresh_states(policy: Any, episodes: list[list[Chunk]], seq_len: int) -> None:
    """Recompute every chunk's initial LSTM state with the *current* network (R2D2's
    "stored state" made fresh): run each episode's chunks in order from the zero state. The
    states stored at collection time come from an older network; training on them teaches
    the LSTM to start from states it will never produce in flight."""
    policy.set_training_mode(False)
    hidden = policy.lstm_actor.hidden_size
    n = len(episodes)
    states = [torch.zeros(1, n, hidden) for _ in range(4)]
    longest = max((len(e) for e in episodes), default=0)
    for k in range(longest):
        idx = [i for i, e in enumerate(episodes) if len(e) > k]
        chunks = [episodes[i][k] for i in idx]
        sel = torch.tensor(idx)
        for c, i in zip(chunks, idx, strict=True):
            c.h0 = np.stack([states[j][0, i].numpy() for j in range(4)]).astype(np.float32)
        if k + 1 == longest:
            break
        b = _batch(chunks, seq_len)
        features = policy.extract_features({"lidar": b["lidar"], "state": b["state"]}, policy.features_extractor)
        seq = features.reshape(len(idx), seq_len, -1).swapaxes(0, 1)
        for lstm, (hj, cj) in ((policy.lstm_actor, (0, 1)), (policy.lstm_critic, (2, 3))):
            h0 = states[hj][:, sel].contiguous()
            c0 = states[cj][:, sel].contiguous()
            _, (h1, c1) = lstm(seq, (h0, c0))  # a short last chunk's state is never used
            states[hj][:, sel] = h1
            states[cj][:, sel] = c1


def train_epochs(policy: Any, episodes: list[list[Chunk]], epochs: int, cfg: PretrainConfig,
                 rng: np.random.Generator, progress: str | None = None) -> dict[str, float]:
    """``epochs`` passes over the data (each after :func:`refresh_states`); returns the last
    epoch's mean losses; ``progress`` (e.g. ``"round 1/3:"``) heads a progress line on stderr."""
    chunks = [c for e in episodes for c in e]
    if not chunks or epochs == 0:
        return {}
    policy.set_training_mode(True)
    opt = policy.optimizer
    for group in opt.param_groups:
        group["lr"] = cfg.learning_rate
    all_ret = np.concatenate([c.ret for c in chunks])
    ret_mean, ret_std = float(all_ret.mean()), float(all_ret.std()) + 1e-6
    stats: dict[str, float] = {}
    for epoch in range(epochs):
        if cfg.refresh_states and is_recurrent(policy):
            t_r = time.perf_counter()
            refresh_states(policy, episodes, cfg.seq_len)
            policy.set_training_mode(True)
            logger.info("pretrain refreshed LSTM states of %d chunks in %.1f s", len(chunks), time.perf_counter() - t_r)
        order = rng.permutation(len(chunks))
        sums = {"actor_mse": 0.0, "value_mse_norm": 0.0}
        batches = 0
        t0 = time.perf_counter()
        bar = progress and ProgressLine("uav-pretrain", f"{progress} training epoch {epoch + 1}/{epochs}:", math.ceil(len(order) / cfg.batch_sequences), "batches")
        for s in range(0, len(order), cfg.batch_sequences):
            if bar:
                bar.update(batches)
            batch = _batch([chunks[j] for j in order[s:s + cfg.batch_sequences]], cfg.seq_len)
            if cfg.prev_action_noise > 0.0:
                prev = batch["state"][:, PREV_ACTION]
                noise = torch.from_numpy(rng.normal(0.0, cfg.prev_action_noise, tuple(prev.shape)).astype(np.float32))
                batch["state"][:, PREV_ACTION] = (prev + noise).clamp(-1.0, 1.0)
            mean, value = policy_outputs(policy, batch)
            m = batch["mask"]
            denom = m.sum().clamp_min(1.0)
            actor = (((mean - batch["target"]) ** 2).sum(-1) * m).sum() / denom
            vnorm = (value - ret_mean) / ret_std - (batch["ret"] - ret_mean) / ret_std
            vloss = ((vnorm ** 2) * m).sum() / denom
            loss = actor + cfg.value_coef * vloss
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.max_grad_norm)
            opt.step()
            sums["actor_mse"] += actor.item()
            sums["value_mse_norm"] += vloss.item()
            batches += 1
        stats = {k: v / max(batches, 1) for k, v in sums.items()}
        samples = int(sum(len(c) for c in chunks))
        logger.info("pretrain epoch=%d/%d samples=%d actor_mse=%.4f value_mse_norm=%.4f samples_per_s=%.0f",
                    epoch + 1, epochs, samples, stats["actor_mse"], stats["value_mse_norm"], samples / (time.perf_counter() - t0))
    policy.set_training_mode(False)
    return stats


def freeze_actor(policy: Any) -> int:
    """``requires_grad = False`` on the actor path (:data:`SB3_ACTOR_PREFIXES`: the shared
    extractor, the actor LSTM, the pi head, action_net, log_std); returns how many tensors.
    The actor loss is still computed and logged, it just moves nothing."""
    prefixes = tuple(SB3_ACTOR_PREFIXES.values())
    n = 0
    for name, p in policy.named_parameters():
        if name.startswith(prefixes):
            p.requires_grad_(False)
            n += 1
    return n


def scale_state_inputs(policy: Any, gain: float) -> None:
    """Multiply the initial weights from the state vector into the extractor's first fused
    layer by ``gain``: an initialisation choice, the network is unchanged."""
    enc = policy.features_extractor
    first = enc.mlp[0]
    with torch.no_grad():
        first.weight[:, enc.cnn_dim:] *= gain


# ------------------------------------------------------------------------------ the rounds

def pretrain(cfg: PretrainConfig, out: Path, train_cfg: TrainConfig) -> list[dict[str, Any]]:
    """Run every DAgger round; writes ``out`` as described in the module doc."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(cfg.model_dump_json(indent=2) + "\n")
    print(f"uav-pretrain: {len(cfg.steps_per_round)} DAgger round(s) of {', '.join(f'{s:,}' for s in cfg.steps_per_round)} steps, expert {cfg.expert}, {cfg.n_envs} envs; writing {out}", file=sys.stderr, flush=True)
    torch.set_num_threads(cfg.torch_threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    spec = variant_spec(cfg.variant)
    kwargs = {"scenario": cfg.scenario, "instance": None, "split": "train", "shield": train_cfg.shield,
              "shield_reward": train_cfg.shield, "frame_stack": train_cfg.frame_stack,
              "guidance_beta": 1.0, "max_steps": cfg.max_episode_steps, "response_spread": cfg.response_spread}
    envs = [gym.make("UAVNav-v0", **kwargs) for _ in range(cfg.n_envs)]
    model = build_model(spec, DummyVecEnv([lambda: gym.make("UAVNav-v0", **kwargs)]), seed=cfg.seed)
    policy = model.policy
    if cfg.init_from is not None:
        load_policy_weights(policy, cfg.init_from, cfg.variant)
        logger.info("pretrain init_from=%s", cfg.init_from)
    elif cfg.init_actor is not None:
        load_actor_into_policy(policy, PolicyRunner.load(cfg.init_actor, expected_variant=cfg.variant).actor)
        logger.info("pretrain init_actor=%s", cfg.init_actor)
    else:
        scale_state_inputs(policy, cfg.state_init_gain)
    if cfg.fit == "critic":
        frozen = freeze_actor(policy)
        logger.info("pretrain fit=critic: %d actor-path tensors frozen", frozen)
    experts = [_expert(cfg.expert, through_shield=not train_cfg.shield) for _ in envs]
    if not train_cfg.shield:
        logger.info("pretrain variant=%s flies without the shield: labels are %s", cfg.variant, experts[0].name)
    data: list[list[Chunk]] = []
    rounds: list[dict[str, Any]] = []
    try:
        for k, (steps, frac, epochs) in enumerate(zip(cfg.steps_per_round, cfg.expert_fraction,
                                                      cfg.epochs_per_round, strict=True)):
            t0 = time.perf_counter()
            if cfg.fresh_data and cfg.fresh_data[k]:
                data = []
            stage = f"round {k + 1}/{len(cfg.steps_per_round)}:"
            new, cstats = collect(policy, envs, experts, steps, frac, cfg, rng, train_cfg.reward_scale, ProgressLine("uav-pretrain", f"{stage} collecting", steps, "steps"))
            data.extend(new)
            t1 = time.perf_counter()
            logger.info("pretrain round=%d collected=%d episodes=%d success=%.3f learner_success=%.3f steps_per_s=%.0f",
                        k, cstats.steps, cstats.episodes, cstats.success_rate, cstats.learner_success_rate, cstats.steps / (t1 - t0))
            losses = train_epochs(policy, data, epochs, cfg, rng, progress=stage)
            t2 = time.perf_counter()
            record: dict[str, Any] = {"round": k, "expert_fraction": frac, "collected": vars(cstats),
                                      "dataset_steps": int(sum(len(c) for e in data for c in e)),
                                      "losses": losses, "collect_s": t1 - t0, "train_s": t2 - t1}
            if cfg.fit == "actor-critic":
                with torch.no_grad():
                    policy.log_std.fill_(cfg.init_log_std)
            actor = actor_from_policy(policy, spec)
            if cfg.validation:
                print(f"uav-pretrain: {stage} flying the validation episodes", file=sys.stderr, flush=True)
                summary = evaluate(actor, episode_set(train_cfg.evaluation), **train_cfg.validation_options())
                record["validation"] = summary.as_dict()
            rounds.append(record)
            (out / "rounds.json").write_text(json.dumps(rounds, indent=1) + "\n")
            export_actor(actor, out / "pretrain.safetensors", training_steps=0,
                         evaluation=record.get("validation", {}),
                         extra={"pretrain": {"expert": cfg.expert, "rounds": k + 1,
                                             "dataset_steps": record["dataset_steps"]}})
            model.num_timesteps = 0
            save_train_state(model, TrainState(), train_cfg, out / "resume",
                             source=f"uav-pretrain expert={cfg.expert} rounds={k + 1}")
    finally:
        for env in envs:
            env.close()
    return rounds
