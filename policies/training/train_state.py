"""A pickle-free resume point for ``uav-train``: plain tensors + JSON, fit to commit to git.

SB3 checkpoints are zips whose ``data`` member is cloudpickled; this module writes what
resuming needs as a directory instead::

    <dir>/policy.safetensors     model.policy.state_dict(): extractor, actor and critic
                                 LSTMs, heads, log_std (tensors shared under several
                                 names are stored once; the aliases are in the JSON)
    <dir>/optimizer.safetensors  Adam state as named tensors ``state/<param name>/<key>``
                                 (key: step, exp_avg, exp_avg_sq)
    <dir>/train_state.json       format, num_timesteps, TrainState (best score, evaluations),
                                 curriculum position, resolved TrainConfig, obs version,
                                 variant, git revision, optimizer param groups (hyper-
                                 parameters + parameter names in index order), the SHA-256
                                 of both tensor files

:func:`load_train_state` rebuilds the model with :func:`policies.net.model.build_model` from
the config, reads the tensors with ``safetensors.torch.load_file`` (nothing is unpickled)
and checks, in order: the JSON parses and names our format; ``obs_version`` equals
:data:`companion.core.spec.OBSERVATION.version`; the variant is the expected one; both
tensor files exist and their SHA-256 match; the tensors fit the rebuilt network and
optimizer. File problems raise :class:`companion.core.errors.PolicyLoadError`, config
mismatches :class:`companion.core.errors.ConfigError`; either says which check failed.

:func:`save_train_state` is atomic: it writes a sibling temporary directory, then swaps it
in by two renames (the previous copy lives as ``.<name>.old-<pid>`` between them), so a
killed process never leaves a half-written directory under the real name.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from companion.core.errors import ConfigError, PolicyLoadError
from companion.core.spec import OBSERVATION
from policies.net.model import algorithm_class, build_model
from policies.training.config import TrainConfig, load_config, ppo_kwargs
from policies.training.curriculum import stage_at
from policies.training.export import git_revision, sha256_file

logger = logging.getLogger(__name__)

FORMAT = "uav-train-state-v1"
POLICY_FILE = "policy.safetensors"
OPTIMIZER_FILE = "optimizer.safetensors"
META_FILE = "train_state.json"
FILES: frozenset[str] = frozenset({POLICY_FILE, OPTIMIZER_FILE, META_FILE})


@dataclass
class TrainState:
    """What a checkpoint carries besides model and optimizer (best score, evaluation history).

    Beside an SB3 zip it is ``<ckpt>.state.json``; in a resume directory it is the
    ``train_state`` entry of ``train_state.json``.
    """

    best_score: list[float] | None = None
    best_steps: int = 0
    evaluations: list[dict[str, Any]] = field(default_factory=list)

    def save(self, path: Path) -> None:
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.__dict__, indent=1))
        tmp.replace(path)

    @classmethod
    def load(cls, path: Path) -> TrainState:
        if not path.is_file():
            return cls()
        return cls.from_dict(json.loads(path.read_text()))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainState:
        return cls(**{k: data[k] for k in ("best_score", "best_steps", "evaluations") if k in data})


def state_path(checkpoint: Path) -> Path:
    """``ckpt_X.zip`` -> ``ckpt_X.state.json``."""
    return checkpoint.with_name(checkpoint.stem + ".state.json")


# --------------------------------------------------------------------------- policy tensors

def _storage_key(t: torch.Tensor) -> tuple[int, tuple[int, ...], tuple[int, ...], torch.dtype]:
    return (t.data_ptr(), tuple(t.shape), tuple(t.stride()), t.dtype)


def policy_tensors(policy: torch.nn.Module) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """``policy.state_dict()`` as (unique tensors, aliases): a tensor reachable under several
    names (the shared extractor is also ``pi_``/``vf_features_extractor``) is stored under
    its first name, and ``aliases[other name] = first name``."""
    tensors: dict[str, torch.Tensor] = {}
    aliases: dict[str, str] = {}
    first: dict[tuple[Any, ...], str] = {}
    for name, value in policy.state_dict().items():
        key = _storage_key(value)
        if key in first:
            aliases[name] = first[key]
            continue
        first[key] = name
        tensors[name] = value.detach().cpu().contiguous().clone()
    return tensors, aliases


# ------------------------------------------------------------------------ optimizer tensors

def _param_names(policy: torch.nn.Module) -> dict[int, str]:
    return {id(p): name for name, p in policy.named_parameters()}


def _jsonable(value: Any) -> Any:
    if isinstance(value, tuple):
        return list(value)
    if value is None or isinstance(value, (bool, int, float, str, list)):
        return value
    raise ConfigError(f"train_state: optimizer hyperparameter of type {type(value).__name__} "
                      "cannot be written as JSON")


def optimizer_tensors(policy: torch.nn.Module) -> tuple[dict[str, torch.Tensor], list[dict[str, Any]]]:
    """``policy.optimizer`` flattened: tensors ``state/<param name>/<key>`` and
    ``group/<g>/<key>`` (tensor-valued hyperparameters), plus the param groups as JSON
    whose ``params`` list the parameter names in the optimizer's index order."""
    optimizer: torch.optim.Optimizer = policy.optimizer
    names = _param_names(policy)
    tensors: dict[str, torch.Tensor] = {}
    groups: list[dict[str, Any]] = []
    for g, group in enumerate(optimizer.param_groups):
        record: dict[str, Any] = {}
        for key, value in group.items():
            if key == "params":
                record["params"] = [names[id(p)] for p in value]
            elif isinstance(value, torch.Tensor):
                tensors[f"group/{g}/{key}"] = value.detach().cpu().contiguous().clone()
            else:
                record[key] = _jsonable(value)
        groups.append(record)
        for p in group["params"]:
            for key, value in optimizer.state.get(p, {}).items():
                t = value if isinstance(value, torch.Tensor) else torch.tensor(value)
                tensors[f"state/{names[id(p)]}/{key}"] = t.detach().cpu().contiguous().clone()
    return tensors, groups


