"""IPOPT's return statuses and the Pyomo statuses ``cyipopt_nl`` reports for them.

The classes follow those Pyomo's SOL reader (``pyomo.opt.plugins.sol``) gives IPOPT's AMPL
result codes; CPU/wall time limits are reported as ``maxTimeLimit`` rather than lumped with
iterations.
"""

from __future__ import annotations

from typing import NamedTuple

from pyomo.opt import SolutionStatus, SolverStatus, TerminationCondition


class Statuses(NamedTuple):
    """Pyomo's three statuses of one solve."""

    termination: TerminationCondition
    solver_status: SolverStatus
    solution_status: SolutionStatus


#: IPOPT's ApplicationReturnStatus: integer code (cyipopt's ``info["status"]``) → name (what
#: ``casadi.nlpsol`` reports as ``return_status``).
IPOPT_RETURN_STATUS: dict[int, str] = {
    0: "Solve_Succeeded",
    1: "Solved_To_Acceptable_Level",
    2: "Infeasible_Problem_Detected",
    3: "Search_Direction_Becomes_Too_Small",
    4: "Diverging_Iterates",
    5: "User_Requested_Stop",
    6: "Feasible_Point_Found",
    -1: "Maximum_Iterations_Exceeded",
    -2: "Restoration_Failed",
    -3: "Error_In_Step_Computation",
    -4: "Maximum_CpuTime_Exceeded",
    -5: "Maximum_WallTime_Exceeded",
    -10: "Not_Enough_Degrees_Of_Freedom",
    -11: "Invalid_Problem_Definition",
    -12: "Invalid_Option",
    -13: "Invalid_Number_Detected",
    -100: "Unrecoverable_Exception",
    -101: "NonIpopt_Exception_Thrown",
    -102: "Insufficient_Memory",
    -199: "Internal_Error",
}

#: IPOPT status name → (termination condition, solver status, solution status).
STATUS_TABLE: dict[str, Statuses] = {
    "Solve_Succeeded": Statuses(
        TerminationCondition.optimal, SolverStatus.ok, SolutionStatus.optimal),
    "Solved_To_Acceptable_Level": Statuses(
        TerminationCondition.optimal, SolverStatus.ok, SolutionStatus.optimal),
    "Feasible_Point_Found": Statuses(
        TerminationCondition.feasible, SolverStatus.ok, SolutionStatus.feasible),
    "Infeasible_Problem_Detected": Statuses(
        TerminationCondition.infeasible, SolverStatus.warning, SolutionStatus.infeasible),
    "Diverging_Iterates": Statuses(
        TerminationCondition.unbounded, SolverStatus.warning, SolutionStatus.unbounded),
    "Maximum_Iterations_Exceeded": Statuses(
        TerminationCondition.maxIterations, SolverStatus.warning, SolutionStatus.stoppedByLimit),
    "Maximum_CpuTime_Exceeded": Statuses(
        TerminationCondition.maxTimeLimit, SolverStatus.warning, SolutionStatus.stoppedByLimit),
    "Maximum_WallTime_Exceeded": Statuses(
        TerminationCondition.maxTimeLimit, SolverStatus.warning, SolutionStatus.stoppedByLimit),
    "User_Requested_Stop": Statuses(
        TerminationCondition.userInterrupt, SolverStatus.aborted, SolutionStatus.stoppedByLimit),
    "Invalid_Problem_Definition": Statuses(
        TerminationCondition.invalidProblem, SolverStatus.error, SolutionStatus.error),
    "Not_Enough_Degrees_Of_Freedom": Statuses(
        TerminationCondition.invalidProblem, SolverStatus.error, SolutionStatus.error),
}

#: Any status not in :data:`STATUS_TABLE` (restoration failure, tiny step, invalid number, …).
ERROR_STATUS = Statuses(TerminationCondition.error, SolverStatus.error, SolutionStatus.error)

#: Solver statuses whose (possibly non-optimal) point is loaded into the model, as Pyomo's
#: ``ModelSolutions.load_from`` does (it warns for ``warning``).
LOADABLE_STATUSES = (SolverStatus.ok, SolverStatus.warning)


def classify(status_name: str) -> Statuses:
    """Pyomo's statuses for IPOPT's status ``status_name`` (:data:`ERROR_STATUS` if unknown)."""
    return STATUS_TABLE.get(status_name, ERROR_STATUS)
