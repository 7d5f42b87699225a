"""``uav-ship``: make a fine-tuning run's best actor the shipped ``policies/weights/<variant>.*``.

A ``uav-train`` run never writes the shipped weights (its best actor goes to
``<run>/best.safetensors``). Shipping is a deliberate step, after the run's best has been
evaluated on the test split: this command copies the actor and writes its JSON metadata with
the provenance a reader of the weights needs — the warm start's record (kept from the file
being replaced, or from the ``uav-pretrain`` directory that made the warm start), the PPO
steps, config and every validation of the run, and the commands that reproduce it.

    uav-ship --run runs/ft-ppo --warm-start runs/cf-ppo \\
        --command "uav-pretrain --config policies/configs/critic-fit.toml ..." \\
        --command "uav-train --config policies/configs/finetune.toml ..."
    uav-ship --run runs/scratch-held --to policies/weights/proposed-scratch.safetensors --from-scratch \\
        --command "uav-train --config policies/configs/scratch-held.toml --out runs/scratch-held"
    uav-ship --run runs/scratch-held --actor runs/scratch-held/actors/actor_001459200.safetensors ...
        (an actor the run kept, picked on a larger validation set: tools/revalidate.py)

The run's actor is loaded through :class:`~policies.runtime.runner.PolicyRunner` (its SHA-256, network
and observation version checked) before anything is written, and the shipped file after.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Any

from companion.core.errors import PolicyLoadError
from policies.net.netspec import metadata_path
from policies.runtime.runner import WEIGHTS_DIR, PolicyRunner, read_metadata


def _read_json(path: Path, what: str) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise PolicyLoadError(f"cannot read {what} {path}: {exc}") from exc


def shipped_metadata(best: dict[str, Any], run: Path, replaced: dict[str, Any] | None,
                     warm_start: Path | None, commands: list[str], method: str,
                     from_scratch: bool = False) -> dict[str, Any]:
    """``best`` (the metadata of ``run``'s best actor) as a shipped file's (see module doc);
    ``from_scratch``: the run started from random initialisation, recorded as
    ``training.warm_start: null`` (a file it replaces is recorded as replaced, not as its start)."""
    if from_scratch and warm_start is not None:
        raise PolicyLoadError("--from-scratch: a run from random initialisation has no --warm-start")
    evaluations = _read_json(run / "evaluations.json", "the run's validations")
    meta = {k: v for k, v in best.items() if k not in ("config", "run_dir")}
    training: dict[str, Any] = {"method": method, "commands": commands}
    if from_scratch:
        training["warm_start"] = None
        if replaced is not None:
            training["replaces"] = {"sha256": replaced.get("sha256"), "created_utc": replaced.get("created_utc")}
    elif replaced is not None:
        if replaced.get("variant") != best.get("variant"):
            raise PolicyLoadError(f"the run is {best.get('variant')!r}, the file it replaces "
                                  f"{replaced.get('variant')!r}")
        training["warm_start"] = replaced.get("training")
        if "pretrain" in replaced:
            meta["pretrain"] = replaced["pretrain"]
        training["replaces"] = {"sha256": replaced.get("sha256"), "created_utc": replaced.get("created_utc")}
    if warm_start is not None:
        rounds = _read_json(warm_start / "rounds.json", "the warm start's rounds")
        training["critic_fit"] = {"config": _read_json(warm_start / "config.json", "the warm start's config"),
                                  "rounds": rounds}
        val = rounds[-1].get("validation") if rounds else None
        if val:
            training["warm_start_validation"] = val.get("success_rate")
    training.update({
        "ppo_steps": best.get("training_steps"),
        "ppo_run": str(run),
        "ppo_config": best.get("config"),
        "ppo_validation": [{"steps": e["steps"], "success_rate": e["success_rate"]} for e in evaluations],
        "ppo_stopped_at_steps": max((e["steps"] for e in evaluations), default=None),
    })
    meta["training"] = training
    meta["shipped_utc"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    return meta


def run_actor(run: Path, actor: Path | None) -> Path:
    """The file to ship: ``run``'s best.safetensors, or ``actor``, which must be one the run kept
    (``<run>/actors/``, ``evaluation.keep_actors``): an actor picked on more validation episodes
    than the run's own (``tools/revalidate.py``) is still the run's."""
    if actor is None:
        return run / "best.safetensors"
    kept = run / "actors"
    if not actor.is_file():
        raise PolicyLoadError(f"--actor: {actor} is not a file")
    if actor.resolve().parent != kept.resolve():
        raise PolicyLoadError(f"--actor: {actor} is not one of the run's kept actors ({kept}/)")
    return actor


def ship(run: Path, to: Path | None, warm_start: Path | None, commands: list[str],
         method: str, from_scratch: bool = False, actor: Path | None = None) -> tuple[Path, dict[str, Any]]:
    """Ship ``run``'s best actor (or the kept ``actor`` named: :func:`run_actor`) to ``to``
    (default: the shipped file of its variant); returns the path and the metadata written."""
    source = run_actor(run, actor)
    try:
        best = PolicyRunner.load(source).metadata  # SHA-256, network and observation version checked
    except PolicyLoadError as exc:
        raise PolicyLoadError(f"{'--actor' if actor is not None else '--run'}: {exc}") from exc
    if best.get("sha256") is None:
        raise PolicyLoadError(f"{source} has no SHA-256 in its metadata")
    to = to or WEIGHTS_DIR / f"{best['variant']}.safetensors"
    replaced = read_metadata(to) if to.exists() else None
    meta = shipped_metadata(best, run, replaced, warm_start, commands, method, from_scratch)
    meta["training"]["ppo_actor"] = str(source)  # the run's best, or the kept actor picked
    to.parent.mkdir(parents=True, exist_ok=True)
    tmp, meta_tmp = to.with_name(to.name + ".tmp"), metadata_path(to).with_name(metadata_path(to).name + ".tmp")
    shutil.copyfile(source, tmp)
    meta_tmp.write_text(json.dumps(meta, indent=2) + "\n")
    tmp.replace(to)
    meta_tmp.replace(metadata_path(to))
    PolicyRunner.load(to, expected_variant=meta["variant"])  # what every consumer will do
    return to, meta
