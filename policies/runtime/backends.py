"""The policy inference backends' names, importable without torch (the CLIs' choices and the
companion's config validate against them; :mod:`policies.runtime.runner` builds them)."""

from __future__ import annotations

#: Every backend ``PolicyRunner`` accepts (see :mod:`policies.runtime.runner` for what each is).
BACKENDS: tuple[str, ...] = ("torch", "onnx", "onnx-int8", "sparse", "sparse-int16", "sparse-int8", "auto")
#: What ``auto`` tries, first that builds and agrees with torch wins; torch is the fallback.
AUTO_ORDER: tuple[str, ...] = ("sparse-int16", "sparse", "onnx-int8", "onnx")
#: The companion's, ``uav-bench``'s and ``uav-eval``'s engine: fastest measured here, 1e-5 from
#: torch (the numbers are in policies.runtime.runner's module doc and docs/benchmarks.md)
DEFAULT_BACKEND = "sparse-int16"
