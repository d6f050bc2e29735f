"""Re-export of :class:`RobotState` and :class:`RobotSpec` from :mod:`torchrl_raps.contract`."""

from __future__ import annotations

from torchrl_raps.contract import RobotSpec, RobotState

__all__ = ["RobotState", "RobotSpec"]
