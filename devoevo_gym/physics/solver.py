"""Solver settings: how many substeps and sweeps a control step takes, by name.

``Solver.named("paper")`` is the literal setting of Benureau & Tani's engine
(one 5 ms step of 5 warm-started Gauss-Seidel sweeps).  It creates energy in
light and very stiff robots: a rigid spring of 500 kN/m between two 1/8 kg
particles oscillates at ~2 800 rad/s, 14 radians a step, where Gauss-Seidel
does not converge and its position bias pumps energy into the robot.  The
default, ``"converged"``, solves the control step (the paper's dt stays the
step of control and motor noise) in 4 substeps of 2 sweeps and holds springs
stiffer than a substep resolves at the highest frequency it does;
``python -m benchmarks.physics`` measures both over the morphology range.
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
    :param max_omega_h: springs whose natural frequency exceeds this many
        radians per substep are held at that frequency (their stiffness
        lowered to what the substep resolves); ``inf`` = never.
    :param precision: ``"float64"`` or ``"float32"``: of velocities, impulses
        and the springs' coefficients (positions are always float64).
    :param name: the preset's name, if it is one.
    """

    substeps: int = 1
    iterations: int = 5
    relax_iterations: int = 0
    max_omega_h: float = math.inf
    precision: str = "float64"
    name: str | None = None

    def __post_init__(self):
        for key, low in (("substeps", 1), ("iterations", 1), ("relax_iterations", 0)):
            value = getattr(self, key)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < low:
                raise ValueError(f"Solver.{key} must be an integer >= {low}, got {value!r}")
        if not (isinstance(self.max_omega_h, (int, float)) and self.max_omega_h > 0):   # NaN fails too
            raise ValueError(f"Solver.max_omega_h must be a number > 0 (radians a substep), got {self.max_omega_h!r}")
        if self.precision not in PRECISIONS:
            raise ValueError(f"Solver.precision must be one of {PRECISIONS}, got {self.precision!r}")

    @property
    def sweeps(self) -> int:
        """Sweeps over the springs per control step (a cost unit)."""
        return self.substeps * (1 + self.iterations + self.relax_iterations)

    @property
    def settings(self) -> str:
        """``"substeps=..,iterations=..,relax=..[,cap=..][,precision=float32]"``, spelled out even
        for a preset (the defaults, no cap and float64, are left out)."""
        spec = f"substeps={self.substeps},iterations={self.iterations},relax={self.relax_iterations}"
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
                             f"'substeps=N,iterations=N,relax=N,cap=X,precision=float32|float64'") from None

    @classmethod
    def parse(cls, spec) -> "Solver":
        """A ``Solver``, a preset name, or ``"substeps=4,iterations=2,relax=0,cap=2,precision=float32"``."""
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
                "cap": "max_omega_h"}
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
                raise ValueError(f"cannot read solver {spec!r}: expected 'substeps=N,iterations=N,relax=N,cap=X,"
                                 f"precision=float32|float64' (any of them; N non-negative integers)")
            values[keys[key]] = int(value)
        solver = cls(**values)
        for preset in SOLVERS.values():       # a spelled-out preset gets its name
            if dataclasses.replace(preset, name=None) == solver:
                return preset
        return solver


SOLVERS = {
    # the authors' engine is double precision
    "paper": Solver(substeps=1, iterations=5, relax_iterations=0, name="paper"),
    # chosen by measurement (python -m benchmarks.physics; README "Physics"): 4 substeps of 2
    # sweeps resolve every spring of the supported range but the rigid links of light robots,
    # which the cap holds at 2 radians a substep (still >= 4x as stiff as their muscles); float32
    # halves the bytes the sweeps move, and passes the same validation against float64 references
    "converged": Solver(substeps=4, iterations=2, relax_iterations=0, max_omega_h=2.0, precision="float32",
                        name="converged"),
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
