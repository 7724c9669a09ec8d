"""Controller building blocks (DESIGN.md §2)."""

from .tension import (
    CvxpyTensionSolver,
    DaqpTensionSolver,
    TensionQPConfig,
    TensionSolution,
    TensionSolver,
    TensionSolverError,
    make_tension_solver,
    solver_names,
)

__all__ = [
    "CvxpyTensionSolver",
    "DaqpTensionSolver",
    "TensionQPConfig",
    "TensionSolution",
    "TensionSolver",
    "TensionSolverError",
    "make_tension_solver",
    "solver_names",
]
