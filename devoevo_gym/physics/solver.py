"""Solver settings: how many substeps and sweeps a control step takes, by name.

``Solver.named("paper")`` is the literal setting of Benureau & Tani's engine
(one 5 ms step of 5 warm-started Gauss-Seidel sweeps).  It creates energy in
light and very stiff robots: a rigid spring of 500 kN/m between two 1/8 kg
particles oscillates at ~2 800 rad/s, 14 radians a step, where Gauss-Seidel
does not converge and its position bias pumps energy into the robot.  The
default, ``"converged"``, solves the control step (the paper's dt stays the
step of control and motor noise) in 4 substeps of 2 sweeps, and in more
substeps (up to 16) for robots whose stiffest spring a substep of dt/4 does
not resolve: the rigid links of light robots.  Softening those links instead
(holding them at the frequency dt/4 resolves) was stable but let motor noise
shake light robots 2.5-5x further than converged physics does.
``python -m devoevo_gym.benchmarks.physics`` measures both solvers over the morphology range.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

PRECISIONS = ("float64", "float32")

@dataclass(frozen=True)
class Solver:
    """How the engine solves a control step.

    :param substeps: solver substeps per control step (h = dt / substeps).
    :param iterations: Gauss-Seidel sweeps per substep, with the springs' bias.
    :param relax_iterations: sweeps after each substep's position update in
        which rigid links are pure velocity constraints (Box2D v3's relax).
    :param max_omega_h: the highest natural frequency a substep resolves, in
        radians per substep.  A robot with a stiffer spring takes more substeps
        (up to ``max_substeps``); springs still stiffer than that are held at
        this frequency (their stiffness lowered to what the substep resolves).
        ``inf`` = neither.
    :param max_substeps: most substeps a control step may take to resolve a
        robot's springs (default: ``substeps``, a fixed count).  The count is
        chosen per robot (lane), from its morphology, so a robot's trajectory
        does not depend on the batch it is simulated in.
    :param precision: ``"float64"`` or ``"float32"``: of velocities, impulses
        and the springs' coefficients (positions are always float64).
    :param name: the preset's name, if it is one.
    """

    substeps: int = 1
    iterations: int = 5
    relax_iterations: int = 0
    max_omega_h: float = math.inf
    precision: str = "float64"
    max_substeps: int | None = None
    name: str | None = None

    def __post_init__(self):
        if self.max_substeps is None:
            object.__setattr__(self, "max_substeps", self.substeps)   # a fixed count
        for key, low in (("substeps", 1), ("iterations", 1), ("relax_iterations", 0)):
            self._check_count(key, low)
        self._check_count("max_substeps", self.substeps)
        if not (isinstance(self.max_omega_h, (int, float)) and self.max_omega_h > 0):   # NaN fails too
            raise ValueError(f"Solver.max_omega_h must be a number > 0 (radians a substep), got {self.max_omega_h!r}")
        if self.precision not in PRECISIONS:
            raise ValueError(f"Solver.precision must be one of {PRECISIONS}, got {self.precision!r}")

    def _check_count(self, key, low):
        value = getattr(self, key)
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < low:
            raise ValueError(f"Solver.{key} must be an integer >= {low}, got {value!r}")

    @property
    def sweeps(self) -> int:
        """Sweeps over the springs per control step (a cost unit), at the fewest substeps."""
        return self.substeps * (1 + self.iterations + self.relax_iterations)

    def substeps_for(self, omega_dt) -> np.ndarray:
        """Substeps of robots whose stiffest spring turns ``omega_dt`` radians a control step:
        the fewest that resolve it (``max_omega_h`` a substep), within [substeps, max_substeps]."""
        omega_dt = np.asarray(omega_dt, dtype=np.float64)
        if math.isinf(self.max_omega_h) or self.max_substeps == self.substeps:
            return np.full(omega_dt.shape, self.substeps, dtype=np.int64)
        # the tolerance keeps a spring exactly at the limit (omega_dt / cap an integer) at that count
        needed = np.ceil(omega_dt / self.max_omega_h * (1 - 1e-9)).astype(np.int64)
        return np.clip(needed, self.substeps, self.max_substeps)

    @property
    def settings(self) -> str:
        """``"substeps=..,iterations=..,relax=..[,max_substeps=..][,cap=..][,precision=float32]"``,
        spelled out even for a preset (the defaults, fixed substeps, no cap and float64, are left out)."""
        spec = f"substeps={self.substeps},iterations={self.iterations},relax={self.relax_iterations}"
        if self.max_substeps != self.substeps:
            spec += f",max_substeps={self.max_substeps}"
        if not math.isinf(self.max_omega_h):
            spec += f",cap={self.max_omega_h:g}"
        return spec if self.precision == "float64" else f"{spec},precision={self.precision}"

    @property
    def spec(self) -> str:
        """The preset's name, or its :attr:`settings`; :meth:`parse` reads both."""
        return self.name if self.name is not None else self.settings

    @classmethod
    def named(cls, name: str) -> "Solver":
        try:
            return SOLVERS[name]
        except KeyError:
            raise ValueError(f"unknown solver {name!r}; use one of {sorted(SOLVERS)} or "
                             f"'substeps=N,iterations=N,relax=N,max_substeps=N,cap=X,precision=float32|float64'"
                             ) from None

    @classmethod
    def parse(cls, spec) -> "Solver":
        """A ``Solver``, a preset name, or
        ``"substeps=4,iterations=2,relax=0,max_substeps=16,cap=2,precision=float32"``."""
        if isinstance(spec, Solver):
            return spec
        if spec is None:
            return SOLVERS[DEFAULT_SOLVER]
        if not isinstance(spec, str):
            raise ValueError(f"a solver is a name ({sorted(SOLVERS)}) or a Solver, got {spec!r}")
        spec = spec.strip()
        if "=" not in spec:
            return cls.named(spec)
        keys = {"substeps": "substeps", "iterations": "iterations", "relax": "relax_iterations",
                "max_substeps": "max_substeps"}
        values = {}
        for part in spec.split(","):
            key, _, value = part.partition("=")
            key = key.strip()
            if key == "cap":
                try:
                    values["max_omega_h"] = float(value)
                except ValueError:
                    raise ValueError(f"cannot read solver {spec!r}: cap must be a number (radians a substep)") from None
                continue
            if key == "precision":
                if value.strip() not in PRECISIONS:
                    raise ValueError(f"cannot read solver {spec!r}: precision must be one of {PRECISIONS}")
                values["precision"] = value.strip()
                continue
            if key not in keys or not value.strip().isdigit():
                raise ValueError(f"cannot read solver {spec!r}: expected 'substeps=N,iterations=N,relax=N,"
                                 f"max_substeps=N,cap=X,precision=float32|float64' (any of them; N non-negative "
                                 f"integers)")
            values[keys[key]] = int(value)
        solver = cls(**values)
        for preset in SOLVERS.values():       # a spelled-out preset gets its name
            if dataclasses.replace(preset, name=None) == solver:
                return preset
        return solver


SOLVERS = {
    # the authors' engine is double precision
    "paper": Solver(substeps=1, iterations=5, relax_iterations=0, name="paper"),
    # chosen by measurement (python -m devoevo_gym.benchmarks.physics; docs/physics.md): 4 substeps of 2
    # sweeps resolve every spring of the supported range but the rigid links of light robots,
    # which take up to 16 substeps of 2 radians (mass 1/8: 8; beyond 16, at mass 1/64, the cap
    # holds them at 2 radians a substep); float32 halves the bytes the sweeps move, and passes
    # the same validation against float64 references
    "converged": Solver(substeps=4, iterations=2, relax_iterations=0, max_omega_h=2.0, precision="float32",
                        max_substeps=16, name="converged"),
}
DEFAULT_SOLVER = "converged"


def soft_constraint(stiffness, damping_ratio, inv_mass_a, inv_mass_b, h):
    """Catto's soft-constraint coefficients of springs over a (sub)step ``h`` (arrays broadcast).

    :returns: (gamma, soft_mass, bias_coef, link_mass) with gamma = 1/(h (c + h k)),
        soft_mass = 1/(W + gamma), bias_coef = h k gamma and link_mass = 1/W.
    """
    w = inv_mass_a + inv_mass_b
    reduced_mass = 1.0 / w
    damping = 2.0 * reduced_mass * damping_ratio * np.sqrt(stiffness / reduced_mass)
    gamma = 1.0 / (h * (damping + h * stiffness))
    return gamma, 1.0 / (w + gamma), h * stiffness * gamma, reduced_mass


__all__ = ["Solver", "SOLVERS", "DEFAULT_SOLVER", "soft_constraint"]
