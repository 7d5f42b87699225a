"""The rollout's envs stepped in a few worker processes, several envs in each.

SB3's ``SubprocVecEnv`` gives every env its own process: 16 processes on 2 cores, each step
a round of 16 pipe messages, measured slower than stepping all 16 in the training process
(``DummyVecEnv``, the default). :class:`GroupedVecEnv` splits the envs into ``groups``
consecutive blocks; each block is a ``DummyVecEnv`` in one worker process, so one step is one
message per block and the blocks step side by side while the training process waits.

The envs, their order, their seeds and every step's outcome are those of a ``DummyVecEnv`` over
the same constructors (tested): only where they run changes. A worker that raises sends the
traceback back and the training process raises it as :class:`EnvWorkerError`; workers ignore
SIGINT (the training process decides what a Ctrl-C saves, then closes them) and leave when the
pipe to the training process closes.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import traceback
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from stable_baselines3.common.vec_env.base_vec_env import (
    CloudpickleWrapper,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

__all__ = ["EnvWorkerError", "GroupedVecEnv", "split_groups"]


class EnvWorkerError(RuntimeError):
    """An env in a worker process raised; the message carries the worker's traceback."""


def split_groups(n_envs: int, groups: int) -> list[range]:
    """``n_envs`` env indices in ``min(groups, n_envs)`` consecutive blocks whose sizes differ by
    at most one (16 in 2: 0-7, 8-15)."""
    if n_envs < 1 or groups < 1:
        raise ValueError(f"need at least one env and one group (n_envs={n_envs}, groups={groups})")
    groups = min(groups, n_envs)
    base, extra = divmod(n_envs, groups)
    out, start = [], 0
    for g in range(groups):
        size = base + (g < extra)
        out.append(range(start, start + size))
        start += size
    return out


def _worker(remote: Any, parent: Any, fns: CloudpickleWrapper) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent.close()
    venv: DummyVecEnv | None = None
    try:
        venv = DummyVecEnv(fns.var)
        remote.send(("ok", (venv.observation_space, venv.action_space)))
    except Exception:
        remote.send(("error", traceback.format_exc()))
        return
    while True:
        try:
            cmd, data = remote.recv()
        except (EOFError, OSError):
            break
        try:
            if cmd == "step":
                venv.step_async(data)
                result: Any = (*venv.step_wait(), list(venv.reset_infos))
            elif cmd == "reset":
                venv._seeds, venv._options = list(data[0]), list(data[1])
                result = (venv.reset(), list(venv.reset_infos))
            elif cmd == "get_attr":
                result = venv.get_attr(data[0], data[1])
            elif cmd == "set_attr":
                venv.set_attr(data[0], data[1], data[2])
                result = []
            elif cmd == "env_method":
                result = venv.env_method(data[0], *data[1], indices=data[3], **data[2])
            elif cmd == "is_wrapped":
                result = venv.env_is_wrapped(data[0], data[1])
            elif cmd == "close":
                venv.close()
                remote.send(("ok", None))
                break
            else:
                raise ValueError(f"unknown command {cmd!r}")
            remote.send(("ok", result))
        except Exception:
            remote.send(("error", traceback.format_exc()))
    remote.close()


class GroupedVecEnv(VecEnv):
    """The envs of ``env_fns`` in ``groups`` worker processes (see the module doc)."""

    def __init__(self, env_fns: list[Callable[[], gym.Env]], groups: int = 2,
                 start_method: str = "forkserver") -> None:
        self.blocks = split_groups(len(env_fns), groups)
        ctx = mp.get_context(start_method)
        self.remotes, self.processes = [], []
        self.closed = False
        self.waiting = False
        for block in self.blocks:
            remote, work = ctx.Pipe()
            p = ctx.Process(target=_worker, args=(work, remote, CloudpickleWrapper([env_fns[i] for i in block])),
                            daemon=True)
            p.start()
            work.close()
            self.remotes.append(remote)
            self.processes.append(p)
        try:
            spaces = self._gather(self.remotes)
        except BaseException:
            self._terminate()
            raise
        super().__init__(len(env_fns), *spaces[0])

    # -------------------------------------------------------------- messaging

    def _gather(self, remotes: Sequence[Any]) -> list[Any]:
        """Every worker's reply, in order; read them all before raising a worker's error, so no
        reply is left in a pipe to be taken for the next command's."""
        replies: list[tuple[str, Any]] = []
        for remote in remotes:
            try:
                replies.append(remote.recv())
            except (EOFError, OSError):
                replies.append(("lost", None))
        for status, payload in replies:
            if status == "lost":
                raise EnvWorkerError("an env worker process ended unexpectedly")
            if status == "error":
                raise EnvWorkerError(f"an env worker raised:\n{payload}")
        return [payload for _, payload in replies]

    def _targets(self, indices: VecEnvIndices) -> list[tuple[int, list[int]]]:
        """(block, local indices) for each block that holds one of ``indices``, in block order."""
        wanted = set(self._get_indices(indices))
        return [(b, [i - block.start for i in block if i in wanted])
                for b, block in enumerate(self.blocks) if any(i in wanted for i in block)]

    def _call(self, cmd: str, make: Callable[[list[int]], Any], indices: VecEnvIndices) -> list[Any]:
        targets = self._targets(indices)
        for b, local in targets:
            self.remotes[b].send((cmd, make(local)))
        return [x for part in self._gather([self.remotes[b] for b, _ in targets]) for x in part]

    def _stack(self, parts: Sequence[VecEnvObs]) -> VecEnvObs:
        if isinstance(parts[0], dict):
            return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        return np.concatenate(parts)

    # -------------------------------------------------------------- VecEnv

    def reset(self) -> VecEnvObs:
        for remote, block in zip(self.remotes, self.blocks, strict=True):
            remote.send(("reset", ([self._seeds[i] for i in block], [self._options[i] for i in block])))
        results = self._gather(self.remotes)
        self.reset_infos = [info for _, infos in results for info in infos]
        self._reset_seeds()
        self._reset_options()
        return self._stack([obs for obs, _ in results])

    def step_async(self, actions: np.ndarray) -> None:
        for remote, block in zip(self.remotes, self.blocks, strict=True):
            remote.send(("step", actions[block.start:block.stop]))
        self.waiting = True

    def step_wait(self) -> VecEnvStepReturn:
        self.waiting = False
        results = self._gather(self.remotes)
        self.reset_infos = [info for r in results for info in r[4]]
        infos = [info for r in results for info in r[3]]
        return (self._stack([r[0] for r in results]), np.concatenate([r[1] for r in results]),
                np.concatenate([r[2] for r in results]), infos)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._call("get_attr", lambda local: (attr_name, local), indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._call("set_attr", lambda local: (attr_name, value, local), indices)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        return self._call("env_method", lambda local: (method_name, method_args, method_kwargs, local), indices)

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return self._call("is_wrapped", lambda local: (wrapper_class, local), indices)

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None] * self.num_envs

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        for remote in self.remotes:
            try:
                if self.waiting:
                    remote.recv()
                remote.send(("close", None))
                remote.recv()
            except (EOFError, OSError, BrokenPipeError):
                pass
        self._terminate()

    def _terminate(self) -> None:
        for p in self.processes:
            p.join(timeout=5)
            if p.is_alive():
                p.terminate()
                p.join()
        for remote in self.remotes:
            remote.close()
