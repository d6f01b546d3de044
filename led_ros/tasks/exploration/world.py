"""The Khepera exploration world: one definition that every engine uses.

The arena, the robot, its IR ring, the trials and the noise are the shared Khepera arena's
(``led_ros.worlds.arena``); what makes the task is here: the cell-visit fitness and the
hand-designed demonstrator (Pagliuca & Nolfi 2015, section 2; docs/choices.md).  Both are compiled
scalar rules that both engines call, so parity between engines reduces to the geometry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from led_ros.errors import shown
from led_ros.worlds.arena import KheperaArenaConfig

__all__ = ["ExplorationConfig", "cell_index", "demonstrator_speeds"]


@dataclass(frozen=True)
class ExplorationConfig(KheperaArenaConfig):
    """Every number of the exploration world.  Values are the paper's or the authors' simulators' (docs/choices.md)."""

    grid_cells: int = 10  # 10 x 10 cells of 10 cm
    # Demonstrator: the sensor pairs whose mean activation slows the opposite wheel, and the level
    # above which a side counts as "active" for the turn-left-when-both-sides-are-active rule.
    demonstrator_left_sensors: tuple[int, int] = (0, 1)
    demonstrator_right_sensors: tuple[int, int] = (4, 5)
    demonstrator_active_threshold: float = 0.1

    def validate(self) -> None:
        """Raise ValueError naming the first value that cannot describe a world."""
        super().validate()
        if self.grid_cells < 1:
            raise ValueError(f"grid_cells must be >= 1, got {shown(self.grid_cells)}")
        self.check_sensor_indices("demonstrator_left_sensors", "demonstrator_right_sensors")


# --- Scalar rules shared by every engine (compiled; also callable from plain Python) ----------


@numba.njit(cache=True, inline="always")
def demonstrator_speeds(ir: np.ndarray, left: np.ndarray, right: np.ndarray, threshold: float,
                        vmax: float) -> tuple[float, float]:
    """The paper's hand-designed explorer: (left, right) wheel speeds in m/s from IR readings.

    Both wheels run at top speed; each wheel is slowed in proportion to the mean activation of the
    two sensors on the opposite side, so the robot turns away from what it senses.  When both sides
    are active it turns left: the left wheel is slowed by the stronger side, the right runs free.
    """
    a_left = 0.5 * (ir[left[0]] + ir[left[1]])
    a_right = 0.5 * (ir[right[0]] + ir[right[1]])
    if a_left > threshold and a_right > threshold:
        return vmax * (1.0 - max(a_left, a_right)), vmax
    return vmax * (1.0 - a_right), vmax * (1.0 - a_left)


@numba.njit(cache=True, inline="always")
def cell_index(x: float, y: float, arena_size: float, cells: int) -> int:
    """Index in [0, cells**2) of the grid cell that holds (x, y)."""
    i = min(max(int(x / arena_size * cells), 0), cells - 1)
    j = min(max(int(y / arena_size * cells), 0), cells - 1)
    return j * cells + i
