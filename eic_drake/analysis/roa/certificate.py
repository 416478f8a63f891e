"""The SOS certificate of the ROA: ``V = xᵀPx`` and its level (docs/bounds.md#region-of-attraction)."""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from typing import Optional

import numpy as np
import pydrake.symbolic as sym
from pydrake.math import RealContinuousLyapunovEquation
from pydrake.solvers import MathematicalProgram

from ...errors import ConfigurationError, ModelError
from .series import SOLVERS, _clean, _linear, _quadratic
from .loop import PolynomialLoop
from .checks import sampled_level_bound


# ----------------------------------------------------------------------------- certificate

@dataclasses.dataclass
class Certificate:
    """Sublevel set ``{x : xᵀ P x ≤ ρ}`` certified for the polynomial loop.

    Attributes
    ----------
    P : (4, 4) ndarray
        Lyapunov matrix, ``V(x) = xᵀ P x`` (controller coordinates, rad and rad/s).
    rho : float
        Certified level.
    solver : str
    seconds : float
        Wall time of the whole search.
    history : list of dict
        Per alternation step: ``rho``, ``volume``, ``volume_gain`` of the V-step that followed.
    multiplier_degree : int
        Degree of ``λ``.
    input_limit : float or None
        ``u_max`` of constraint (U) (None: not imposed).
    limited_by : str
        ``"lyapunov"`` or ``"input"``: the constraint active at the final level.
    rho_lyapunov, rho_input, rho_box : float
        The levels each constraint alone allows (final ``P``; ``rho`` is their minimum up to
        the bisection tolerance).
    state_names : tuple of str
    bounds : (4,) ndarray
        Validity box ``|x_i| ≤ b_i`` the set was kept inside (``inf``: none).
    """

    P: np.ndarray
    rho: float
    solver: str
    seconds: float
    history: list
    multiplier_degree: int
    input_limit: Optional[float]
    limited_by: str
    rho_lyapunov: float
    rho_input: float
    state_names: tuple
    rho_box: float = math.inf
    bounds: np.ndarray = dataclasses.field(default_factory=lambda: np.full(4, np.inf))

    def V(self, X) -> np.ndarray:
        """``xᵀ P x`` at states ``X`` (k × 4).

        Parameters
        ----------
        X : (k, 4) array_like
            States ``(θ1, θ2, θ̇1, θ̇2)`` (controller coordinates).
        """
        X = np.atleast_2d(np.asarray(X, float))
        return np.einsum("ki,ij,kj->k", X, self.P, X)

    @property
    def extents(self) -> np.ndarray:
        """Half-width of the set along each coordinate, ``√(ρ (P⁻¹)_ii)``."""
        return np.sqrt(self.rho * np.diag(np.linalg.inv(self.P)))

    @property
    def semi_axes(self) -> np.ndarray:
        """Semi-axes of the ellipsoid (mixed units), ascending."""
        return np.sort(np.sqrt(self.rho / np.linalg.eigvalsh(self.P)))

    @property
    def volume_proxy(self) -> float:
        """``√(ρ⁴ / det P)`` (∝ the ellipsoid's volume)."""
        return float(np.sqrt(self.rho ** 4 / np.linalg.det(self.P)))

    def boundary_samples(self, count: int, seed: int = 0) -> np.ndarray:
        """``count`` states with ``V = ρ``, uniform directions in balanced coordinates.

        Parameters
        ----------
        count : int
            Number of samples.
        seed : int
            Seed of the samples.
        """
        rng = np.random.default_rng([seed, 4242])
        d = rng.normal(size=(count, 4))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return self.from_balanced(d * math.sqrt(self.rho))

    def interior_samples(self, count: int, seed: int = 0) -> np.ndarray:
        """``count`` states uniform in the ellipsoid ``V ≤ ρ``.

        Parameters
        ----------
        count : int
            Number of samples.
        seed : int
            Seed of the samples.
        """
        rng = np.random.default_rng([seed, 4343])
        d = rng.normal(size=(count, 4))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        r = rng.uniform(size=(count, 1)) ** 0.25
        return self.from_balanced(d * r * math.sqrt(self.rho))

    def from_balanced(self, Z) -> np.ndarray:
        """``x = L⁻ᵀ z`` (``P = L Lᵀ``).

        Parameters
        ----------
        Z : (k, 4) array_like
            States in balanced coordinates.
        """
        L = np.linalg.cholesky(self.P)
        return np.linalg.solve(L.T, np.atleast_2d(Z).T).T

    def ray_point(self, direction) -> np.ndarray:
        """The boundary point along a direction ``d`` of state space, ``d √(ρ / V(d))``.

        Parameters
        ----------
        direction : (4,) array_like
            A non-zero state direction.
        """
        d = np.asarray(direction, float)
        return d * math.sqrt(self.rho / float(self.V(d)[0]))

    def to_dict(self) -> dict:
        """Plain data (infinite levels and bounds as None)."""
        fin = lambda v: None if not math.isfinite(v) else float(v)  # noqa: E731
        history = [{k: (fin(v) if isinstance(v, float) else v) for k, v in h.items()} for h in self.history]
        return {"P": self.P.tolist(), "rho": self.rho, "P_over_rho": (self.P / self.rho).tolist(),
                "state_names": list(self.state_names), "solver": self.solver, "seconds": self.seconds,
                "multiplier_degree": self.multiplier_degree, "input_limit": self.input_limit,
                "limited_by": self.limited_by, "rho_lyapunov": fin(self.rho_lyapunov),
                "rho_input": fin(self.rho_input), "rho_box": fin(self.rho_box),
                "bounds": [None if not np.isfinite(b) else float(b) for b in self.bounds],
                "extents": self.extents.tolist(),
                "semi_axes": self.semi_axes.tolist(), "history": history}


