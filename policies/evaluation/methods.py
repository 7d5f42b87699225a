"""A method by name — a shipped learned variant (its weights on the companion's default engine)
or a baseline — as a policy for the in-process env (``uav-episode``, ``uav-eval``, ``uav-plot``,
``uav-pretrain``'s experts)."""

from __future__ import annotations

import logging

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
