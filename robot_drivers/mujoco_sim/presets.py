"""Robot presets of the MuJoCo stand-in: which URDF, which EE frame, tool axes, home posture.

The stand-in builds its MuJoCo arm from the same pinocchio model it uses for IK, so the
simulated kinematics are exactly the URDF's. Every preset's URDF can be replaced by a vendor
URDF (``driver.mujoco.urdf_path``) with the same EE frame, or a custom frame
(``driver.mujoco.ee_frame``).

Tool convention: the controlled TCP frame has its z axis along the approach direction (out of
the palm, between the fingertips) and the fingers close along its y axis.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path



def _erd_root() -> Path:
    """example-robot-data's ``robots`` directory (installed in the cmeel prefix next to
    pinocchio)."""
    import pinocchio

    prefix = Path(pinocchio.__file__).resolve().parents[4]  # .../cmeel.prefix
    root = prefix / "share" / "example-robot-data" / "robots"
    if not (root / "panda_description").is_dir():
        raise FileNotFoundError(f"example-robot-data robots not found at {root}; "
                                "pip install example-robot-data")
    return root


@dataclass(frozen=True)
class RobotPreset:
    """One arm model.

    Attributes:
        name: preset key.
        label: human description (says when the model is only a kinematic stand-in).
        urdf: URDF path relative to example-robot-data's ``robots`` directory.
        ee_frame: URDF link whose pose (plus the tool transform) is controlled.
        tool_xyz: TCP offset from ``ee_frame`` in its axes (m).
        tool_rpy: TCP rotation from ``ee_frame`` (rad, xyz Euler) so TCP z = approach axis.
        home: home joint positions (rad), tool pointing down over the table.
        base_height: the base sits on a pedestal this high above the table top (m).
    """

    name: str
    label: str
    urdf: str
    ee_frame: str
    tool_xyz: tuple[float, float, float]
    tool_rpy: tuple[float, float, float]
    home: tuple[float, ...]
    base_height: float = 0.0

    def urdf_path(self) -> Path:
        return _erd_root() / self.urdf


PRESETS: dict[str, RobotPreset] = {
    "panda": RobotPreset(
        name="panda",
        label="Franka Emika Panda (7-DoF), example-robot-data URDF",
        urdf="panda_description/urdf/panda.urdf",
        ee_frame="panda_hand_tcp",
        tool_xyz=(0.0, 0.0, 0.0),
        tool_rpy=(0.0, 0.0, 0.0),
        home=(-0.08803383534641868, -0.2603381156176685, 0.08517414586500081,
              -2.4313451335240424, 0.026556814984739576, 2.1717387167003284,
              0.7646594276371856),  # TCP at (0.45, 0, 0.30) m, pointing down
    ),
    "z1": RobotPreset(
        name="z1",
        label="Unitree Z1 (6-DoF): kinematic stand-in for Cybopal / ARX arms",
        urdf="z1_description/urdf/z1.urdf",
        ee_frame="gripperStator",
        tool_xyz=(0.09, 0.0, 0.0),
        tool_rpy=(0.0, 1.5707963267948966, 0.0),
        home=(0.0, 2.1076272399192435, -1.6549386066128295, 1.1180946830713658, 0.0, 0.0),
        base_height=0.15,  # TCP at (0.40, 0, 0.10) m in the base frame, pointing down
    ),
    "ur5": RobotPreset(
        name="ur5",
        label="Universal Robots UR5 (6-DoF): kinematic stand-in for Cybopal / ARX arms",
        urdf="ur_description/urdf/ur5_robot.urdf",
        ee_frame="ee_link",
        tool_xyz=(0.09, 0.0, 0.0),
        tool_rpy=(0.0, 1.5707963267948966, 0.0),
        home=(0.0, -1.57, 1.57, -1.57, -1.57, 0.0),  # TCP near (0.49, 0.11, 0.34) m, down
    ),
}


def get_preset(name: str) -> RobotPreset:
    """Preset by name; raises ValueError listing the known presets."""
    if name not in PRESETS:
        raise ValueError(f"unknown robot preset {name!r}; known presets: {sorted(PRESETS)}")
    return PRESETS[name]
