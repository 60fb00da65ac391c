"""The numerical solvers of the planner's step: numpy/scipy programs, our own interior points
and Clarabel's own API. Importable without cvxpy (the cvxpy formulations, the reference every
fast path is tested against, live in coordinator.formulation)."""
