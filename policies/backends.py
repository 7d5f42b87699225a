"""The policy inference backends' names, importable without torch (the CLIs' choices and the
companion's config validate against them; :mod:`policies.runner` builds them)."""

from __future__ import annotations

#: Every backend ``PolicyRunner`` accepts (see :mod:`policies.runner` for what each is).
BACKENDS: tuple[str, ...] = ("torch", "onnx", "onnx-int8", "sparse", "sparse-int16", "auto")
#: What ``auto`` tries, first that builds and agrees with torch wins; torch is the fallback.
AUTO_ORDER: tuple[str, ...] = ("sparse", "sparse-int16", "onnx-int8", "onnx")
