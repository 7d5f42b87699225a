"""What ``uav-bench startup`` runs in a fresh interpreter, once per round.

    python -m policies.commands.startup_probe METHOD WEIGHTS|- BACKEND

Times importing the policy code, loading ``METHOD`` (building and self-checking the backend) and
building and resetting the env, and prints one JSON line: the three stages, their total, the
backend and which of the heavy training packages the start-up pulled in. The packages above this
module (``policies``, ``policies.commands``) hold docstrings only, so nothing timed is imported
before the clock starts.
"""

from __future__ import annotations

import json
import sys
import time


def main(argv: list[str]) -> int:
    method, weights, backend = argv
    t0 = time.perf_counter()
    from policies.evaluation.methods import make_policy
    t1 = time.perf_counter()
    policy = make_policy(method, None if weights == "-" else weights, backend)
    t2 = time.perf_counter()
    from simulator.world.env import UAVNavEnv
    env = UAVNavEnv(scenario="a", split="test", frame_stack=policy.frames == 2)
    env.reset(seed=0)
    t3 = time.perf_counter()
    from policies.commands.cli_guard import TRAINING_PACKAGES
    heavy = TRAINING_PACKAGES | {"ml_dtypes"}  # (ml_dtypes: what made importing onnx slow)
    print(json.dumps({"import_s": t1 - t0, "policy_s": t2 - t1, "env_s": t3 - t2, "total_s": t3 - t0,
                      "backend": getattr(policy, "backend", None),
                      "imported": sorted(m for m in heavy if m in sys.modules)}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