class _Balanced:
    """The polynomial loop in coordinates ``z = Lᵀ x`` with ``P = L Lᵀ`` (``V = zᵀz``)."""

    def __init__(self, loop: PolynomialLoop, P: np.ndarray, z):
        try:
            L = np.linalg.cholesky(P)
        except np.linalg.LinAlgError:
            raise ModelError("Lyapunov matrix P is not positive definite") from None
        self.L = L
        self.z = z
        self.Z = sym.Variables(z)
        Tx = np.linalg.inv(L.T)  # x = Tx z
        xz = _linear(Tx, z)
        subs = {loop.variables[i]: xz[i] for i in range(4)}
        fx = [p.ToExpression().Substitute(subs) for p in loop.f]
        self.f = [_clean(sym.Polynomial(sum((float(L[j, i]) * fx[j] for j in range(4)), sym.Expression(0.0)),
                                        self.Z)) for i in range(4)]
        self.u = _clean(sym.Polynomial(loop.u.ToExpression().Substitute(subs), self.Z))

    def vdot(self, V: sym.Polynomial) -> sym.Polynomial:
        return sum((V.Differentiate(self.z[i]) * self.f[i] for i in range(4)), sym.Polynomial())


def _multiplier(prog, z, degree: int, homogeneous: bool):
    """SOS multiplier of ``degree`` (even); ``homogeneous``: no constant term (``λ(0) = 0``)."""
    half = degree // 2
    basis = [m for m in sym.MonomialBasis(sym.Variables(z), half)
             if not (homogeneous and m.total_degree() == 0)]
    poly, _ = prog.NewSosPolynomial(np.array(basis))
    return poly


