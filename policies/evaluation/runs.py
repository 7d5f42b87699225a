"""``uav-eval``'s episodes: every method on the same fixed test episodes, in-process or over
MAVLink, in chunks on a process pool or Ray (the command: :mod:`policies.commands.uav_eval`).

Each episode is fixed by (scenario, instance, episode seed) on the ``test`` split, so every
method and transport sees the same starts, goals and obstacle motion. ``mavlink`` runs each
episode as two processes (``uav-sim --lockstep`` + ``companion``), as a HIL rig would.
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import os
import signal
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from policies.runtime.backends import DEFAULT_BACKEND

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Row:
    method: str
    transport: str
    scenario: str
    instance: int
    seed: int
    outcome: str
    path_length_m: float
    steps: int
    shield_activations: int
    decision_ms: float
    #: the episode's summed shield correction M_sh (m/s); NaN over MAVLink and in older CSVs
    shield_correction_m_s: float = float("nan")
    #: a collision's kind: "obstacle", "fence" or "altitude" (left the altitude band); "" for
    #: other outcomes and in older CSVs
    collision_kind: str = ""


#: guided self-scheduling: each chunk takes 1/(CHUNK_SHARE × workers) of the episodes still
#: unplanned, so chunks start large and shrink to single episodes at the end, where a long last
#: chunk would leave the other worker idle (episodes differ in length); with the cache below a
#: chunk costs no set-up
CHUNK_SHARE = 4
#: and at most this many episodes, so the progress bar and its ETA move every few seconds
MAX_CHUNK = 50

#: per worker process: policies by (method, weights) and envs by their arguments, built once
#: and reused by every chunk the worker runs (each episode resets both from its seeds, so a
#: reused one gives the same rows as a fresh one; building them is what made 2 workers
#: scale worse than 2x)
_WORKER_CACHE: dict[tuple, Any] = {}


def _cached(key: tuple, build):
    if key not in _WORKER_CACHE:
        _WORKER_CACHE[key] = build()
    return _WORKER_CACHE[key]


def _inprocess_chunk(method: str, scenario: str, instance: int, seeds: list[int],
                     weights: str | None, perturb: dict | None = None,
                     backend: str = DEFAULT_BACKEND) -> list[Row]:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from policies.evaluation.methods import SAMPLED_SUFFIX, SampledPolicy, make_policy
    from policies.evaluation.rollout import run_episode
    from policies.runtime.runner import limit_torch_threads
    from simulator.world.env import UAVNavEnv

    extra = dict(perturb or {})
    sampled = bool(extra.pop("sampled", False))  # uav-eval --sampled: the policy's, not the env's
    policy = _cached(("policy", method, weights, backend), lambda: make_policy(method, weights, backend))
    if sampled:
        policy = _cached(("sampled", method, weights, backend), lambda: SampledPolicy(policy))
    limit_torch_threads(1)  # only the torch backend imports torch
    frame_stack = policy.frames == 2
    spec = getattr(policy, "spec", None)
    shield = spec is None or spec.variant != "no-shield"  # the ablation flies (and trained) without it
    env = _cached(("env", scenario, frame_stack, shield, tuple(sorted(extra.items()))),
                  lambda: UAVNavEnv(scenario=scenario, split="test", frame_stack=frame_stack, shield=shield,
                                    **extra))
    label = row_label(f"{method}{SAMPLED_SUFFIX}" if sampled else method, extra)
    rows = []
    for seed in seeds:
        r = run_episode(env, policy, instance, seed)
        rows.append(Row(label, "inprocess", scenario, instance, seed, r.outcome, r.path_length_m, r.steps,
                        r.shield_activations, r.decision_ms_mean, r.shield_correction_total, r.collision_kind))
    return rows


def row_label(method: str, perturb: dict | None) -> str:
    """The method's name in the rows: ``method@controller`` when the vehicle's controller is not
    the default one, so runs under two controllers merge (``--from-csv``) as two methods and
    McNemar compares them episode by episode."""
    ctrl = (perturb or {}).get("controller")
    return f"{method}@{ctrl}" if ctrl else method


def _companion_args(method: str, weights: str | None) -> tuple[str, str | None, list[str]]:
    """``companion`` options for ``method``: a learned variant flies as ``--policy proposed``
    with its own weights file (the runner builds whatever network the file describes), and
    ``no-shield`` with ``--no-shield``, as in-process."""
    if method in ("goal-shield", "proposed"):
        return method, weights, []
    from policies.runtime.runner import WEIGHTS_DIR

    path = weights or str(WEIGHTS_DIR / f"{method}.safetensors")
    return "proposed", path, ["--no-shield"] if method == "no-shield" else []


def companion_flags(method: str, weights: str | None, backend: str = DEFAULT_BACKEND) -> tuple[str, str | None,
                                                                                            list[str]]:
    """``companion``'s policy, weights and further options for ``method`` over MAVLink (uav-eval's and
    uav-missions' flights): :func:`_companion_args`, and a network's inference backend."""
    policy, weights, extra = _companion_args(method, weights)
    if policy == "proposed":
        extra = [*extra, "--backend", backend]
    return policy, weights, extra


def decision_latency_ms(log_dir: Path) -> float:
    """The median latency of a flight's policy decisions (``decisions.jsonl`` rows the watchdog
    passed, ``ok``), ms; NaN without any."""
    dec = Path(log_dir) / "decisions.jsonl"
    if not dec.exists():
        return float("nan")
    lat = [r["latency_ms"] for r in map(json.loads, dec.read_text().splitlines()) if r["watchdog"] == "ok"]
    return float(np.median(lat)) if lat else float("nan")


#: uav-eval's LiDAR perturbations as uav-sim flags (the same faults, simulator.world.perturb)
_SIM_FAULT_FLAGS = {"lidar_noise_m": "--lidar-noise", "lidar_dropout": "--lidar-dropout",
                    "lidar_invalid": "--lidar-invalid"}
#: the shield's extensions as companion flags (over MAVLink the companion's shield flies)
_SHIELD_FLAGS = {"shield_closing_horizon_s": "--shield-closing-horizon", "shield_repulsion": "--shield-repulsion"}


def _mavlink_chunk(method: str, scenario: str, instance: int, seeds: list[int], weights: str | None,
                   perturb: dict | None = None, backend: str = DEFAULT_BACKEND) -> list[Row]:
    from simulator.flight import fly

    rows = []
    policy, weights, extra = companion_flags(method, weights, backend)
    # both always, 0 included: the companion then flies the shield the in-process env would, not the one
    # the weights were trained with
    extra = [*extra, *(a for key, flag in _SHIELD_FLAGS.items()
                       for a in (flag, repr(float((perturb or {}).get(key, 0.0)))))]
    sim_flags = [a for key, flag in _SIM_FAULT_FLAGS.items() if (perturb or {}).get(key)
                 for a in (flag, repr(float(perturb[key])))]
    if (perturb or {}).get("controller"):
        sim_flags += ["--controller", str(perturb["controller"])]
    label = row_label(method, perturb)
    for seed in seeds:
        with tempfile.TemporaryDirectory(prefix="uav-eval-") as tmp:
            out = fly(scenario, instance, seed, policy=policy, weights=weights, log_dir=Path(tmp),
                      extra_sim=sim_flags, extra_companion=extra)
            ms = decision_latency_ms(Path(tmp))
        sim = out.sim
        rows.append(Row(label, "mavlink", scenario, instance, seed, str(sim.get("outcome")),
                        float(sim.get("path_length_m", float("nan"))), int(sim.get("decisions", 0)), -1, ms,
                        collision_kind=str(sim.get("collision_kind") or "")
                        if sim.get("outcome") == "collision" else ""))
    return rows


def load_methods(methods: list[str], weights: str | None, backend: str = DEFAULT_BACKEND) -> dict[str, Any]:
    """Build every method's policy once, before any worker starts: a bad name or weights file
    fails here as a CompanionError naming the method (``--methods NAME: ...``), and workers
    forked afterwards inherit the imports. Returns the policies by method."""
    from companion.core.errors import CompanionError, PolicyLoadError
    from policies.evaluation.methods import make_policy

    built: dict[str, Any] = {}
    for m in methods:
        try:
            built[m] = make_policy(m, weights, backend)
        except PolicyLoadError as exc:  # the file given by --weights, when there is one
            raise CompanionError(f"--methods {m}{'' if weights is None else ' --weights'}: {exc}") from exc
        except CompanionError as exc:
            raise CompanionError(f"--methods {m}: {exc}") from exc
    return built


def plan_calls(transports: list[str], methods: list[str], scenarios: list[str], instances: int, episodes: int,
               workers: int, weights: str | None = None, perturb: dict | None = None,
               backend: str = DEFAULT_BACKEND, method_perturb: dict[str, dict] | None = None) -> list[tuple]:
    """The chunk calls of one evaluation, in order: ``(fn, method, scenario, instance, seeds,
    weights, perturb, backend)`` covering seeds 0..episodes-1 of every transport × method ×
    scenario × instance, sized by guided self-scheduling (``CHUNK_SHARE``, ``MAX_CHUNK``); a chunk never spans
    two of those groups. Which worker runs a chunk does not change its rows. ``method_perturb``:
    per method, keys laid over ``perturb`` (the shield each method flies)."""
    groups = [(t, m, sc, i) for t in transports for m in methods for sc in scenarios for i in range(instances)]
    remaining = len(groups) * episodes
    calls = []
    for t, m, sc, i in groups:
        seed = 0
        while seed < episodes:
            size = min(episodes - seed, MAX_CHUNK, max(1, -(-remaining // (CHUNK_SHARE * max(1, workers)))))
            calls.append((_inprocess_chunk if t == "inprocess" else _mavlink_chunk, m, sc, i,
                          list(range(seed, seed + size)), weights,
                          {**(perturb or {}), **(method_perturb or {}).get(m, {})}, backend))
            seed += size
            remaining -= size
    return calls


def fly_episodes(method: str, scenarios: list[str], instances: int, episodes: int, workers: int,
                 weights: str | None = None, backend: str = DEFAULT_BACKEND) -> list[Row]:
    """In-process episodes of one method (``uav-eval``'s test episodes), sorted as uav-eval writes them."""
    calls = plan_calls(["inprocess"], [method], scenarios, instances, episodes, workers, weights, None, backend)
    rows = [r for part in pool_map(calls, workers) for r in part]
    return sorted(rows, key=lambda r: (r.scenario, r.instance, r.seed))


#: seconds a pool worker has, after SIGTERM, to unwind its chunk before the kernel ends it
TERM_GRACE_S = 5


def _worker_signals() -> None:
    """In a pool worker: Ctrl-C is the parent's to handle (the terminal sends SIGINT to the whole
    process group), and SIGTERM unwinds the chunk, so a flight's ``finally`` stops its uav-sim and
    companion processes before the worker exits.

    The unwinding is an exception raised wherever the worker happens to be, and code that turns
    it into something else (a C extension's callback reports it as SystemError, which the pool
    hands back as the chunk's failure) leaves the worker alive and waiting for its next chunk
    while the parent waits for it to exit. So the handler also arms an alarm whose default
    action ends the process: a worker that has not exited ``TERM_GRACE_S`` after SIGTERM is
    ended by the kernel. Where such a callback swallows the unwinding outright (llvmlite's, while
    numba compiles a kernel), Python prints it as an ignored exception with its traceback; that
    one is the expected end of a stopped worker, so the worker's unraisable hook keeps it quiet
    and passes every other one on."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    default_hook = sys.unraisablehook

    def _quiet_unwind(unraisable: Any) -> None:
        exc = unraisable.exc_value
        if isinstance(exc, SystemExit) and exc.code == 128 + signal.SIGTERM:
            return
        default_hook(unraisable)

    sys.unraisablehook = _quiet_unwind

    def _exit(signum: int, frame: Any) -> None:
        signal.signal(signal.SIGALRM, signal.SIG_DFL)
        signal.alarm(TERM_GRACE_S)
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, _exit)


def _star(call: tuple) -> Any:
    fn, *args = call
    return fn(*args)


def pool_map(calls: list[tuple], workers: int):
    """Run chunk calls on a local process pool; yields each chunk's rows as it finishes.

    When the caller stops early (Ctrl-C, an error, or leaving the loop) the chunks not started are
    dropped and the running ones stopped: the workers are terminated, not waited for."""
    ctx = multiprocessing.get_context("fork")
    pool = ctx.Pool(processes=max(1, workers), initializer=_worker_signals)
    try:
        yield from pool.imap_unordered(_star, calls)
        pool.close()
    except BaseException:
        pool.terminate()
        raise
    finally:
        pool.join()


def ray_map(calls: list[tuple], address: str, workers: int):
    """Run chunk calls as Ray tasks (one CPU each); the iterator it returns yields each chunk's
    rows as it finishes. The cluster is joined here, before anything runs: a missing Ray or an
    unreachable cluster raises RuntimeError from this call, not from the first iteration.

    Every chunk is fixed by its seeds, so the rows are the same as from the process pool."""
    return _ray_rows(_ray_join(address, workers), calls)


def _ray_join(address: str, workers: int):
    try:
        import ray
    except ImportError as exc:
        raise RuntimeError('--ray needs Ray: run tools/install.sh ray (or tools/install.sh test)') from exc
    kw = {"num_cpus": max(1, workers)} if address == "local" else {"address": address}
    host, sep, port = address.rpartition(":")
    if sep and port.isdigit() and address not in ("local", "auto"):
        # ray.init keeps retrying an unreachable GCS for minutes; fail fast with a clear error
        import socket

        try:
            with socket.create_connection((host.removeprefix("ray://") or "127.0.0.1", int(port)), timeout=3.0):
                pass
        except OSError as exc:
            raise RuntimeError(f"--ray {address}: cannot reach the cluster: {exc}") from exc
    try:
        ray.init(ignore_reinit_error=True, include_dashboard=False, log_to_driver=False, **kw)
    except (ConnectionError, ValueError, RuntimeError) as exc:
        if address == "auto" and "Could not find any running Ray instance" in str(exc):
            # Ray's own advice names its --address flag and RAY_ADDRESS, not uav-eval's
            raise RuntimeError("--ray auto: no Ray cluster runs on this machine (start one with ray start "
                               "--head, or use --ray local or --ray HOST:PORT)") from exc
        raise RuntimeError(f"--ray {address}: cannot reach the cluster: {exc}") from exc
    return ray


def _ray_rows(ray, calls: list[tuple]):
    try:
        task = ray.remote(num_cpus=1)(_call)
        pending = [task.remote(fn, *a) for fn, *a in calls]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        ray.shutdown()


def _call(fn, *args):
    return fn(*args)
