"""The simple grid search of thesis 4.3.1, the baseline that checks the edge (figure 5.8)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .oracle import StableOracle
from .result import EdgeResult


@dataclass
class GridResult:
    axis1: np.ndarray  # (n1,) grid values
    axis2: np.ndarray  # (n2,)
    stable: np.ndarray  # (n2, n1) bool
    evaluations: int

    def points(self) -> np.ndarray:
        g1, g2 = np.meshgrid(self.axis1, self.axis2)
        return np.column_stack([g1.ravel(), g2.ravel()])

    def to_dict(self) -> dict[str, Any]:
        return {
            "axis1": self.axis1.tolist(),
            "axis2": self.axis2.tolist(),
            "stable": self.stable.astype(int).tolist(),
            "evaluations": self.evaluations,
        }


def grid_search(
    stable: StableOracle,
    axis1: Sequence[float] | np.ndarray,
    axis2: Sequence[float] | np.ndarray,
    progress: Callable[[int, int], None] | None = None,
) -> GridResult:
    """The simple grid search of 4.3.1: every (axis 1, axis 2) combination tested."""
    a1, a2 = np.asarray(axis1, dtype=float), np.asarray(axis2, dtype=float)
    out = np.zeros((a2.size, a1.size), dtype=bool)
    total = out.size
    for j, v2 in enumerate(a2):
        for i, v1 in enumerate(a1):
            out[j, i] = bool(stable(np.array([v1, v2])))
        if progress is not None:
            progress((j + 1) * a1.size, total)
    return GridResult(a1, a2, out, total)


def grid_agreement(edge: EdgeResult, grid: GridResult) -> float:
    """Fraction of grid points on which the edge polygon (inside = stable) and the grid search agree."""
    inside = edge.contains(grid.points()).reshape(grid.stable.shape)
    return float(np.mean(inside == grid.stable))
