#!/usr/bin/env python3
"""SLSQP (scipy.optimize, Kraft's SQP) optima of the problems in nlpql_hock_schittkowski.rs.

Regenerate with
    python3 -m venv .venv && .venv/bin/pip install scipy
    .venv/bin/python baselines/optim/tests/data/slsqp_reference.py > baselines/optim/tests/data/slsqp_reference.json

Problem definitions follow Hock & Schittkowski, "Test Examples for Nonlinear Programming
Codes", LNEMS 187, Springer 1981 (inequalities as g(x) >= 0, the scipy 'ineq' convention),
and must stay identical to the Rust test's. Analytic gradients are passed; the start points
are the standard ones (scipy's SLSQP, like NLPQL, clips a start outside the bounds into them).
"""
import json
import math

import numpy as np
import scipy
from scipy.optimize import minimize

INF = math.inf


def hs006():
    f = lambda x: (1 - x[0]) ** 2
    df = lambda x: np.array([-2 * (1 - x[0]), 0.0])
    eq = [(lambda x: 10 * (x[1] - x[0] ** 2), lambda x: np.array([-20 * x[0], 10.0]))]
    return f, df, [], eq, [(None, None)] * 2, [-1.2, 1.0]


def hs021():
    f = lambda x: 0.01 * x[0] ** 2 + x[1] ** 2 - 100
    df = lambda x: np.array([0.02 * x[0], 2 * x[1]])
    ineq = [(lambda x: 10 * x[0] - x[1] - 10, lambda x: np.array([10.0, -1.0]))]
    return f, df, ineq, [], [(2, 50), (-50, 50)], [-1.0, -1.0]


def hs023():
    f = lambda x: x[0] ** 2 + x[1] ** 2
    df = lambda x: np.array([2 * x[0], 2 * x[1]])
    ineq = [
        (lambda x: x[0] + x[1] - 1, lambda x: np.array([1.0, 1.0])),
        (lambda x: x[0] ** 2 + x[1] ** 2 - 1, lambda x: np.array([2 * x[0], 2 * x[1]])),
        (lambda x: 9 * x[0] ** 2 + x[1] ** 2 - 9, lambda x: np.array([18 * x[0], 2 * x[1]])),
        (lambda x: x[0] ** 2 - x[1], lambda x: np.array([2 * x[0], -1.0])),
        (lambda x: x[1] ** 2 - x[0], lambda x: np.array([-1.0, 2 * x[1]])),
    ]
    return f, df, ineq, [], [(-50, 50)] * 2, [3.0, 1.0]


def hs035():
    f = lambda x: (9 - 8 * x[0] - 6 * x[1] - 4 * x[2] + 2 * x[0] ** 2 + 2 * x[1] ** 2
                   + x[2] ** 2 + 2 * x[0] * x[1] + 2 * x[0] * x[2])
    df = lambda x: np.array([
        -8 + 4 * x[0] + 2 * x[1] + 2 * x[2],
        -6 + 4 * x[1] + 2 * x[0],
        -4 + 2 * x[2] + 2 * x[0],
    ])
    ineq = [(lambda x: 3 - x[0] - x[1] - 2 * x[2], lambda x: np.array([-1.0, -1.0, -2.0]))]
    return f, df, ineq, [], [(0, None)] * 3, [0.5, 0.5, 0.5]


def hs044():
    f = lambda x: (x[0] - x[1] - x[2] - x[0] * x[2] + x[0] * x[3] + x[1] * x[2]
                   - x[1] * x[3])
    df = lambda x: np.array([
        1 - x[2] + x[3], -1 + x[2] - x[3], -1 - x[0] + x[1], x[0] - x[1]])
    rows = [
        (8, [1, 2, 0, 0]), (12, [4, 1, 0, 0]), (12, [3, 4, 0, 0]),
        (8, [0, 0, 2, 1]), (8, [0, 0, 1, 2]), (5, [0, 0, 1, 1]),
    ]
    ineq = [(lambda x, c=c, a=a: c - np.dot(a, x), lambda x, a=a: -np.array(a, float))
            for c, a in rows]
    return f, df, ineq, [], [(0, None)] * 4, [0.0] * 4


def hs071():
    f = lambda x: x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2]
    df = lambda x: np.array([
        x[3] * (2 * x[0] + x[1] + x[2]), x[0] * x[3], x[0] * x[3] + 1,
        x[0] * (x[0] + x[1] + x[2])])
    ineq = [(lambda x: x[0] * x[1] * x[2] * x[3] - 25,
             lambda x: np.array([x[1] * x[2] * x[3], x[0] * x[2] * x[3],
                                 x[0] * x[1] * x[3], x[0] * x[1] * x[2]]))]
    eq = [(lambda x: np.dot(x, x) - 40, lambda x: 2 * np.asarray(x))]
    return f, df, ineq, eq, [(1, 5)] * 4, [1.0, 5.0, 5.0, 1.0]


