"""The bag tools' progress line: the one shared by every long CLI, :class:`walker_sim.longrun.Progress`."""

from walker_sim.longrun import Progress

__all__ = ["Progress"]
