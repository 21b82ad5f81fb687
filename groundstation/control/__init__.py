"""The NMPC of the paper (opengen problem, embedded PANOC solver). Pure computation, no I/O.

Public API::

    controller = NmpcController(settings)             # settings: mission.schema.NmpcSettings
    out = controller.step(t, x, reference)            # x (8,) = [p, v, roll, pitch], ENU
    out.u                                             # [T (m/s^2), roll_ref, pitch_ref (rad)]
    out.solution.states, out.solution.inputs, out.stats
    controller.reset(u_last)

Roll and pitch follow ``model.rotation_matrix``: R = R_y(pitch) R_x(roll) in ENU.
"""

from .controller import ControlOutput, NmpcController
from .errors import ControlError, SolverUnavailableError
from .model import ModelParameters, rotation_matrix
from .problem import NmpcProblem, opengen_problem
from .reference import ReferenceTrajectory, SquarePath, SquareWaypoints, horizon_reference
from .solution import ExitStatus, NmpcSolution, SolverStats

__all__ = [
    "ControlError",
    "ControlOutput",
    "ExitStatus",
    "ModelParameters",
    "NmpcController",
    "NmpcProblem",
    "NmpcSolution",
    "ReferenceTrajectory",
    "SolverStats",
    "SolverUnavailableError",
    "SquarePath",
    "SquareWaypoints",
    "horizon_reference",
    "opengen_problem",
    "rotation_matrix",
]
