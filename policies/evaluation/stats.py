"""Statistics for comparing methods on matched episodes."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass


def binom_cdf_half(k: int, n: int) -> float:
    """P(X ≤ k) for X ~ Binomial(n, 1/2), exact (integer sums, one division)."""
    if k < 0:
        return 0.0
    if k >= n:
        return 1.0
    # exact integer arithmetic; the one division rounds once (2 ** n overflows floats past n ~ 1023)
    return sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value for discordant counts ``b`` and ``c``.

    ``b``: episodes only the first method solved, ``c``: only the second. Under H0 each
    discordant episode goes either way with probability 1/2, so
    p = min(1, 2·P(X ≤ min(b, c))), X ~ Binomial(b + c, 1/2); no discordant pair: p = 1.
    """
    if b < 0 or c < 0:
        raise ValueError(f"discordant counts must be non-negative, got {b}, {c}")
    n = b + c
    if n == 0:
        return 1.0
    return min(1.0, 2.0 * binom_cdf_half(min(b, c), n))


@dataclass(frozen=True)
class McNemarResult:
    first: str
    second: str
    scope: str
    matched: int
    only_first: int
    only_second: int
    p_value: float

    def as_dict(self) -> dict:
        return {"first": self.first, "second": self.second, "scope": self.scope, "matched": self.matched,
                "only_first": self.only_first, "only_second": self.only_second, "p_value": self.p_value}


def compare_success(first: str, second: str, a: Mapping[tuple, bool], b: Mapping[tuple, bool],
                    scope: str = "all") -> McNemarResult:
    """McNemar on the episode keys both maps hold (key -> success)."""
    keys = sorted(set(a) & set(b))
    only_a = sum(a[k] and not b[k] for k in keys)
    only_b = sum(b[k] and not a[k] for k in keys)
    return McNemarResult(first, second, scope, len(keys), only_a, only_b, mcnemar_exact(only_a, only_b))


def pairwise(outcomes: Mapping[str, Mapping[tuple, bool]], scopes: Iterable[str] | None = None
             ) -> list[McNemarResult]:
    """Every pair of methods; keys are (scenario, instance, seed). ``scopes``: scenarios to
    test separately besides ``all``."""
    names = sorted(outcomes)
    out: list[McNemarResult] = []
    for i, m1 in enumerate(names):
        for m2 in names[i + 1:]:
            out.append(compare_success(m1, m2, outcomes[m1], outcomes[m2]))
            for s in scopes or ():
                out.append(compare_success(m1, m2, {k: v for k, v in outcomes[m1].items() if k[0] == s},
                                           {k: v for k, v in outcomes[m2].items() if k[0] == s}, scope=s))
    return out
