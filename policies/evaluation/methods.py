"""A method by name — a shipped learned variant (its weights on the companion's default engine)
or a baseline — as a policy for the in-process env (``uav-episode``, ``uav-eval``, ``uav-plot``,
``uav-pretrain``'s experts)."""

from __future__ import annotations

import logging
import zlib

import numpy as np

from companion.core.errors import CompanionError, PolicyLoadError
from companion.core.policy import Policy
from policies.runtime.backends import DEFAULT_BACKEND

log = logging.getLogger(__name__)


def make_policy(name: str, weights: str | None = None, backend: str = DEFAULT_BACKEND) -> Policy:
    """Build a policy by name: a baseline, or ``proposed`` (the shipped weights, or ``weights``)
    on the companion's default inference ``backend`` (see policies.runtime.backends)."""
    if name == "goal-shield":
        from policies.baselines.goal_shield import GoalShieldPolicy

        return GoalShieldPolicy()
    if name == "apf":
        from policies.baselines.apf import AdaptiveApfPolicy

        return AdaptiveApfPolicy()
    if name == "rrt-dwa":
        from policies.baselines.rrt_dwa import RrtDwaPolicy

        return RrtDwaPolicy()
    if name == "ego-planner":
        from policies.baselines.ego import EgoPlannerPolicy

        return EgoPlannerPolicy()
    if name == "cost-to-go":  # privileged: sees the true obstacle field (a teacher, not a baseline)
        from policies.baselines.cost_to_go import CostToGoExpert

        return CostToGoExpert()
    from policies.net.netspec import VARIANTS

    networks = network_methods()
    if name in networks:  # the shipped policy, its ablations, the PPO baseline, other shipped actors
        from policies.runtime.runner import WEIGHTS_DIR, PolicyRunner

        path = weights or WEIGHTS_DIR / f"{name}.safetensors"
        hint = "" if weights or name == "proposed" else (
            f" (train it: uav-pretrain --config policies/configs/pretrain.toml --set 'variant=\"{name}\"', "
            f"then pass --weights <out>/pretrain.safetensors)")
        try:
            return PolicyRunner.load(path, expected_variant=name if name in VARIANTS else None, backend=backend)
        except PolicyLoadError as exc:
            raise PolicyLoadError(f"{exc}{hint}") from exc
    raise CompanionError(f"unknown policy {name!r}; known: goal-shield, apf, rrt-dwa, ego-planner, cost-to-go, "
                         f"{', '.join(networks)}")


def network_methods() -> list[str]:
    """The methods that are a network: every variant (shipped or not), then any other actor
    shipped in policies/weights/ (:func:`shipped_networks`)."""
    from policies.net.netspec import VARIANTS

    return [*VARIANTS, *[n for n in shipped_networks() if n not in VARIANTS]]


def shipped_networks() -> list[str]:
    """The actors shipped in policies/weights/ (``NAME.safetensors`` beside its ``NAME.json``), by
    name: the variants' and any other, e.g. ``proposed-scratch``; each flies as a method of that
    name, its network and shield as its metadata says."""
    from policies.runtime.runner import WEIGHTS_DIR

    return sorted(p.name.removesuffix(".safetensors") for p in WEIGHTS_DIR.glob("*.safetensors")
                  if p.with_suffix(".json").is_file())


#: the suffix of a sampled network's rows (``uav-eval --sampled``): ``proposed-scratch~sampled``
SAMPLED_SUFFIX = "~sampled"


class SampledPolicy:
    """A network's stochastic policy, as its training rollouts flew it: each decision
    a = clip(μ + σ ⊙ ε, −1, 1), μ the runner's (deterministic) action, σ = exp(log_std) from the
    weights, ε ~ N(0, I) drawn at the episode's start and again every ``hold`` decisions: the
    run's ``sde_sample_freq`` for held exploration (its metadata), else every decision. The draws
    are seeded by (scenario, instance, episode seed), so a row is reproducible and every episode
    has its own. The shield, in the env, sees the sampled action, as in training. A baseline (no
    Gaussian) or a gSDE actor (its spread depends on the state) is refused with a CompanionError."""

    def __init__(self, runner) -> None:
        spec = getattr(runner, "spec", None)
        if spec is None:
            raise CompanionError("it samples a network's Gaussian; a baseline has none")
        if spec.exploration == "sde":
            raise CompanionError("gSDE actors are not sampled here: their spread depends on the state")
        self.runner = runner
        self.metadata = runner.metadata
        self.spec = runner.spec
        self.frames = runner.frames
        self.name = f"{runner.name}{SAMPLED_SUFFIX}"
        self.sigma = np.exp(np.asarray(runner.weights.tensors["log_std"], dtype=np.float64)).reshape(-1)
        ppo = ((self.metadata.get("training") or {}).get("ppo_config") or {})
        held = self.spec.exploration == "held"
        self.hold = max(1, int(ppo.get("sde_sample_freq") or 1)) if held else 1
        self._rng = np.random.default_rng(0)
        self._eps = np.zeros(3)
        self._k = 0

    def reset(self) -> None:
        self.runner.reset()
        self._k = 0

    def begin_episode(self, episode) -> None:
        code = zlib.crc32(str(episode.scenario).encode())
        self._rng = np.random.default_rng([code, int(episode.instance), int(episode.seed)])

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        mean = self.runner.act(obs)
        if self._k % self.hold == 0:
            self._eps = self._rng.standard_normal(3)
        self._k += 1
        return np.clip(mean + self.sigma * self._eps, -1.0, 1.0).astype(np.float32)
