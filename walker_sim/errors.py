"""The testbed's exception roots: :class:`WalkerError` for every refusal of every package, and
:class:`WalkerSimError` for the simulator's. Each package has one base under :class:`WalkerError`
(``walker_daq.errors.WalkerDaqError``, ``walker_analysis.stability.errors.WalkerStabilityError``,
``walker_analysis.postprocess.errors.PostprocessError``, ``walker_analysis.identification.errors.IdentificationError``),
so that a CLI catches one type, prints one line and exits 2.
"""

from __future__ import annotations


class WalkerError(Exception):
    """An input the testbed cannot work with (a bad parameter, an unusable bag, a walker with no gait)."""


class WalkerSimError(WalkerError):
    """The simulator cannot run on its input (parameters, initial state, a walker that reaches no gait)."""