def _optimizer_state_dict(policy: torch.nn.Module, tensors: Mapping[str, torch.Tensor],
                          groups: list[dict[str, Any]]) -> dict[str, Any]:
    """Rebuild ``optimizer.state_dict()`` for ``policy`` from the flattened form."""
    optimizer: torch.optim.Optimizer = policy.optimizer
    names = _param_names(policy)
    current = [[names[id(p)] for p in g["params"]] for g in optimizer.param_groups]
    if [g.get("params") for g in groups] != current:
        raise PolicyLoadError("train state: optimizer parameters do not match the network "
                              "(different parameter names or order)")
    index = {name: i for i, name in enumerate(n for g in current for n in g)}
    state: dict[int, dict[str, torch.Tensor]] = {}
    param_groups: list[dict[str, Any]] = []
    for g, (saved, live) in enumerate(zip(groups, optimizer.param_groups, strict=True)):
        pg = {k: tuple(v) if isinstance(live.get(k), tuple) else v for k, v in saved.items()}
        pg["params"] = [index[n] for n in saved["params"]]
        param_groups.append(pg)
        for key, value in tensors.items():
            if key.startswith(f"group/{g}/"):
                pg[key.split("/", 2)[2]] = value
    for key, value in tensors.items():
        kind, _, rest = key.partition("/")
        if kind == "group":
            continue
        name, _, field = rest.rpartition("/")
        if kind != "state" or name not in index:
            raise PolicyLoadError(f"train state: unexpected optimizer tensor {key!r}")
        state.setdefault(index[name], {})[field] = value
    return {"state": state, "param_groups": param_groups}


# ------------------------------------------------------------------------------ save / load