class _Search:
    """The SOS programs (λ-step, V-step) in balanced coordinates."""

    def __init__(self, loop: PolynomialLoop, solver: str, multiplier_degree: int,
                 input_limit: Optional[float], margin: float):
        if solver not in SOLVERS:
            raise ConfigurationError(f"unknown SDP solver '{solver}': use one of {', '.join(SOLVERS)}")
        s = SOLVERS[solver]()
        if not s.available() or not s.enabled():
            raise ConfigurationError(f"SDP solver '{solver}' is not available in this Drake build")
        if multiplier_degree not in (2, 4):
            raise ConfigurationError(f"multiplier degree must be 2 or 4, got {multiplier_degree}")
        if input_limit is not None and not (np.isfinite(input_limit) and input_limit > 0):
            raise ConfigurationError(f"input limit must be positive, got {input_limit}")
        self.loop = loop
        self.solver = s
        self.solver_name = solver
        self.k = multiplier_degree
        self.limit = input_limit
        self.margin = margin
        self.z = np.array([sym.Variable(f"z{i}") for i in range(4)])
        self.solves = 0

    def _solve(self, prog):
        self.solves += 1
        return self.solver.Solve(prog)

    # λ-step: feasibility of (L) and (U) at a fixed level for V = zᵀz.
    def lyapunov_feasible(self, b: _Balanced, rho: float):
        z = self.z
        prog = MathematicalProgram()
        prog.AddIndeterminates(z)
        V = sym.Polynomial(_quadratic(z), b.Z)
        lam = _multiplier(prog, z, self.k, homogeneous=True)
        prog.AddSosConstraint(-b.vdot(V) - lam * (sym.Polynomial(rho) - V) - self.margin * V)
        r = self._solve(prog)
        return _clean(r.GetSolution(lam), 1e-9) if r.is_success() else None

    def input_feasible(self, b: _Balanced, rho: float):
        z = self.z
        prog = MathematicalProgram()
        prog.AddIndeterminates(z)
        V = sym.Polynomial(_quadratic(z), b.Z)
        sigmas = []
        for sign in (1.0, -1.0):
            sigma = _multiplier(prog, z, 2, homogeneous=False)
            prog.AddSosConstraint(sym.Polynomial(self.limit) - b.u * sign - sigma * (sym.Polynomial(rho) - V))
            sigmas.append(sigma)
        r = self._solve(prog)
        return [_clean(r.GetSolution(s), 1e-9) for s in sigmas] if r.is_success() else None

    def max_level(self, b: _Balanced, feasible, guess: float, rel_tol: float, cap: float = math.inf):
        """Largest ``ρ ≤ cap`` with ``feasible(b, ρ)`` (doubling, then bisection); ``(ρ, solution)``.

        Feasibility is monotone in ``ρ`` (a multiplier valid at ``ρ`` is valid below it,
        since ``λ (ρ − ρ')`` is SOS), so bisection is exact up to ``rel_tol``. When ``cap``
        is feasible it is returned (the level is then at least ``cap``).
        """
        if math.isfinite(cap):
            sol = feasible(b, cap)
            if sol is not None:
                return cap, sol
            guess = min(guess, 0.5 * cap)
        lo, sol_lo, hi = 0.0, None, guess
        for _ in range(40):
            sol = feasible(b, hi)
            if sol is None:
                break
            lo, sol_lo = hi, sol
            if hi >= cap:
                return lo, sol_lo
            hi = min(2.0 * hi, cap)
        else:
            raise ModelError("the level set is unbounded: the certificate search did not terminate")
        if sol_lo is None:
            for _ in range(40):  # shrink until feasible
                hi_fail = hi
                hi = hi / 4.0
                sol = feasible(b, hi)
                if sol is not None:
                    lo, sol_lo, hi = hi, sol, hi_fail
                    break
            else:
                return 0.0, None
        while hi - lo > rel_tol * lo:
            mid = 0.5 * (lo + hi)
            sol = feasible(b, mid)
            if sol is None:
                hi = mid
            else:
                lo, sol_lo = mid, sol
        return lo, sol_lo

    def v_step(self, b: _Balanced, lam, sigmas, bounds=None):
        """Best ``P_z`` with the multipliers fixed, region ``{zᵀ P_z z ≤ 1}``; ``(P_z, gain)``.

        In the previous balanced coordinates (previous region ``zᵀz ≤ 1``, so ``P_z = I``
        is feasible) minimise ``tr P_z`` (the sum of inverse squared semi-axes: it grows the
        short axes first). ``gain = det(P_z)^(−1/2)`` is the volume ratio. The validity box
        enters as ``[[b_i², c_iᵀ], [c_i, P_z]] ⪰ 0`` with ``x_i = c_iᵀ z`` (Schur complement of
        ``c_iᵀ P_z⁻¹ c_i ≤ b_i²``, the half-width of the set along ``x_i``).
        """
        z = self.z
        prog = MathematicalProgram()
        prog.AddIndeterminates(z)
        Pz = prog.NewSymmetricContinuousVariables(4, "P")
        V = sym.Polynomial(_quadratic(z, Pz), b.Z)
        zz = sym.Polynomial(_quadratic(z), b.Z)
        prog.AddSosConstraint(-b.vdot(V) - lam * (sym.Polynomial(1.0) - V) - self.margin * zz)
        if sigmas is not None:
            for sign, sigma in zip((1.0, -1.0), sigmas):
                prog.AddSosConstraint(sym.Polynomial(self.limit) - b.u * sign - sigma * (sym.Polynomial(1.0) - V))
        lower = np.empty((4, 4), dtype=object)
        for i in range(4):
            for j in range(4):
                lower[i, j] = sym.Expression(Pz[i, j]) - (1e-6 if i == j else 0.0)
        prog.AddPositiveSemidefiniteConstraint(lower)
        if bounds is not None:
            Tx = np.linalg.inv(b.L.T)  # x = Tx z
            for i, bi in enumerate(bounds):
                if np.isfinite(bi):
                    c = Tx[i]
                    M = np.empty((5, 5), dtype=object)
                    M[0, 0] = sym.Expression(bi * bi)
                    for j in range(4):
                        M[0, j + 1] = M[j + 1, 0] = sym.Expression(c[j])
                        for k in range(4):
                            M[j + 1, k + 1] = sym.Expression(Pz[j, k])
                    prog.AddPositiveSemidefiniteConstraint(M)
        prog.AddLinearCost(sum(Pz[i, i] for i in range(4)))
        r = self._solve(prog)
        if not r.is_success():
            return None, 1.0
        Pz_val = r.GetSolution(Pz)
        Pz_val = 0.5 * (Pz_val + Pz_val.T)
        w = np.linalg.eigvalsh(Pz_val)
        if w[0] <= 0:
            return None, 1.0
        return Pz_val, float(1.0 / np.sqrt(np.prod(w)))


