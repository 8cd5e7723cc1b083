"""The plant: n-DOF serial arm (4), hydraulic actuators (5)-(7), the wall (1), machines."""

from .arm import SerialArm as SerialArm
from .environment import Wall as Wall
from .library import RobotModel as RobotModel
from .library import paper_3dof as paper_3dof
from .machines import get_model as get_model
from .machines import list_models as list_models

__all__ = ["RobotModel", "SerialArm", "Wall", "get_model", "list_models", "paper_3dof"]