def _write_tensors(tensors: dict[str, torch.Tensor], path: Path, kind: str) -> str:
    save_file(tensors, str(path), metadata={"format": FORMAT, "kind": kind})
    os.chmod(path, 0o644)  # safetensors creates 0600; committed files are world-readable
    return sha256_file(path)


def _versions() -> dict[str, str]:
    import sb3_contrib
    import stable_baselines3

    return {"torch": torch.__version__, "stable_baselines3": stable_baselines3.__version__,
            "sb3_contrib": sb3_contrib.__version__}


def _swap_in(tmp: Path, out_dir: Path) -> None:
    if not out_dir.exists():
        os.replace(tmp, out_dir)
        return
    old = out_dir.with_name(f".{out_dir.name}.old-{os.getpid()}")
    os.replace(out_dir, old)
    os.replace(tmp, out_dir)
    shutil.rmtree(old, ignore_errors=True)


def save_train_state(model: BaseAlgorithm, train_state: TrainState, cfg: TrainConfig,
                     out_dir: Path | str, *, source: str | None = None) -> Path:
    """Write the resume directory ``out_dir`` (see module doc) for ``model`` at its
    ``num_timesteps``. Refuses an existing ``out_dir`` that holds anything but our three
    files (it is replaced as a whole). ``source``: recorded as where the state came from."""
    out_dir = Path(out_dir)
    if out_dir.exists() and (not out_dir.is_dir() or set(os.listdir(out_dir)) - FILES):
        raise ConfigError(f"train_state: {out_dir} exists and is not a train-state directory "
                          f"(it may only hold {sorted(FILES)})")
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_dir.with_name(f".{out_dir.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        p_tensors, aliases = policy_tensors(model.policy)
        o_tensors, groups = optimizer_tensors(model.policy)
        steps = int(model.num_timesteps)
        meta: dict[str, Any] = {
            "format": FORMAT,
            "obs_version": OBSERVATION.version,
            "variant": cfg.variant,
            "num_timesteps": steps,
            "n_updates": int(getattr(model, "_n_updates", 0)),
            "episode_num": int(getattr(model, "_episode_num", 0)),
            "train_state": asdict(train_state),
            "curriculum": asdict(stage_at(cfg.curriculum, steps, cfg.total_timesteps)),
            "config": cfg.model_dump(mode="json"),
            "policy": {"file": POLICY_FILE, "sha256": _write_tensors(p_tensors, tmp / POLICY_FILE, "policy"),
                       "class": type(model.policy).__name__, "aliases": aliases,
                       "parameters": int(sum(t.numel() for t in p_tensors.values()))},
            "optimizer": {"file": OPTIMIZER_FILE,
                          "sha256": _write_tensors(o_tensors, tmp / OPTIMIZER_FILE, "optimizer"),
                          "class": type(model.policy.optimizer).__name__, "param_groups": groups},
            "git_revision": git_revision(),
            "versions": _versions(),
            "source": source,
            "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
        (tmp / META_FILE).write_text(json.dumps(meta, indent=1) + "\n")
        _swap_in(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    logger.info("train state saved dir=%s steps=%d", out_dir, steps)
    return out_dir


def read_train_state_meta(out_dir: Path | str) -> dict[str, Any]:
    """``train_state.json`` of ``out_dir``, checked for format and obs version."""
    path = Path(out_dir) / META_FILE
    if not path.is_file():
        raise PolicyLoadError(f"train state: {path} missing (not a train-state directory)")
    try:
        meta = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PolicyLoadError(f"train state: {path} unreadable: {exc}") from exc
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise PolicyLoadError(f"train state: {path} format is not {FORMAT!r}")
    if meta.get("obs_version") != OBSERVATION.version:
        raise PolicyLoadError(f"train state: {path} obs_version={meta.get('obs_version')!r} but this "
                              f"code builds observations {OBSERVATION.version!r}")
    if not isinstance(meta.get("num_timesteps"), int) or meta["num_timesteps"] < 0:
        raise PolicyLoadError(f"train state: {path} lacks a valid num_timesteps")
    return meta


def _read_tensors(out_dir: Path, entry: Any, name: str) -> dict[str, torch.Tensor]:
    if not isinstance(entry, dict) or not isinstance(entry.get("sha256"), str):
        raise PolicyLoadError(f"train state: {META_FILE} lacks the {name} entry")
    path = out_dir / str(entry.get("file", ""))
    if path.name not in FILES or not path.is_file():
        raise PolicyLoadError(f"train state: {name} tensors missing: {path}")
    digest = sha256_file(path)
    if digest != entry["sha256"]:
        raise PolicyLoadError(f"train state: {path} sha256 {digest[:12]}… does not match "
                              f"{META_FILE} ({entry['sha256'][:12]}…): corrupt or replaced file")
    try:
        return load_file(str(path), device="cpu")
    except (SafetensorError, OSError) as exc:
        raise PolicyLoadError(f"train state: {path} unreadable: {exc}") from exc


def _check_variant(meta: dict[str, Any], variant: str, out_dir: Path) -> None:
    if meta.get("variant") != variant:
        raise ConfigError(f"train.variant: {variant!r} requested but {out_dir} holds "
                          f"{meta.get('variant')!r}")


#: (saved, requested) explorations a resume converts between: the Gaussian's log-std (one per
#: action) is the held noise's on its constant feature, shape (1, action_dim), and both draw each
#: decision's action from N(mean, exp(log_std)^2), so the reshaped tensors are the same policy
CONVERTIBLE_EXPLORATIONS = {("gaussian", "held")}


def _check_exploration(meta: dict[str, Any], exploration: str, out_dir: Path) -> bool:
    """The exploration shapes the log-std (a vector or gSDE's matrix): a run keeps its own, except
    that a Gaussian one may continue with held noise of the same spread. True: convert."""
    saved = (meta.get("config") or {}).get("exploration", "gaussian")
    if (saved, exploration) in CONVERTIBLE_EXPLORATIONS:
        return True
    if saved != exploration:
        raise ConfigError(f"train.exploration: {exploration!r} requested but {out_dir} was trained with "
                          f"{saved!r} (a run keeps its exploration; only gaussian -> held converts)")
    return False


def _held_log_std(policy: dict[str, torch.Tensor], optimizer: dict[str, torch.Tensor]) -> None:
    """A Gaussian's log-std and its Adam moments, shape (action_dim,), as held noise's (1, action_dim)."""
    policy["log_std"] = policy["log_std"].reshape(1, -1)
    for key in [k for k in optimizer if k.startswith("state/log_std/") and optimizer[k].dim() == 1]:
        optimizer[key] = optimizer[key].reshape(1, -1)


def _policy_state_dict(out_dir: Path, meta: dict[str, Any]) -> dict[str, torch.Tensor]:
    """The saved policy tensors with every alias filled in (the full SB3 state dict)."""
    tensors = _read_tensors(out_dir, meta.get("policy"), "policy")
    full = dict(tensors)
    for alias, canonical in meta["policy"].get("aliases", {}).items():
        if canonical not in tensors:
            raise PolicyLoadError(f"train state: alias {alias!r} -> missing tensor {canonical!r}")
        full[alias] = tensors[canonical]
    return full


def load_policy_weights(policy: torch.nn.Module, out_dir: Path | str, variant: str) -> int:
    """Load only the policy tensors of a train-state directory into ``policy`` (no optimizer,
    no step count); returns the directory's ``num_timesteps``."""
    out_dir = Path(out_dir)
    meta = read_train_state_meta(out_dir)
    _check_variant(meta, variant, out_dir)
    full = _policy_state_dict(out_dir, meta)
    try:
        policy.load_state_dict(full, strict=True)
    except (RuntimeError, ValueError, KeyError) as exc:
        raise PolicyLoadError(f"train state: {out_dir} does not fit the {variant!r} network: {exc}") from exc
    return int(meta["num_timesteps"])


def load_train_state(out_dir: Path | str, venv: VecEnv, *, cfg: TrainConfig | None = None
                     ) -> tuple[BaseAlgorithm, TrainState, TrainConfig]:
    """Rebuild model, TrainState and config from ``out_dir`` on ``venv``.

    ``cfg``: the config to continue under (default: the saved one), e.g. the saved one with
    ``total_timesteps`` raised; PPO hyperparameters come from it, so they take effect. Its
    variant must equal the saved one and ``venv`` must have ``cfg.n_envs`` envs.
    """
    out_dir = Path(out_dir)
    meta = read_train_state_meta(out_dir)
    if cfg is None:
        cfg = load_config(None, [], base=meta.get("config") or {})
    _check_variant(meta, cfg.variant, out_dir)
    convert = _check_exploration(meta, cfg.exploration, out_dir)
    if venv.num_envs != cfg.n_envs:
        raise ConfigError(f"train.n_envs: the env has {venv.num_envs} envs but the config "
                          f"says {cfg.n_envs}")
    full = _policy_state_dict(out_dir, meta)
    o_tensors = _read_tensors(out_dir, meta.get("optimizer"), "optimizer")
    if convert:
        _held_log_std(full, o_tensors)
        logger.info("exploration gaussian -> held: log_std %s kept as held noise's spread",
                    full["log_std"].flatten().tolist())
    model = build_model(cfg.network_spec(), venv, seed=cfg.seed, **ppo_kwargs(cfg))
    try:
        model.policy.load_state_dict(full, strict=True)
        model.policy.optimizer.load_state_dict(
            _optimizer_state_dict(model.policy, o_tensors, meta["optimizer"].get("param_groups", [])))
    except (RuntimeError, ValueError, KeyError) as exc:
        raise PolicyLoadError(f"train state: {out_dir} does not fit the {cfg.variant!r} "
                              f"network: {exc}") from exc
    model.num_timesteps = int(meta["num_timesteps"])
    model._n_updates = int(meta.get("n_updates", 0))
    model._episode_num = int(meta.get("episode_num", 0))
    state = TrainState.from_dict(meta.get("train_state") or {})
    logger.info("train state loaded dir=%s steps=%d curriculum=%s", out_dir, model.num_timesteps,
                meta.get("curriculum", {}).get("label"))
    return model, state, cfg


# ------------------------------------------------------------------------------- conversion

_CHECKED = ("n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "ent_coef", "vf_coef",
            "max_grad_norm", "learning_rate")


def convert_checkpoint(zip_path: Path | str, out_dir: Path | str, cfg: TrainConfig) -> Path:
    """SB3 checkpoint zip (+ its ``.state.json``) -> resume directory ``out_dir``.

    The zip is unpickled here (SB3's own loader), once, on a file this project wrote; what
    comes out is pickle-free. ``cfg`` is the run's config; PPO hyperparameters the zip
    holds must agree with it (ConfigError naming the field otherwise), because a zip
    resume uses the zip's values and the directory will use the config's.
    """
    zip_path = Path(zip_path)
    if not zip_path.is_file():
        raise ConfigError(f"--convert-checkpoint: checkpoint not found: {zip_path}")
    model = algorithm_class(cfg.network_spec()).load(zip_path, env=None, device="cpu")
    expected = ppo_kwargs(cfg)
    for key in _CHECKED:
        have = getattr(model, key)
        if have != expected[key]:
            raise ConfigError(f"train.{key}: the checkpoint has {have!r}, the config {expected[key]!r}")
    if model.n_envs != cfg.n_envs:
        raise ConfigError(f"train.n_envs: the checkpoint has {model.n_envs}, the config {cfg.n_envs}")
    state = TrainState.load(state_path(zip_path))
    return save_train_state(model, state, cfg, out_dir, source=str(zip_path))