def hs076():
    f = lambda x: (x[0] ** 2 + 0.5 * x[1] ** 2 + x[2] ** 2 + 0.5 * x[3] ** 2 - x[0] * x[2]
                   + x[2] * x[3] - x[0] - 3 * x[1] + x[2] - x[3])
    df = lambda x: np.array([
        2 * x[0] - x[2] - 1, x[1] - 3, 2 * x[2] - x[0] + x[3] + 1, x[3] + x[2] - 1])
    rows = [(5, [1, 2, 1, 1]), (4, [3, 1, 2, -1]), (-1.5, [0, -1, -4, 0])]
    ineq = [(lambda x, c=c, a=a: c - np.dot(a, x), lambda x, a=a: -np.array(a, float))
            for c, a in rows]
    return f, df, ineq, [], [(0, None)] * 4, [0.5] * 4


def hs118():
    def f(x):
        s = 0.0
        for k in range(5):
            a, b, c = x[3 * k], x[3 * k + 1], x[3 * k + 2]
            s += 2.3 * a + 1e-4 * a * a + 1.7 * b + 1e-4 * b * b + 2.2 * c + 1.5e-4 * c * c
        return s

    def df(x):
        out = np.zeros(15)
        for k in range(5):
            out[3 * k] = 2.3 + 2e-4 * x[3 * k]
            out[3 * k + 1] = 1.7 + 2e-4 * x[3 * k + 1]
            out[3 * k + 2] = 2.2 + 3e-4 * x[3 * k + 2]
        return out

    ineq = []

    def lin(coef, const):
        a = np.zeros(15)
        for i, v in coef:
            a[i] = v
        return (lambda x, a=a, c=const: np.dot(a, x) + c, lambda x, a=a: a.copy())

    # 0 <= x_{3j+1+i} - x_{3j-2+i} + 7 <= (13, 14, 13)[i], j = 1..4 (1-based indices).
    for j in range(1, 5):
        for i, upper in enumerate((13, 14, 13)):
            new, old = 3 * j + i, 3 * j - 3 + i
            ineq.append(lin([(new, 1), (old, -1)], 7))
            ineq.append(lin([(new, -1), (old, 1)], upper - 7))
    for k, rhs in enumerate((60, 50, 70, 85, 100)):
        ineq.append(lin([(3 * k, 1), (3 * k + 1, 1), (3 * k + 2, 1)], -rhs))
    bounds = [(8, 21), (43, 57), (3, 16)] + [(0, 90), (0, 120), (0, 60)] * 4
    x0 = [20, 55, 15] + [20, 60, 20] * 4
    return f, df, ineq, [], bounds, [float(v) for v in x0]


def surrogate_nonconvex():
    """The nonconvex quadratic surrogate of nlpql_surrogate.rs in scaled factors xi in [-1, 1]:
    a(xi) = a0 + b^T xi + xi^T Q xi, constraint 0.053 - z_c(xi) >= 0."""
    a0, b = 1.2, np.array([-0.10, 0.05, -0.08])
    Q = np.array([[0.06, 0.03, 0.0], [0.03, -0.04, 0.01], [0.0, 0.01, 0.05]])
    z0, e = 0.052, np.array([0.004, -0.003, 0.002])
    R = np.array([[5e-4, 0.0, -1.5e-4], [0.0, 3e-4, 0.0], [-1.5e-4, 0.0, 4e-4]])
    f = lambda x: a0 + b @ x + x @ Q @ x
    df = lambda x: b + (Q + Q.T) @ x
    ineq = [(lambda x: 0.053 - (z0 + e @ x + x @ R @ x), lambda x: -(e + (R + R.T) @ x))]
    return f, df, ineq, [], [(-1, 1)] * 3, [0.0, 0.0, 0.0]


PROBLEMS = {
    "hs006": hs006, "hs021": hs021, "hs023": hs023, "hs035": hs035,
    "hs044": hs044, "hs071": hs071, "hs076": hs076, "hs118": hs118,
    "surrogate_nonconvex": surrogate_nonconvex,
}


def run(make):
    f, df, ineq, eq, bounds, x0 = make()
    cons = [{"type": "ineq", "fun": c, "jac": j} for c, j in ineq]
    cons += [{"type": "eq", "fun": c, "jac": j} for c, j in eq]
    res = minimize(f, np.array(x0), jac=df, bounds=bounds, constraints=cons,
                   method="SLSQP", options={"ftol": 1e-12, "maxiter": 1000})
    return {"x": [float(v) for v in res.x], "f": float(res.fun), "success": bool(res.success),
            "nit": int(res.nit), "message": str(res.message)}


def main():
    out = {
        "source": "baselines/optim/tests/data/slsqp_reference.py: scipy.optimize.minimize(method='SLSQP', "
                  "ftol=1e-12, maxiter=1000, analytic gradients, standard start points)",
        "scipy_version": scipy.__version__,
        "numpy_version": np.__version__,
        "problems": {name: run(make) for name, make in PROBLEMS.items()},
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
