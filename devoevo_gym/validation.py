"""Physical validation of the engine on the starfish, for any solver.

Three checks, over the morphology range users reach:

* **rest**: a zero-amplitude gait (the robot feels only its motor noise, or
  nothing) stays where it settled; its kinetic energy, rigid-spring strain and
  travel are measured.
* **energy**: a passive drop without noise never gains mechanical energy
  (kinetic + gravitational above the floor + elastic, with the stiffness the
  solver holds each spring at).
* **convergence**: random gaits give the same distribution of fitness as a
  reference of the same engine at a smaller step and more sweeps.

The tests run small versions of these; ``python -m devoevo_gym.benchmarks.physics`` runs
them whole and prints the README's tables.
"""

from __future__ import annotations

import numpy as np

from devoevo_gym.robots.starfish import make_world, run_gaits
from devoevo_gym.morphology import Morphology
from devoevo_gym.physics import Solver
from devoevo_gym.robots import starfish as sf

#: the reference a solver is compared with: dt/4 with 20 sweeps, and one a step finer
REFERENCE = Solver(substeps=4, iterations=20, relax_iterations=0)
FINER_REFERENCE = Solver(substeps=8, iterations=10, relax_iterations=0)
#: the voxel robot's, a step finer: at dt/4 its random gaits' upper tail is 11-27 % off dt/8's
#: (100 gaits), while dt/8 and dt/16 agree within 4 % (200 gaits, Spearman 0.82-0.95)
VOXEL_REFERENCE = FINER_REFERENCE
VOXEL_FINER_REFERENCE = Solver(substeps=16, iterations=10, relax_iterations=0)


def muscle_model(start: float) -> Morphology:
    """The developmental muscle model at size ``start``: stiffness s^2, mass s^3."""
    return Morphology(size=start, stiffness=start ** 2, mass=start ** 3)


#: morphologies of the rest and energy checks (each coefficient alone, the
#: muscle model's starts; "muscle 0.25" is mass 1/64, outside the supported range)
GRID = {
    "adult": Morphology(),
    "mass 1/16": Morphology(mass=1 / 16), "mass 1/8": Morphology(mass=1 / 8),
    "mass 1/4": Morphology(mass=1 / 4), "mass 16": Morphology(mass=16),
    "stiffness 1/16": Morphology(stiffness=1 / 16), "stiffness 4": Morphology(stiffness=4),
    "stiffness 16": Morphology(stiffness=16),
    "muscle 0.5": muscle_model(0.5), "muscle 2": muscle_model(2.0),
    "gravity 1/16": Morphology(gravity=1 / 16), "gravity 16": Morphology(gravity=16),
    "size 0.25": Morphology(size=0.25), "size 2": Morphology(size=2.0),
    "mass 1/64": Morphology(mass=1 / 64), "muscle 0.25": muscle_model(0.25),
}

#: grid entries outside the range the default solver is validated for (mass 1/64:
#: the envs warn below mass 1/16; see robots.starfish.VALIDATED_RANGE)
UNSUPPORTED = ("mass 1/64", "muscle 0.25")

#: morphologies of the convergence check
CONVERGENCE = {"adult": Morphology(), "muscle 0.5": muscle_model(0.5), "mass 1/8": Morphology(mass=1 / 8),
               "stiffness 4": Morphology(stiffness=4)}


