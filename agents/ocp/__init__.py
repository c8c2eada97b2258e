"""The local optimal control problem: described by OcpProblem, solved by OcpSolver."""

from agents.ocp.problem import CollisionSpec, OcpProblem, PotentialMode, StepParams
from agents.ocp.solver import OcpSolver, Solution, SolverKind

__all__ = ["CollisionSpec", "OcpProblem", "OcpSolver", "PotentialMode", "Solution", "SolverKind", "StepParams"]
