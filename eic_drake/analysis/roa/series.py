"""Truncated power series and polynomial helpers of the ROA analysis (docs/bounds.md#region-of-attraction)."""

from __future__ import annotations

import math

import numpy as np
import pydrake.symbolic as sym
from pydrake.solvers import ClarabelSolver, CsdpSolver, ScsSolver

from ...errors import ModelError


#: Open-source SDP solvers bundled with Drake (Mosek is present but unlicensed).
SOLVERS = {"clarabel": ClarabelSolver, "csdp": CsdpSolver, "scs": ScsSolver}


# ----------------------------------------------------------------------------- series

class _Series:
    """Truncated multivariate power series (``symbolic.Polynomial``) of total degree ≤ ``degree``."""

    def __init__(self, degree: int):
        self.degree = int(degree)

    def trunc(self, p: sym.Polynomial) -> sym.Polynomial:
        out = sym.Polynomial()
        for mono, coef in p.monomial_to_coefficient_map().items():
            if mono.total_degree() <= self.degree:
                out.AddProduct(coef, mono)
        return out

    def mul(self, *factors) -> sym.Polynomial:
        out = factors[0]
        for p in factors[1:]:
            out = self.trunc(out * p)
        return out

    @staticmethod
    def constant(p: sym.Polynomial) -> float:
        for mono, coef in p.monomial_to_coefficient_map().items():
            if mono.total_degree() == 0:
                return float(coef.Evaluate())
        return 0.0

    def reciprocal(self, p: sym.Polynomial, what: str) -> sym.Polynomial:
        """``1/p`` as a series; ``p(0)`` must not vanish."""
        a0 = self.constant(p)
        if not (math.isfinite(a0) and abs(a0) > 1e-12):
            raise ModelError(f"{what} vanishes at the upright: the EIC law is singular there")
        r = p - sym.Polynomial(a0)
        term = sym.Polynomial(1.0 / a0)
        out = term
        for _ in range(self.degree):
            term = self.mul(term, r * (-1.0 / a0))
            out = out + term
        return out

    def taylor(self, expr, variables) -> sym.Polynomial:
        """Taylor polynomial at 0 of a (trigonometric) expression in ``variables``."""
        variables = list(variables)
        e = expr if isinstance(expr, sym.Expression) else sym.Expression(expr)
        if not e.GetVariables().IsSubsetOf(sym.Variables(variables)):
            raise ModelError("internal: expression has variables outside the expansion point")
        env = {v: 0.0 for v in variables}
        p = sym.Polynomial(sym.TaylorExpand(e, env, self.degree), sym.Variables(variables))
        return _clean(p)


def _clean(p: sym.Polynomial, relative: float = 1e-12) -> sym.Polynomial:
    """Drop coefficients below ``relative`` × the largest (round-off of cancelled terms)."""
    coefs = [abs(float(c.Evaluate())) for c in p.monomial_to_coefficient_map().values()]
    if not coefs:
        return p
    return p.RemoveTermsWithSmallCoefficients(relative * max(coefs))


def _quadratic(z, M=None) -> sym.Expression:
    """``zᵀ M z`` (``M`` float or decision variables; identity when omitted) as one Expression."""
    out = sym.Expression(0.0)
    for i in range(len(z)):
        if M is None:
            out = out + z[i] * z[i]
            continue
        for j in range(len(z)):
            out = out + z[i] * M[i, j] * z[j]
    return out


def _linear(T: np.ndarray, z) -> list:
    """``T z`` for a float matrix and a vector of Variables/Expressions."""
    return [sum((float(T[i, j]) * z[j] for j in range(len(z))), sym.Expression(0.0)) for i in range(T.shape[0])]


def _compile(p: sym.Polynomial, variables) -> tuple:
    """``(coefficients, exponents)`` for vectorised evaluation of a polynomial."""
    items = list(p.monomial_to_coefficient_map().items())
    if not items:
        return np.zeros(1), np.zeros((1, len(variables)), dtype=int)
    coef = np.array([float(c.Evaluate()) for _, c in items])
    expo = np.array([[mono.degree(v) for v in variables] for mono, _ in items], dtype=int)
    return coef, expo


def _evaluate(compiled, X: np.ndarray) -> np.ndarray:
    coef, expo = compiled
    X = np.atleast_2d(X)
    top = int(expo.max()) if expo.size else 0
    powers = np.empty((top + 1,) + X.shape)
    powers[0] = 1.0
    for k in range(1, top + 1):
        powers[k] = powers[k - 1] * X
    cols = np.arange(X.shape[1])
    mono = np.prod(powers[expo, :, cols[None, :]], axis=1)  # (terms, k)
    return coef @ mono
