"""Geometry of the stand-in's tabletop scene (pot, lid, block) and the object predicates the
tasks are built from (pure numpy; world frame, table top at z = 0, metres). The tasks, their
stages and their goals are in :mod:`robot_drivers.mujoco_sim.tasks`.

The original task "open the pot, put the block in, close the pot" (``INSTRUCTION``) has the
stages ``STAGE_NAMES``, detected in order and latched:

1. ``open the pot``: :func:`lid_open`: the lid's centre is off the pot opening (horizontal
   distance from the pot axis > ``POT_INNER + LID_HALF``).
2. ``put the block in``: :func:`block_in_pot`: the block's centre is inside the pot's inner
   walls and below the rim.
3. ``close the pot``: :func:`lid_closed`: the lid rests on the rim (centred within
   ``CLOSE_TOL``, height within ``CLOSE_Z_TOL`` of the resting height, tilt < ``CLOSE_TILT``)
   with the block still inside.
"""
from __future__ import annotations

import numpy as np

INSTRUCTION = "open the pot, put the block in, close the pot"
STAGE_NAMES: tuple[str, ...] = ("open the pot", "put the block in", "close the pot")

POT_INNER = 0.06  # half inner width of the square pot (m)
POT_WALL = 0.008  # wall thickness (m)
POT_HEIGHT = 0.07  # rim height above the table (m)
LID_HALF = 0.075  # half width of the lid plate (m)
LID_THICK = 0.005  # half thickness of the lid plate (m)
HANDLE_HALF = (0.012, 0.012, 0.02)  # handle box half sizes (m)
BLOCK_HALF = 0.02  # half edge of the wooden block (m)
LID_REST_Z = POT_HEIGHT + LID_THICK  # lid centre height when closed (m)
HANDLE_CENTER_Z = LID_THICK + HANDLE_HALF[2]  # handle centre above the lid centre (m)
CLOSE_TOL = 0.02
CLOSE_Z_TOL = 0.01
CLOSE_TILT = 0.15  # rad

# placement region of pot and block centres on the table (x range, y range), m, world frame
POT_REGION = ((0.40, 0.48), (-0.14, -0.06))
BLOCK_REGION = ((0.34, 0.46), (0.08, 0.16))
LID_PARK_OFFSET = (-0.04, -0.17)  # where the expert parks the lid, relative to the pot (m)
# where the expert sets the block on the lid, relative to the lid centre (m): towards the arm,
# clear of the handle (handle half width + block half width + 13 mm)
LID_BLOCK_OFFSET = (-0.045, 0.0)


def tilt(quat_wxyz: np.ndarray) -> float:
    """Angle (rad) between the body's z axis and the world z axis."""
    w, x, y, z = quat_wxyz
    zz = 1.0 - 2.0 * (x * x + y * y)  # R[2, 2]
    return float(np.arccos(np.clip(zz, -1.0, 1.0)))


def lid_open(pot_xy: np.ndarray, lid_pos: np.ndarray) -> bool:
    """The pot opening is uncovered (the lid is off to the side)."""
    return bool(np.linalg.norm(lid_pos[:2] - pot_xy) > POT_INNER + LID_HALF)


def block_in_pot(pot_xy: np.ndarray, block_pos: np.ndarray) -> bool:
    """The block's centre is inside the inner walls and below the rim."""
    d = np.abs(block_pos[:2] - pot_xy)
    return bool(np.all(d < POT_INNER) and block_pos[2] < POT_HEIGHT)


def block_on_lid(lid_pos: np.ndarray, block_pos: np.ndarray, tol: float) -> bool:
    """The block's centre is over the lid plate and the block rests on the plate's top (its
    centre within ``tol`` m of a block's half edge above the plate)."""
    rest = lid_pos[2] + LID_THICK + BLOCK_HALF
    return bool(np.all(np.abs(block_pos[:2] - lid_pos[:2]) < LID_HALF)
                and abs(block_pos[2] - rest) < tol)


def lid_closed(pot_xy: np.ndarray, lid_pos: np.ndarray, lid_quat_wxyz: np.ndarray) -> bool:
    """The lid rests centred and flat on the rim."""
    return bool(np.linalg.norm(lid_pos[:2] - pot_xy) < CLOSE_TOL
                and abs(lid_pos[2] - LID_REST_Z) < CLOSE_Z_TOL
                and tilt(lid_quat_wxyz) < CLOSE_TILT)
