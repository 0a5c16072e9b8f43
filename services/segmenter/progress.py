"""Progress reports at deterministic points, whatever order parallel chains report in."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class ProgressGate:
    """Emits ``(arm, sweeps)`` when the slowest chain of an arm crosses each of ``steps``
    evenly spaced points: the same sequence of reports for the same run, every time."""

    chains: int
    steps: int = 10
    _done: dict[tuple[str, int], int] = field(default_factory=dict)
    _emitted: dict[str, int] = field(default_factory=dict)

    def update(self, arm: str, chain: int, done: int, total: int) -> list[tuple[str, int, int]]:
        self._done[(arm, chain)] = max(done, self._done.get((arm, chain), 0))
        slowest = min(self._done.get((arm, c), 0) for c in range(self.chains))
        out = []
        k = self._emitted.get(arm, 0)
        while k < self.steps and slowest >= (k + 1) * total // self.steps:
            k += 1
            out.append((arm, k * total // self.steps, total))
        self._emitted[arm] = k
        return out
