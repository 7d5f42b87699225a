"""tools/average_actors.py: the element-wise mean of actors of one network, its provenance,
and clear errors for what cannot be averaged."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from policies.net.model import actor_from_policy, build_policy, variant_spec
from policies.runtime.runner import PolicyRunner
from policies.training.export import export_actor

from .tool_module import load_tool


def _actor(path: Path, seed: int, variant: str = "proposed", steps: int = 100) -> Path:
    torch.manual_seed(seed)
    spec = variant_spec(variant)
    return export_actor(actor_from_policy(build_policy(spec), spec), path, training_steps=steps)


def test_the_mean_of_two_actors_is_written_with_its_sources(tmp_path: Path) -> None:
    a, b = _actor(tmp_path / "a.safetensors", 0, steps=100), _actor(tmp_path / "b.safetensors", 1, steps=300)
    out = tmp_path / "soup.safetensors"
    assert load_tool("average_actors").main([str(a), str(b), "--out", str(out)]) == 0
    ra, rb, ro = (PolicyRunner.load(p) for p in (a, b, out))
    for k, v in ro.weights.tensors.items():
        np.testing.assert_allclose(v, (ra.weights.tensors[k] + rb.weights.tensors[k]) / 2, rtol=0, atol=1e-6)
    meta = json.loads(out.with_suffix(".json").read_text())
    assert [s["path"] for s in meta["averaged_from"]] == [str(a), str(b)]
    assert [s["sha256"] for s in meta["averaged_from"]] == [ra.metadata["sha256"], rb.metadata["sha256"]]
    assert meta["training_steps"] == 300


def test_what_cannot_be_averaged_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    tool = load_tool("average_actors")
    a = _actor(tmp_path / "a.safetensors", 0)
    other = _actor(tmp_path / "ff.safetensors", 1, variant="no-lstm")
    out = str(tmp_path / "soup.safetensors")
    assert tool.main([str(a), "--out", out]) == 2
    assert "at least two" in capsys.readouterr().err
    assert tool.main([str(a), str(a), "--out", str(tmp_path / "soup.bin")]) == 2
    assert "--out" in capsys.readouterr().err
    assert tool.main([str(a), str(tmp_path / "missing.safetensors"), "--out", out]) == 2
    assert "missing.safetensors" in capsys.readouterr().err
    assert tool.main([str(a), str(other), "--out", out]) == 2
    assert "differs" in capsys.readouterr().err
    assert not Path(out).exists()