def _scaled_multiplier(p: sym.Polynomial, z, scale: float) -> sym.Polynomial:
    """``p(√scale · z)``: a multiplier in coordinates rescaled by ``1/√scale``."""
    s = math.sqrt(scale)
    return sym.Polynomial(p.ToExpression().Substitute({zi: s * zi for zi in z}), sym.Variables(z))


def certify(loop: PolynomialLoop, *, solver: str = "clarabel", multiplier_degree: int = 2,
            iterations: int = 8, input_limit: Optional[float] = None, bounds=None,
            candidate: Optional[np.ndarray] = None,
            rel_tol: float = 5e-3, min_gain: float = 1.01, margin: float = 1e-6,
            backoff: float = 0.98) -> Certificate:
    """Largest certified sublevel set ``xᵀPx ≤ ρ`` of the polynomial loop (module docstring).

    Parameters
    ----------
    loop : PolynomialLoop
    solver : {"clarabel", "csdp", "scs"}
        SDP solver (bundled with Drake).
    multiplier_degree : {2, 4}
        Degree of the multiplier ``λ`` in (L).
    iterations : int
        V-steps of the alternation (0: only the first candidate's level).
    input_limit : float, optional
        ``u_max`` of constraint (U) (V); None leaves the input unconstrained.
    bounds : (4,) array_like, optional
        Validity box: the set is kept inside ``|x_i| ≤ b_i`` (``inf`` entries: no bound),
        e.g. from :func:`validity_box`; for fixed ``P`` the box allows
        ``ρ ≤ min_i b_i² / (P⁻¹)_ii``.
    candidate : (4, 4) array_like, optional
        First ``P`` (default: ``AᵀP + PA = −I``, Drake's choice).
    rel_tol : float
        Relative tolerance of the bisection on ``ρ``.
    min_gain : float
        Stop the alternation when a V-step grows the volume by less than this factor.
    margin : float
        ``ε`` of (L) in balanced coordinates.
    backoff : float
        The V-step starts from the multipliers at ``backoff · ρ`` (strictly feasible).

    Returns
    -------
    Certificate
    """
    if not (isinstance(iterations, (int, np.integer)) and iterations >= 0):
        raise ConfigurationError(f"iterations must be an integer >= 0, got {iterations}")
    start = time.perf_counter()
    eig = np.linalg.eigvals(loop.A)
    if not np.all(eig.real < 0):
        raise ModelError(f"the linearised closed loop is not Hurwitz (max Re λ = {eig.real.max():+.4g}): "
                         "no region of attraction to certify")
    search = _Search(loop, solver, multiplier_degree, input_limit, margin)
    bounds = np.full(4, np.inf) if bounds is None else np.asarray(bounds, float).reshape(4)
    if np.any(np.isnan(bounds)) or np.any(bounds <= 0):
        raise ConfigurationError(f"validity bounds must be positive, got {bounds.tolist()}")

    def box_level(P):
        diag = np.diag(np.linalg.inv(P))
        return float(np.min(bounds ** 2 / diag))

    P = RealContinuousLyapunovEquation(loop.A, np.eye(4)) if candidate is None else np.asarray(candidate, float)
    P = 0.5 * (P + P.T)
    history = []
    guess = 0.5 * sampled_level_bound(loop, P, input_limit, count=1000)["rho_bound"]
    if not (math.isfinite(guess) and guess > 0):
        guess = 1.0
    best = None
    for it in range(iterations + 1):
        b = _Balanced(loop, P, search.z)
        # Each search stops at the level another constraint already allows (cheaper).
        rho_b = box_level(P)
        rho_l, lam = search.max_level(b, search.lyapunov_feasible, guess, rel_tol, cap=rho_b)
        if input_limit is not None:
            rho_u, sig = search.max_level(b, search.input_feasible, guess, rel_tol, cap=min(rho_b, rho_l))
        else:
            rho_u, sig = math.inf, None
        rho = min(rho_l, rho_u, rho_b)
        if rho <= 0:
            raise ModelError(f"no certifiable level set for this candidate (solver {solver})")
        entry = {"iteration": it, "rho": rho, "volume": float(np.sqrt(rho ** 4 / np.linalg.det(P)))}
        history.append(entry)
        if best is None or entry["volume"] > best[2]["volume"]:
            best = (P.copy(), rho, entry)
        if it == iterations:
            break
        # V-step from strictly feasible multipliers at backoff·ρ.
        rho_k = backoff * rho
        lam = search.lyapunov_feasible(b, rho_k)
        sig = search.input_feasible(b, rho_k) if input_limit is not None else None
        if lam is None or (input_limit is not None and sig is None):
            break
        Pn = P / rho_k
        bn = _Balanced(loop, Pn, search.z)
        lam_n = _scaled_multiplier(lam, search.z, rho_k)
        # (U) scales by ρ_k: u_max ∓ u − σ(ρ_k − V) = u_max ∓ u − ρ_k σ(√ρ_k z)(1 − V_n).
        sig_n = None if sig is None else [_scaled_multiplier(s, search.z, rho_k) * rho_k for s in sig]
        Pz, beta = search.v_step(bn, lam_n, sig_n, bounds)
        entry["volume_gain"] = beta
        if Pz is None or beta < min_gain:
            break
        P_new = bn.L @ Pz @ bn.L.T
        P = 0.5 * (P_new + P_new.T)
        guess = 1.0
    P, rho, _ = best
    # The levels each constraint allows alone, for the report (uncapped searches).
    b = _Balanced(loop, P, search.z)
    rho_l, _ = search.max_level(b, search.lyapunov_feasible, rho, rel_tol)
    rho_u = search.max_level(b, search.input_feasible, rho, rel_tol)[0] if input_limit is not None else math.inf
    rho_b = box_level(P)
    limits = {"lyapunov": rho_l, "input": rho_u}
    diag = np.diag(np.linalg.inv(P))
    i_box = int(np.argmin(bounds ** 2 / diag))
    limits[f"box {loop.state_names[i_box]}"] = rho_b
    limited = min(limits, key=limits.get)
    return Certificate(P=P, rho=float(rho), solver=solver, seconds=time.perf_counter() - start,
                       history=history, multiplier_degree=multiplier_degree, input_limit=input_limit,
                       limited_by=limited, rho_lyapunov=float(rho_l), rho_input=float(rho_u),
                       state_names=loop.state_names, rho_box=float(rho_b), bounds=bounds)
