"""The model document's example (``scp-arm docs model``): a user's own model, written from scratch,
runs through ``solve``; its derivatives are exact (finite differences) and its solve agrees with the
protocol's identities."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import numpy as np
from conftest import fd_jacobian

DOC = Path(__file__).resolve().parents[2] / "scp_arm" / "docs" / "model.md"


def _example() -> tuple[dict, str]:
    code = re.findall(r"```python\n(.*?)```", DOC.read_text(encoding="utf-8"), re.S)
    assert len(code) == 1
    ns: dict = {"__name__": "__doc_example__"}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code[0], "model.md example", "exec"), ns)
    return ns, out.getvalue()


def test_the_model_documents_user_model_solves_and_its_derivatives_are_exact():
    ns, printed = _example()
    assert printed.startswith("torque: optimal (local: one start)")
    model = ns["SpringElbowArm"]()
    rng = np.random.default_rng(5)
    for _ in range(10):
        q, w = rng.normal(size=6), rng.normal(size=2)
        _, jac = model.inverse_dynamics_jacobian(q[:2], q[2:4], q[4:])

        def tau(v, m=model):
            return m.inverse_dynamics_jacobian(v[:2], v[2:4], v[4:])[0]

        def grad(v, m=model, w=w):
            return w @ m.inverse_dynamics_jacobian(v[:2], v[2:4], v[4:])[1]

        np.testing.assert_allclose(jac, fd_jacobian(tau, q), atol=1e-7)
        hess = model.inverse_dynamics_hessian(q[:2], q[2:4], q[4:], w)
        np.testing.assert_allclose(hess, fd_jacobian(grad, q), atol=1e-7)
        # the bias at rest is the potential's gradient (the spring), M is symmetric positive definite
        np.testing.assert_allclose(model.gravity(q[:2]), fd_jacobian(model.potential, q[:2]), atol=1e-8)
        m = model.mass_matrix(q[:2])
        assert np.allclose(m, m.T) and np.all(np.linalg.eigvalsh(m) > 0)
    r = ns["r"]
    assert r.verification.max_dynamics_defect <= 1e-8 and r.verification.max_flow_defect <= 1e-6
