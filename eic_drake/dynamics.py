"""The dynamics model every controller uses (docs/conventions.md).

A :class:`DynamicsModel` gives, in *controller coordinates* ``q = [q_a; q_u]``
(partition order, after an optional constant coordinate change),

    D(q) q̈ + H(q, q̇) = B τ,   B = [I_n; 0],

its blocks ``D_aa, D_au, D_ua, D_uu, H_a, H_u``, and the map between the generalized
actuator force ``τ`` and the controller's input ``u`` (identity, or a DC motor's
voltage-to-torque map). Three kinds share the interface:

- :class:`MultibodyDynamics`: a ``MultibodyPlant`` built from the URDF, with its own
  context (never the simulated plant's); ``H = C q̇ − τ_g + b q̇`` with ``b`` the URDF
  joint damping (docs/drake-notes.md).
- :class:`NominalDynamics`: user functions ``D̄(q)``, ``H̄(q, q̇)`` (paper nominal models,
  :mod:`eic_drake.nominal`), checked against conditions C1–C2 when built (docs/gp.md).
- :class:`CorrectedDynamics`: any model plus a learned residual ``μ(x)``,
  ``H = H̄ + μ([q; q̇; q̈])`` (the seam for the GP model, docs/gp.md).

Coordinates (:mod:`eic_drake.coordinates`). Models are defined on the plant's generalized coordinates ``q_p``. A constant
coordinate change ``q_p = J q'`` (e.g. the leg's absolute link-3 angle, docs/findings.md) and the
partition ordering give ``q = T q_p`` with ``T = P J⁻¹``; then ``D = T⁻ᵀ D_p T⁻¹`` and
``H = T⁻ᵀ H_p`` (for ``J`` alone: ``D' = Jᵀ D J``, ``H' = Jᵀ H``). The change must keep
``B = [I; 0]``; this is checked.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Optional, Protocol

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import MultibodyForces

from .errors import ModelError
from .coordinates import Coordinates, absolute_angle_change  # noqa: F401  (re-exported: the coordinate changes live there)
from .robots import Partition, joint_damping, make_plant, partition_of


@dataclasses.dataclass(frozen=True)
class Blocks:
    """Partition blocks of ``D`` and ``H`` (controller coordinates).

    Attributes
    ----------
    Daa, Dau, Dua, Duu : ndarray
        ``D`` blocks, shapes (n, n), (n, m), (m, n), (m, m).
    Ha, Hu : ndarray
        ``H`` blocks, shapes (n,), (m,).
    """

    Daa: np.ndarray
    Dau: np.ndarray
    Dua: np.ndarray
    Duu: np.ndarray
    Ha: np.ndarray
    Hu: np.ndarray


@dataclasses.dataclass(frozen=True)
class ActuatorMap:
    """Generalized actuator force from the controller input, ``τ_a = g ⊙ u − c ⊙ q̇_a``.

    ``g`` is a gain per actuated coordinate and ``c`` a velocity term (a DC motor's
    back-EMF, docs/platforms.md#rotary-pendulum). The default (``g = 1``, ``c = 0``) means ``u`` is the force.

    Attributes
    ----------
    gain : (n,) ndarray
        ``g``, generalized force per unit of input.
    velocity_coefficient : (n,) ndarray
        ``c``, force per unit of actuated velocity (N m s/rad).
    unit : str
        Unit of ``u`` (``"N m"``, ``"N"``, ``"V"``).
    """

    gain: np.ndarray
    velocity_coefficient: np.ndarray
    unit: str = "N m"

    @staticmethod
    def identity(n: int, unit: str = "N m") -> "ActuatorMap":
        """``u`` is the generalized force: ``g = 1``, ``c = 0``.

        Parameters
        ----------
        n : int
            Actuated coordinates.
        unit : str
            Unit of ``u``.
        """
        return ActuatorMap(np.ones(n), np.zeros(n), unit)

    def force(self, u, qdot_a):
        """``τ_a`` for input ``u`` at actuated velocities ``qdot_a``.

        Parameters
        ----------
        u : (n,) array_like
            Input (the map's unit).
        qdot_a : (n,) array_like
            Actuated velocities.
        """
        return self.gain * np.asarray(u) - self.velocity_coefficient * np.asarray(qdot_a)

    def input(self, tau_a, qdot_a):
        """Inverse map: the input ``u`` that produces ``τ_a``.

        Parameters
        ----------
        tau_a : (n,) array_like
            Actuated generalized force.
        qdot_a : (n,) array_like
            Actuated velocities.
        """
        return (np.asarray(tau_a) + self.velocity_coefficient * np.asarray(qdot_a)) / self.gain


class ResidualModel(Protocol):
    """A learned correction of the bias vector, evaluated in plant coordinates.

    ``mean(x)`` takes ``x = [q_p; q̇_p; q̈_p]`` and returns the residual in plant
    coordinates (one entry per generalized coordinate).
    """

    def mean(self, x: np.ndarray) -> np.ndarray:  # pragma: no cover - protocol
        """The residual ``μ(x)`` (N,) in plant coordinates.

        Parameters
        ----------
        x : (3N,) ndarray
            ``[q_p; q̇_p; q̈_p]``.
        """
        ...


class DynamicsModel:
    """Base class: ``D(q) q̈ + H(q, q̇) = [I; 0] τ`` in controller coordinates.

    Subclasses implement :meth:`plant_dynamics` (plant coordinates); everything else
    (coordinate change, blocks, input map) is shared.

    Parameters
    ----------
    coordinates : Coordinates
        The map between plant and controller coordinates.
    actuator : ActuatorMap, optional
        Input map (default: ``u`` is the generalized force).
    name : str
        Label of the model (diagnostics, messages).
    """

    def __init__(self, coordinates: Coordinates, actuator: Optional[ActuatorMap] = None, name: str = "model"):
        self.coordinates = coordinates
        self.partition = coordinates.partition
        self.n = coordinates.n
        self.m = coordinates.m
        self.actuator = actuator if actuator is not None else ActuatorMap.identity(self.n)
        if len(self.actuator.gain) != self.n or np.any(~np.isfinite(self.actuator.gain)) \
                or np.any(self.actuator.gain == 0):
            raise ModelError("actuator map needs one finite non-zero gain per actuated coordinate")
        self.name = name

    #: Whether ``H`` depends on ``q̈`` (learned residuals); physical and nominal models don't.
    uses_acceleration = False

    # -- to implement -----------------------------------------------------------------
    def plant_dynamics(self, q_p, v_p, vdot_p=None):
        """``(D_p, H_p)`` in plant coordinates.

        Parameters
        ----------
        q_p, v_p : (N,) array_like
            Positions and velocities in plant coordinates (plant joint order).
        vdot_p : (N,) array_like, optional
            Accelerations (used only by models whose ``H`` depends on them).

        Returns
        -------
        D_p : (N, N) ndarray
        H_p : (N,) ndarray
        """
        raise NotImplementedError

    # -- shared -----------------------------------------------------------------------
    @property
    def coordinate_names(self):
        return self.coordinates.names

    def dynamics(self, q, v, vdot=None):
        """``(D, H)`` at controller coordinates ``q, q̇`` (``q̈`` only for learned residuals).

        Parameters
        ----------
        q, v : (N,) array_like
            Positions and velocities in controller coordinates.
        vdot : (N,) array_like, optional
            Accelerations (used only by models whose ``H`` depends on them, learned residuals).
        """
        c = self.coordinates
        vdot_p = None if (vdot is None or not self.uses_acceleration) else c.to_plant(vdot)
        D_p, H_p = self.plant_dynamics(c.to_plant(q), c.to_plant(v), vdot_p)
        return c.transform(D_p, H_p)

    def plant_generalized_force(self, q_p, v_p, vdot_p):
        """Inverse dynamics ``D_p q̈_p + H_p`` in plant coordinates.

        Parameters
        ----------
        q_p, v_p, vdot_p : (N,) array_like
            Positions, velocities and accelerations (plant joint order).
        """
        D_p, H_p = self.plant_dynamics(q_p, v_p, vdot_p)
        return D_p @ vdot_p + H_p

    def generalized_force(self, q, v, vdot):
        """Inverse dynamics ``D(q) q̈ + H(q, q̇)`` (controller coordinates).

        Parameters
        ----------
        q, v, vdot : (N,) array_like
            Positions, velocities and accelerations in controller coordinates.
        """
        c = self.coordinates
        return c.force_to_model(self.plant_generalized_force(c.to_plant(q), c.to_plant(v), c.to_plant(vdot)))

    def mass_matrix(self, q):
        """``D(q)``.

        Parameters
        ----------
        q : (N,) array_like
            Positions in controller coordinates.
        """
        q = np.asarray(q, float)
        return self.dynamics(q, np.zeros_like(q))[0]

    def bias(self, q, v, vdot=None):
        """``H(q, q̇) = C q̇ + G`` (+ damping, + learned residual).

        Parameters
        ----------
        q, v : (N,) array_like
            Positions and velocities in controller coordinates.
        vdot : (N,) array_like, optional
            Accelerations (used only by models whose ``H`` depends on them, learned residuals).
        """
        return self.dynamics(q, v, vdot)[1]

    def blocks(self, q, v, vdot=None) -> Blocks:
        """``D_aa, D_au, D_ua, D_uu, H_a, H_u`` at a state.

        Parameters
        ----------
        q, v : (N,) array_like
            Positions and velocities in controller coordinates.
        vdot : (N,) array_like, optional
            Accelerations (used only by models whose ``H`` depends on them, learned residuals).

        Returns
        -------
        Blocks
        """
        D, H = self.dynamics(q, v, vdot)
        n = self.n
        return Blocks(D[:n, :n], D[:n, n:], D[n:, :n], D[n:, n:], H[:n], H[n:])

    def input_from_force(self, tau_a, qdot_a):
        """Controller input ``u`` producing actuated generalized force ``τ_a``.

        Parameters
        ----------
        tau_a : (n,) array_like
            Actuated generalized force.
        qdot_a : (n,) array_like
            Actuated velocities.
        """
        return self.actuator.input(tau_a, qdot_a)

    def force_from_input(self, u, qdot_a):
        """Actuated generalized force ``τ_a`` produced by input ``u``.

        Parameters
        ----------
        u : (n,) array_like
            Input (the model's unit).
        qdot_a : (n,) array_like
            Actuated velocities.
        """
        return self.actuator.force(u, qdot_a)

    def with_actuator(self, actuator: ActuatorMap):
        """A copy of this model with another input map.

        Parameters
        ----------
        actuator : ActuatorMap
            The new input map.
        """
        clone = object.__new__(type(self))
        clone.__dict__.update(self.__dict__)
        clone.actuator = actuator
        return clone


class MultibodyDynamics(DynamicsModel):
    """Physical model from a ``MultibodyPlant`` with its own context.

    Parameters
    ----------
    robot : str, path or MultibodyPlant
        Shipped robot name, URDF path, or a finalized continuous plant (not shared with
        a simulator: this model owns a context of it).
    coordinate_change : (N, N) array_like, optional
        ``J`` in ``q_p = J q'``.
    coordinate_names : sequence of str, optional
        Names of the primed coordinates, plant joint order.
    actuator : ActuatorMap, optional
        Input map (default: ``u`` is the generalized force).
    extra_damping : (N,) array_like, optional
        Viscous coefficients added to the URDF damping (plant order), e.g. modelled friction.
    name : str
        Label of the model.
    """

    def __init__(self, robot, coordinate_change=None, coordinate_names=None,
                 actuator: Optional[ActuatorMap] = None, extra_damping=None, name: str = "physical"):
        plant = robot if isinstance(robot, MultibodyPlant) else make_plant(robot)
        if not plant.is_finalized():
            raise ModelError("the plant must be finalized")
        partition = partition_of(plant)
        if actuator is None:
            # generalized-force units of the actuated joints: N for prismatic, N m for revolute
            kinds = {plant.GetJointByName(nm).type_name() for nm in partition.actuated_names}
            unit = "N" if kinds == {"prismatic"} else "N m" if kinds == {"revolute"} else "N, N m"
            actuator = ActuatorMap.identity(partition.n, unit)
        super().__init__(Coordinates(partition, coordinate_change, coordinate_names), actuator, name)
        self.plant = plant
        self.context = plant.CreateDefaultContext()
        self.damping = joint_damping(plant)
        self._no_forces = MultibodyForces(plant)
        if extra_damping is not None:
            self.damping = self.damping + np.asarray(extra_damping, float)

    @property
    def plain(self) -> bool:
        """Whether this is the URDF's physics unchanged (no subclass overrides the evaluations).

        Lean control laws then evaluate the ``MultibodyPlant`` directly in their own plant
        context (docs/controllers.md#lean-control-laws).
        """
        cls = type(self)
        return cls.plant_dynamics is MultibodyDynamics.plant_dynamics and \
            cls.plant_generalized_force is MultibodyDynamics.plant_generalized_force and not self.uses_acceleration

    def plant_generalized_force(self, q_p, v_p, vdot_p):
        """``D q̈ + H`` by Drake's inverse dynamics (one O(N) pass instead of ``D`` and ``H``).

        Parameters
        ----------
        q_p, v_p, vdot_p : (N,) array_like
            Positions, velocities and accelerations (plant joint order).
        """
        plant, ctx = self.plant, self.context
        plant.SetPositions(ctx, q_p)
        plant.SetVelocities(ctx, v_p)
        return plant.CalcInverseDynamics(ctx, vdot_p, self._no_forces) \
            - plant.CalcGravityGeneralizedForces(ctx) + self.damping * v_p

    def plant_dynamics(self, q_p, v_p, vdot_p=None):
        plant, ctx = self.plant, self.context
        plant.SetPositions(ctx, q_p)
        plant.SetVelocities(ctx, v_p)
        D = plant.CalcMassMatrix(ctx)
        H = plant.CalcBiasTerm(ctx) - plant.CalcGravityGeneralizedForces(ctx) + self.damping * v_p
        return D, H


class NominalDynamics(DynamicsModel):
    """A user-given nominal model ``D̄(q) q̈ + H̄(q, q̇) = B u`` (docs/gp.md).

    ``D_fn(q_p)`` and ``H_fn(q_p, v_p)`` take and return plant-coordinate quantities (plant
    joint order); ``u`` is in the model's own units (``actuator``, identity by default: a
    nominal model in volts takes volts). Conditions C1 (``D̄`` symmetric positive definite,
    bounded) and C2 (``D̄_aa``, ``D̄_uu`` full rank) are checked at ``check_samples`` random
    states when the model is built.

    Parameters
    ----------
    partition : Partition
        The robot's partition (the model's joints).
    D_fn : callable
        ``D_fn(q_p) -> (N, N)``: ``D̄`` in plant coordinates.
    H_fn : callable
        ``H_fn(q_p, v_p) -> (N,)``: ``H̄`` in plant coordinates.
    coordinate_change : (N, N) array_like, optional
        ``J`` in ``q_p = J q'``.
    coordinate_names : sequence of str, optional
        Names of the primed coordinates, plant joint order.
    actuator : ActuatorMap, optional
        Input map (default identity).
    name : str
        Label of the model.
    check_samples : int
        Random states at which C1–C2 are checked.
    seed : int
        Seed of those states.
    """

    def __init__(self, partition: Partition, D_fn: Callable, H_fn: Callable, coordinate_change=None,
                 coordinate_names=None, actuator: Optional[ActuatorMap] = None, name: str = "nominal",
                 check_samples: int = 50, seed: int = 0):
        super().__init__(Coordinates(partition, coordinate_change, coordinate_names), actuator, name)
        self.D_fn = D_fn
        self.H_fn = H_fn
        self.check_conditions(check_samples, seed)

    def plant_dynamics(self, q_p, v_p, vdot_p=None):
        return np.asarray(self.D_fn(q_p), float), np.asarray(self.H_fn(q_p, v_p), float)

    def check_conditions(self, samples: int = 50, seed: int = 0, scale: float = np.pi):
        """Check C1–C2 at random states; raise :class:`ModelError` naming the failure.

        Parameters
        ----------
        samples : int
            Number of random states.
        seed : int
            Seed of the states.
        scale : float
            Positions and velocities are uniform in ``[−scale, scale]``.
        """
        rng = np.random.default_rng(seed)
        size = self.n + self.m
        for _ in range(samples):
            q = rng.uniform(-scale, scale, size)
            v = rng.uniform(-scale, scale, size)
            D_p = np.asarray(self.D_fn(q))
            H_p = np.asarray(self.H_fn(q, v))
            if D_p.shape != (size, size):
                raise ModelError(f"{self.name}: D̄(q) must be {size}x{size}, got {D_p.shape}")
            if H_p.shape != (size,):
                raise ModelError(f"{self.name}: H̄(q, q̇) must have {size} entries, got shape {H_p.shape}")
            if not (np.all(np.isfinite(D_p)) and np.all(np.isfinite(H_p))):
                raise ModelError(f"{self.name}: D̄ or H̄ is not finite at q = {np.round(q, 3).tolist()}")
            if not np.allclose(D_p, D_p.T, atol=1e-12 * max(1.0, np.abs(D_p).max())):
                raise ModelError(f"{self.name}: D̄ is not symmetric at q = {np.round(q, 3).tolist()} (C1)")
            D, _ = self.coordinates.transform(D_p, H_p)
            if np.linalg.eigvalsh(D)[0] <= 0:
                raise ModelError(f"{self.name}: D̄ is not positive definite at q = {np.round(q, 3).tolist()} (C1)")
            n = self.n
            for block, label in ((D[:n, :n], "D̄_aa"), (D[n:, n:], "D̄_uu")):
                if np.linalg.matrix_rank(block) < block.shape[0]:
                    raise ModelError(f"{self.name}: {label} is rank deficient (C2)")


class CorrectedDynamics(DynamicsModel):
    """``H = H_base + μ(x)``: a base model plus a learned residual (GP), ``x = [q; q̇; q̈]``.

    The residual is evaluated in plant coordinates. When ``q̈`` is not given, zeros are
    used (the BEM evaluates the residual at ``q̈ = [v_ext; 0]`` and passes it).

    Parameters
    ----------
    base : DynamicsModel
        The model corrected (its coordinates and input map are kept).
    residual : ResidualModel
        ``residual.mean([q_p; q̇_p; q̈_p])`` (e.g. :class:`~eic_drake.gp.regression.GpResidual`).
    name : str
        Label of the model.
    """

    uses_acceleration = True

    def __init__(self, base: DynamicsModel, residual: ResidualModel, name: str = "gp"):
        super().__init__(base.coordinates, base.actuator, name)
        self.base = base
        self.residual = residual

    def plant_dynamics(self, q_p, v_p, vdot_p=None):
        D_p, H_p = self.base.plant_dynamics(q_p, v_p, vdot_p)
        a_p = np.zeros_like(q_p) if vdot_p is None else vdot_p
        mu = np.asarray(self.residual.mean(np.concatenate([q_p, v_p, a_p])), float)
        return D_p, H_p + mu
