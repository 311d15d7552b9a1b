"""The sequential-convex-programming engine (SCvx style), shared by every nonconvex problem.

It solves the multiple-shooting program of :class:`NLP` — a convex cost, nonlinear dynamics
x_{k+1} = F(x_k, u_k, p), boundary values, bounds and nonconvex inequalities — by a sequence of
convex QPs with a sparsity pattern fixed for the whole run. The engine knows no arm and no
problem. Its rooms:

* ``settings`` — :class:`SCPSettings`, the engine's options;
* ``program`` — :class:`NLP`, its evaluation at a point, :class:`SCPOutcome`;
* ``subqp``, ``backend`` and ``active_set`` — the QP of one iteration and the solvers behind it
  (Clarabel; a primal–dual active set on the banded KKT matrix in stage order for the smallest
  variant, also the polish's linear algebra);
* ``hessians`` and ``convexify`` — second derivatives and the convexified exact Hessian;
* ``acceptance`` — filter, second-order correction, trust radius;
* ``polish`` — Newton–Lagrange steps on the identified active set;
* ``state`` and ``loop`` — the run's record and :func:`solve_scp`, the loop as named steps.
"""

from .hessians import dynamics_hessian, inequality_hessian, reduced_hessian_positive
from .loop import solve_scp
from .program import NLP, Evaluation, SCPOutcome, evaluate
from .settings import SCPSettings

__all__ = ["NLP", "Evaluation", "SCPOutcome", "SCPSettings", "dynamics_hessian", "evaluate",
           "inequality_hessian", "reduced_hessian_positive", "solve_scp"]
