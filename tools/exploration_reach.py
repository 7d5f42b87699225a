"""How far exploration alone moves the vehicle: the horizontal distance from its start after
``--decisions`` decisions (default 90, 3 s) of actions that are noise around a zero mean, on the
stage-1 layout (``curriculum-1``, training split), beta 1 (no guidance), shield on.

Two kinds of rows:

* ``--hold K,...``: Gaussian noise of spread ``--sigma`` (default 1, SB3's start) on the horizontal
  actions, clipped to +-1 as the env clips, each draw held for K decisions (K = 1: a new draw at
  every decision, as SB3's Gaussian samples); the vertical action 0.
* ``--config TOML`` (repeatable): a model built from random initialisation as ``uav-train`` builds
  it from that config (its exploration, its ``init_log_std``), flying its own sampled actions with
  its LSTM state carried, and gSDE's noise weights redrawn every ``sde_sample_freq`` decisions as a
  rollout redraws them; the row also gives the spread of its horizontal actions (the distribution's
  standard deviation, averaged over the decisions).

A fresh network's mean action is near 0, so both measure the exploration, not a policy.

    .venv/bin/python tools/exploration_reach.py --hold 1,5,15,30 \\
        --config policies/configs/scratch-vertical-narrow.toml --config policies/configs/scratch-sde.toml
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from companion.core.action import clip_action
from companion.core.errors import CompanionError

SCENARIO = "curriculum-1"


def _env():
    import simulator  # noqa: F401  (registers UAVNav-v0)
    from simulator.world.env import UAVNavEnv

    return UAVNavEnv(scenario=SCENARIO, instance=0, split="train", guidance_beta=1.0)


def _displacement(env, seed: int, act, decisions: int) -> float:
    """Horizontal distance from the start after ``decisions`` steps of ``act(t, obs)`` (fewer if the
    episode ends)."""
    obs, _ = env.reset(seed=seed)
    start = np.array(env.position_enu_m[:2], dtype=np.float64)
    for t in range(decisions):
        obs, _, terminated, truncated, _ = env.step(act(t, obs))
        if terminated or truncated:
            break
    return float(np.linalg.norm(np.asarray(env.position_enu_m[:2], dtype=np.float64) - start))


def held_noise(hold: int, sigma: float, episodes: int, decisions: int) -> dict[str, float]:
    env = _env()
    out: list[float] = []
    for k in range(episodes):
        rng = np.random.default_rng(k)
        draw = np.zeros(3)

        def act(t: int, _obs: dict, rng=rng) -> np.ndarray:
            nonlocal draw
            if t % hold == 0:
                draw = np.array([*rng.normal(0.0, sigma, 2), 0.0])
            return clip_action(draw).astype(np.float32)

        out.append(_displacement(env, 1000 + k, act, decisions))
    env.close()
    return {"median_m": float(np.median(out)), "p90_m": float(np.percentile(out, 90)), "sigma": sigma}


def fresh_model(config: Path, episodes: int, decisions: int) -> dict[str, float]:
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv

    from policies.net.model import build_model
    from policies.training.config import load_config, ppo_kwargs
    from policies.training.train import init_log_std

    cfg = load_config(config)
    env = _env()
    spec = cfg.network_spec()
    model = build_model(spec, DummyVecEnv([_env]), seed=cfg.seed, **ppo_kwargs(cfg))
    init_log_std(model, cfg)
    sampler = _Sampler(model.policy.eval(), cfg.sde_sample_freq if spec.uses_sde else None)
    out: list[float] = []
    for k in range(episodes):
        torch.manual_seed(k)
        sampler.reset()
        out.append(_displacement(env, 1000 + k, sampler.act, decisions))
    env.close()
    return {"median_m": float(np.median(out)), "p90_m": float(np.percentile(out, 90)),
            "sigma": float(np.mean(sampler.spreads))}


class _Sampler:
    """A fresh SB3 recurrent policy's sampled actions, one episode at a time: its LSTM state carried,
    gSDE's noise weights redrawn every ``sde_every`` decisions (None: the Gaussian, nothing to redraw)."""

    def __init__(self, policy, sde_every: int | None) -> None:
        self.policy = policy
        self.sde_every = sde_every
        self.spreads: list[float] = []

    def reset(self) -> None:
        import torch

        h = self.policy.lstm_hidden_state_shape
        self.state = (torch.zeros(h[0], 1, h[2]), torch.zeros(h[0], 1, h[2]))
        self.start = 1.0

    def act(self, t: int, obs: dict) -> np.ndarray:
        import torch

        if self.sde_every is not None and (t == 0 or (self.sde_every > 0 and t % self.sde_every == 0)):
            self.policy.reset_noise(1)
        obs_t = {key: torch.as_tensor(v[None]) for key, v in obs.items()}
        with torch.no_grad():
            dist, self.state = self.policy.get_distribution(obs_t, self.state, torch.tensor([self.start]))
            self.start = 0.0
            self.spreads.append(float(dist.distribution.stddev[0, :2].mean()))
            action = dist.get_actions(deterministic=False)[0].numpy()
        return clip_action(action).astype(np.float32)


def _holds(text: str) -> list[int]:
    try:
        holds = [int(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected decisions as whole numbers, e.g. 1,5,30, got {text!r}") from None
    if not holds or min(holds) < 1:
        raise argparse.ArgumentTypeError(f"each hold must be at least 1 decision, got {text!r}")
    return holds


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hold", type=_holds, default=[], metavar="K,...",
                    help="rows of Gaussian noise held K decisions per draw")
    ap.add_argument("--sigma", type=float, default=1.0, help="the held noise's spread (default 1)")
    ap.add_argument("--config", type=Path, action="append", default=[], metavar="TOML",
                    help="a uav-train config: a fresh model of it flies its own exploration (repeatable)")
    ap.add_argument("--episodes", type=int, default=12, help="episodes per row (default 12)")
    ap.add_argument("--decisions", type=int, default=90, help="decisions per episode (default 90, 3 s)")
    args = ap.parse_args(argv)
    if not (np.isfinite(args.sigma) and 0.0 < args.sigma <= 5.0):
        print(f"error: --sigma: must be a finite spread in (0, 5], got {args.sigma}", file=sys.stderr)
        return 2
    for flag, value in (("--episodes", args.episodes), ("--decisions", args.decisions)):
        if not 1 <= value <= 10_000:
            print(f"error: {flag}: must be in [1, 10000], got {value}", file=sys.stderr)
            return 2
    if not args.hold and not args.config:
        print("error: --hold or --config: nothing to measure", file=sys.stderr)
        return 2
    for c in args.config:
        if not c.is_file():
            print(f"error: --config: no such file: {c}", file=sys.stderr)
            return 2
    print(f"horizontal distance from the start after {args.decisions} decisions, {args.episodes} episodes per row "
          f"({SCENARIO}, beta 1, shield on, zero-mean actions)")
    print("| exploration | spread of a horizontal action | median m | p90 m |")
    print("|---|---|---|---|")
    for hold in args.hold:
        r = held_noise(hold, args.sigma, args.episodes, args.decisions)
        print(f"| Gaussian, a draw every {hold} decision{'s' if hold > 1 else ''} | {r['sigma']:.2f} | "
              f"{r['median_m']:.2f} | {r['p90_m']:.2f} |")
    for c in args.config:
        try:
            r = fresh_model(c, args.episodes, args.decisions)
        except CompanionError as exc:
            print(f"error: --config {c}: {exc}", file=sys.stderr)
            return 2
        print(f"| fresh model of {c} | {r['sigma']:.2f} | {r['median_m']:.2f} | {r['p90_m']:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