def rest(solver, morphologies, seeds=(0,), noise: bool = False, seconds: float = sf.EPISODE_TIME,
         sample_every: int = 20) -> dict:
    """Zero-amplitude gaits of every morphology (times every seed), from the drop to ``seconds``.

    :returns: arrays (n_morphologies, n_seeds): ``distance`` (m, from the end
        of settling), ``turns``, ``kinetic`` (J, at the end), ``strain`` (worst
        rigid-spring strain after settling), ``energy_rise`` (largest
        mechanical energy above the initial one, as a fraction of it) and
        ``energy`` (n_samples, n_morphologies, n_seeds) with its ``times``.
    """
    morphologies = [Morphology.coerce(m) for m in morphologies]
    lanes = [m for m in morphologies for _ in seeds]
    keys = np.array([1000 + s for _ in morphologies for s in seeds], dtype=np.uint64)
    n = len(lanes)
    world = make_world(lanes, keys, noise_std=sf.MOTOR_NOISE_STD if noise else 0.0, solver=solver)
    steps = round(seconds / sf.DT)
    stops = sorted(set(range(sample_every, steps + 1, sample_every)) | {sf.SETTLE_STEPS, steps})
    e0 = world.energy()["total"]
    times, energy = [0.0], [e0]
    strain = np.zeros(n)
    x0 = angle0 = settled_pos = settled_vel = None
    for stop in stops:
        world.run(stop - world.step)
        energy.append(world.energy()["total"])
        times.append(world.time)
        if stop == sf.SETTLE_STEPS:
            x0, angle0 = world.centre()[0, :n].copy(), world.track_angle[:n].copy()
            settled_pos, settled_vel = world.pos[..., :n].copy(), world.vel[..., :n].astype(np.float64)
        elif x0 is not None:
            rigid = world.spring_lengths()[sf.RIGID] / world.rest[sf.RIGID, :n] - 1.0
            strain = np.maximum(strain, np.abs(rigid).max(axis=0))
    energy = np.array(energy)
    shape = (len(morphologies), len(seeds))
    finite = world.finite()
    return {
        "distance": np.where(finite, world.centre()[0, :n] - x0, np.inf).reshape(shape),
        "turns": np.where(finite, (world.track_angle[:n] - angle0) / (2 * np.pi), np.inf).reshape(shape),
        "kinetic": np.where(finite, world.energy()["kinetic"], np.inf).reshape(shape),
        "strain": np.where(finite, strain, np.inf).reshape(shape),
        "energy_rise": np.where(finite, (np.nanmax(energy, axis=0) - e0) / np.abs(e0), np.inf).reshape(shape),
        "energy": energy.reshape((len(times),) + shape), "times": np.array(times),
        "settled_pos": settled_pos, "settled_vel": settled_vel,
    }


def strain_from(solver, morphologies, settled_pos, settled_vel, seconds: float = sf.EPISODE_TIME,
                sample_every: int = 20) -> np.ndarray:
    """Worst rigid-spring strain of zero-amplitude gaits (no noise) simulated by ``solver`` from
    a settled state (``rest(...)["settled_pos"/"settled_vel"]``, one lane per morphology).

    Which pose a robot settles into can depend on the solver (at stiffness 4 the default
    settles with a rigid link at 1.5 % strain, a pose the references hold too): a solver's
    strain is compared with a reference's from the same state, not from another pose.
    """
    morphologies = [Morphology.coerce(m) for m in morphologies]
    n = len(morphologies)
    world = make_world(morphologies, np.arange(n, dtype=np.uint64), noise_std=0.0, solver=solver)
    world.pos[..., :n] = settled_pos
    world.vel[..., :n] = settled_vel
    world.step = sf.SETTLE_STEPS
    strain = np.zeros(n)
    for stop in range(sf.SETTLE_STEPS + sample_every, round(seconds / sf.DT) + 1, sample_every):
        world.run(stop - world.step)
        rigid = world.spring_lengths()[sf.RIGID] / world.rest[sf.RIGID, :n] - 1.0
        strain = np.maximum(strain, np.abs(rigid).max(axis=0))
    return np.where(world.finite()[:n], strain, np.inf)


def random_gaits(solver, morphology, n: int, seed: int = 0) -> dict:
    """Fitness, revolutions and rolling of ``n`` random gaits (uniform genotypes, motor noise on)."""
    rng = np.random.default_rng(seed)
    genotypes = rng.random((n, sf.N_GENES))
    keys = rng.integers(0, 2 ** 63, n)
    return run_gaits(make_world([morphology] * n, keys, solver=solver), genotypes)


#: voxel morphologies of the convergence check (Kriegman's adult and the devo-evo starts)
VOXEL_CONVERGENCE = {"adult": Morphology(), "mass 0.25": Morphology(mass=0.25), "mass 0.1": Morphology(mass=0.1)}


def random_voxel_genotypes(encoding: str, n: int, seed: int = 0) -> np.ndarray:
    """The ``n`` random normalised voxel genotypes of the voxel robot's convergence checks."""
    from devoevo_gym.robots import voxel as vx

    return np.random.default_rng(seed).random((n, vx.n_genes(encoding)))


def random_voxel_gaits(solver, morphology, encoding: str, n: int, seed: int = 0) -> dict:
    """Distance (body lengths), revolutions and rolling of ``n`` random voxel genotypes."""
    from devoevo_gym.robots.voxel import make_world as voxel_world, run_voxel_gaits
    from devoevo_gym.robots import voxel as vx

    genes = vx.decode(random_voxel_genotypes(encoding, n, seed), encoding)
    return run_voxel_gaits(voxel_world([morphology] * n, genes["size_start"], solver), genes)


#: the Voxelyze port's references: the same model at half and a quarter of Voxelyze's step
VOXELYZE_STEP_FACTORS = {"reference": 0.5, "finer reference": 0.25}


def random_voxelyze_gaits(morphology, encoding: str, n: int, seed: int = 0, dt_factor: float = 1.0) -> dict:
    """:func:`random_voxel_gaits`' genotypes on the Voxelyze port (``model="voxelyze"``), its step
    ``dt_factor`` times Voxelyze's own (DtFrac 0.35 of the stable step)."""
    from devoevo_gym.physics import voxelyze
    from devoevo_gym.robots import voxel as vx

    genes = vx.decode(random_voxel_genotypes(encoding, n, seed), encoding)
    order = voxelyze.from_lattice_order
    params = vx.voxelyze_params(morphology)
    final = ({} if encoding == "evo" else
             dict(final_sizes=order(genes["size_end"]).T, final_phases=order(genes["phase_end"]).T))
    out = voxelyze.run_evo_gaits(order(genes["size_start"]).T, order(genes["phase_start"]).T, params=params,
                                 dt=params.dt() * dt_factor, **final)
    return {"fitness": out["fitness"], "revolutions": out["revolutions"], "rolled": out["rolled"]}


def compare(fitness, reference, rolled, reference_rolled) -> dict:
    """Distribution agreement of two sets of per-gait fitness (same gaits, same order)."""
    from scipy import stats

    p90, p90_ref = np.percentile(fitness, 90), np.percentile(reference, 90)
    return {
        "ks_p": float(stats.ks_2samp(fitness, reference).pvalue),
        "p90": float(p90), "p90_reference": float(p90_ref),
        "p90_error": float(abs(p90 - p90_ref) / max(abs(p90_ref), 1e-9)),
        "rolling": float(np.mean(rolled)), "rolling_reference": float(np.mean(reference_rolled)),
        "spearman": float(stats.spearmanr(fitness, reference)[0]),
        "median": float(np.median(fitness)), "median_reference": float(np.median(reference)),
    }


def convergence_passes(row: dict, reference_agreement: float) -> bool:
    """The issue's criteria: KS p > 0.05, 90th percentile within 10 %, rolling
    within 3 points, and Spearman >= 0.8 or within 0.05 of the references'
    agreement with each other (where the dynamics are chaotic)."""
    return (row["ks_p"] > 0.05 and row["p90_error"] <= 0.10
            and abs(row["rolling"] - row["rolling_reference"]) <= 0.03 + 1e-9   # (10 - 4) / 200 is 0.030000000000000002
            and row["spearman"] >= min(0.8, reference_agreement - 0.05))
