"""Physics validation of the solvers: rest, energy and convergence over the morphology range.

    python -m devoevo_gym.benchmarks.physics                      # the default solver and "paper"
    python -m devoevo_gym.benchmarks.physics --gaits 200 --out docs/physics
    python -m devoevo_gym.benchmarks.physics --solver substeps=3,iterations=1,relax=1,cap=2

Prints, for each solver, the rest table (zero-amplitude gaits, without and
with motor noise), the energy table (a passive drop) and the convergence table
(random gaits against the reference at dt/8 with 10 sweeps, with the dt/4,
20-sweep one's agreement as the bar where the dynamics are chaotic; with
``--voxel-gaits``, the voxel robot's against its dt/16 and dt/8 references),
and writes the energy-vs-time figure of mass 1/8.  The
criteria are those of :mod:`devoevo_gym.validation`.  Reference results are
cached because they cost 14-28x the default solver, keyed by their solver
and by a fingerprint of what the engine computes with it (a change of the
numerics recomputes them, so checkouts and installs can share one cache);
the solvers under test always run.  The cache is a per-user folder
(:func:`default_cache`; ``--cache DIR`` for another, ``--no-cache`` for none),
never the package's own.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import os
import sys
import time
import zipfile
from pathlib import Path

import numpy as np

from devoevo_gym import validation as v
from devoevo_gym.morphology import Morphology
from devoevo_gym.physics import DEFAULT_SOLVER, Solver

NOISE_SEEDS = tuple(range(8))

PROG = "python -m devoevo_gym.benchmarks.physics"


def default_cache() -> Path:
    """Where the reference results are cached: ``$DEVOEVO_CACHE_DIR/physics`` if that is set,
    else ``$XDG_CACHE_HOME/devoevo-gym/physics`` (``~/.cache/devoevo-gym/physics``)."""
    if os.environ.get("DEVOEVO_CACHE_DIR"):
        return Path(os.environ["DEVOEVO_CACHE_DIR"]).expanduser() / "physics"
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache").expanduser()
    return base / "devoevo-gym" / "physics"


@functools.cache
def engine_fingerprint(solver: Solver, robot: str = "starfish") -> str:
    """A hash of what the engine computes with ``solver``: three starfish gaits with motor noise
    (``run_gaits(steps=400)``, which runs through the settling, to step 1885, and stops there),
    400 steps of two voxel robots settling, or (``robot="voxelyze"``) 2 500 steps of the
    Voxelyze port, which has no solver setting.

    Cached results are keyed by it: a change of the engine's numerics recomputes them, a
    change that keeps every bit (a refactor, a faster kernel) does not.
    """
    rng = np.random.default_rng(0)
    if robot == "voxelyze":             # the port ignores the solver: 2 500 of its steps, actuation included
        from devoevo_gym.physics import voxelyze

        world = voxelyze.VoxelyzeWorld(voxelyze.kriegman_cells(), n_lanes=2, sizes=0.25 + 1.5 * rng.random((48, 2)),
                                       phases=rng.random((48, 2)))
        world.run(2500)
        return hashlib.sha1(world.pos.tobytes() + world.quat.tobytes()).hexdigest()[:12]
    if robot == "voxel":
        from devoevo_gym.robots.voxel import make_world as voxel_world
        from devoevo_gym.robots import voxel as vx

        genes = vx.decode(rng.random((2, vx.n_genes("evo"))))
        world = voxel_world([Morphology()] * 2, genes["size_start"], solver)
        world.run(400)
    else:
        from devoevo_gym.robots.starfish import make_world, run_gaits
        from devoevo_gym.robots import starfish as sf

        morphologies = [Morphology(), Morphology(mass=0.125), Morphology(stiffness=4)]
        world = make_world(morphologies, rng.integers(0, 2**63, 3), solver=solver)
        run_gaits(world, rng.random((3, sf.N_GENES)), steps=400)
    return hashlib.sha1(world.pos.tobytes() + world.vel.tobytes()).hexdigest()[:12]


def _key(kind: str, solver: Solver, *parts, robot: str = "starfish") -> str:
    """The cache key of ``solver``'s results of one kind: its settings and what the engine computes with them."""
    return ":".join(map(str, (kind, solver.spec, engine_fingerprint(solver, robot), *parts)))


def _cached(cache: Path | None, key: str, compute):
    """``compute()``'s arrays, from ``cache`` if they are there; written there atomically
    (a folder that cannot be written, or an unreadable file, only costs the computation)."""
    if cache is None:
        return compute()
    path = cache / (hashlib.sha1(key.encode()).hexdigest()[:16] + ".npz")
    if path.exists():
        try:
            with np.load(path) as data:
                return {k: data[k] for k in data.files}
        except (OSError, ValueError, zipfile.BadZipFile) as exc:
            print(f"(cache file {path} unreadable, recomputing: {exc})", file=sys.stderr)
    result = compute()
    try:
        cache.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        with open(tmp, "wb") as f:
            np.savez(f, **{k: np.asarray(x) for k, x in result.items()})
        os.replace(tmp, path)
    except OSError as exc:
        print(f"(cannot cache in {cache}: {exc}; give --cache DIR or --no-cache)", file=sys.stderr)
    return result


def rest_table(solver: Solver, reference: dict, noisy_reference: dict) -> tuple[list[str], bool]:
    """Markdown rows of the rest and energy checks for one solver, and whether the supported range passes."""
    quiet = v.rest(solver, v.GRID.values())
    # the reference's strain from the pose this solver settled into (the pose can differ)
    strain_ref = v.strain_from(v.REFERENCE, v.GRID.values(), quiet["settled_pos"], quiet["settled_vel"])
    noisy = v.rest(solver, v.GRID.values(), seeds=NOISE_SEEDS, noise=True)
    wander = np.abs(noisy["distance"]).max(axis=1)
    turns = np.abs(noisy["turns"]).max(axis=1)
    wander_ref = np.abs(noisy_reference["distance"]).max(axis=1)
    turns_ref = np.abs(noisy_reference["turns"]).max(axis=1)
    rows, ok = [], True
    for i, name in enumerate(v.GRID):
        supported = name not in v.UNSUPPORTED
        checks = {
            "distance": abs(quiet["distance"][i, 0]) < 0.1,
            # the adult's upward tentacles swing for minutes: compare with the reference's swing
            # (itself not converged: 182 J at dt/4, 240 J at dt/8 for the adult)
            "kinetic": quiet["kinetic"][i, 0] < max(1.0, 1.5 * reference["kinetic"][i, 0]),
            "energy": quiet["energy_rise"][i, 0] <= 0.01,
            "strain": quiet["strain"][i, 0] <= strain_ref[i] + 0.01,
            # the noise moves light and stiff robots for real: 5 m and 0.05 turns, or twice the reference's
            "noise": wander[i] <= max(5.0, 2 * wander_ref[i]) and turns[i] < max(0.05, 2 * turns_ref[i]),
        }
        passed = all(checks.values())
        ok &= passed or not supported
        rows.append(
            f"| {name}{'' if supported else ' (outside the range)'} | {quiet['distance'][i, 0]:+.3f} | "
            f"{quiet['kinetic'][i, 0]:.3g} ({reference['kinetic'][i, 0]:.3g}) | "
            f"{100 * quiet['energy_rise'][i, 0]:.2g} | "
            f"{100 * quiet['strain'][i, 0]:.2f} ({100 * strain_ref[i]:.2f}; {100 * reference['strain'][i, 0]:.2f}) | "
            f"{wander[i]:.2f} ({wander_ref[i]:.2f}) | {turns[i]:.3f} ({turns_ref[i]:.3f}) | "
            f"{'pass' if passed else 'FAIL: ' + ', '.join(k for k, good in checks.items() if not good)} |")
    return rows, ok


def _convergence_row(label: str, result: dict, reference: dict, coarse: dict) -> tuple[str, bool]:
    """One markdown row: ``result``'s random gaits against ``reference``'s, with the
    agreement of ``coarse`` (the other reference) as the bar where the dynamics are chaotic."""
    agreement = v.compare(coarse["fitness"], reference["fitness"], coarse["rolled"], reference["rolled"])["spearman"]
    row = v.compare(result["fitness"], reference["fitness"], result["rolled"], reference["rolled"])
    passed = v.convergence_passes(row, agreement)
    return (f"| {label} | {row['median']:.2f} ({row['median_reference']:.2f}) | "
            f"{row['p90']:.2f} ({row['p90_reference']:.2f}) | {row['ks_p']:.2f} | "
            f"{100 * row['rolling']:.0f} % ({100 * row['rolling_reference']:.0f} %) | "
            f"{row['spearman']:.2f} ({agreement:.2f}) | {'pass' if passed else 'FAIL'} |"), passed


def convergence_table(solver: Solver, refs: dict, finer: dict, gaits: int) -> tuple[list[str], bool]:
    """Random gaits against the finer reference (dt/8): the dt/4 one is not converged in the
    upper tail (its 90th percentile is 7-12 % above dt/8's); their Spearman agreement is the
    bar where the dynamics are chaotic."""
    rows, ok = [], True
    for name, morphology in v.CONVERGENCE.items():
        result = v.random_gaits(solver, morphology, gaits)
        row, passed = _convergence_row(name, result, finer[name], refs[name])
        rows.append(row)
        ok &= passed
    return rows, ok


def voxel_convergence_table(solver: Solver, gaits: int, cache) -> tuple[list[str], bool]:
    """The convergence check of the voxel robot, both encodings, against its own references."""
    rows, ok = [], True
    for encoding in ("evo", "evo-devo"):
        for name, morphology in v.VOXEL_CONVERGENCE.items():
            def run(s, m=morphology, e=encoding):
                return v.random_voxel_gaits(s, m, e, gaits)

            coarse = _cached(cache, _key("voxel", v.VOXEL_REFERENCE, encoding, name, gaits, robot="voxel"),
                             lambda: run(v.VOXEL_REFERENCE))
            fine = _cached(cache, _key("voxel", v.VOXEL_FINER_REFERENCE, encoding, name, gaits, robot="voxel"),
                           lambda: run(v.VOXEL_FINER_REFERENCE))
            row, passed = _convergence_row(f"{encoding}, {name}", run(solver), fine, coarse)
            rows.append(row)
            ok &= passed
    return rows, ok


def voxelyze_convergence_table(gaits: int, cache) -> tuple[list[str], bool]:
    """The Voxelyze port at Voxelyze's step against itself at half and a quarter of it, both
    encodings, over the voxel morphologies (the same random genotypes as the lattice's check)."""
    rows, ok = [], True
    for encoding in ("evo", "evo-devo"):
        for name, morphology in v.VOXEL_CONVERGENCE.items():
            refs = {}
            for label, factor in v.VOXELYZE_STEP_FACTORS.items():
                refs[label] = _cached(cache, _key("voxelyze", Solver.parse(DEFAULT_SOLVER), encoding, name, gaits,
                                                  factor, robot="voxelyze"),
                                      lambda m=morphology, e=encoding, f=factor: v.random_voxelyze_gaits(m, e, gaits,
                                                                                                         dt_factor=f))
            row, passed = _convergence_row(f"{encoding}, {name}", v.random_voxelyze_gaits(morphology, encoding, gaits),
                                           refs["finer reference"], refs["reference"])
            rows.append(row)
            ok &= passed
    return rows, ok


#: the real Voxelyze against the port: the share of random gaits that must agree to 1e-6 body
#: lengths (one evolved rolling gait in 186 ended 2.6e-3 apart) and the correlation of all
REAL_VOXELYZE_AGREE, REAL_VOXELYZE_SHARE, REAL_VOXELYZE_CORRELATION = 1e-6, 0.9, 0.9999


def real_voxelyze_table(gaits: int, source: Path) -> tuple[list[str], bool]:
    """The Voxelyze port against the real Voxelyze, built from Kriegman's sources: the first
    ``gaits`` random gaits of :func:`voxelyze_convergence_table`, gait by gait, both encodings."""
    from devoevo_gym.benchmarks import real_voxelyze

    rows, ok = [], True
    for encoding in ("evo", "evo-devo"):
        genotypes = v.random_voxel_genotypes(encoding, gaits)           # random_voxelyze_gaits'
        for name, morphology in v.VOXEL_CONVERGENCE.items():
            ours = v.random_voxelyze_gaits(morphology, encoding, gaits)
            theirs = real_voxelyze.run_gaits(genotypes, morphology, source, encoding=encoding, jobs=2)["distance"]
            error = np.abs(ours["fitness"] - theirs)
            share = float(np.mean(error <= REAL_VOXELYZE_AGREE))
            correlation = float(np.corrcoef(ours["fitness"], theirs)[0, 1])
            passed = share >= REAL_VOXELYZE_SHARE and correlation >= REAL_VOXELYZE_CORRELATION
            ok &= passed
            rows.append(f"| {encoding}, {name} | {np.abs(theirs).max():.2f} | {100 * np.mean(ours['rolled']):.0f} % | "
                        f"{np.median(error):.1e} | {error.max():.1e} | {100 * share:.0f} % | {1 - correlation:.1e} | "
                        f"{'pass' if passed else 'FAIL'} |")
    return rows, ok


def energy_figure(solvers, out: Path, seconds: float = 20.0):
    """Total mechanical energy of a passive drop at mass 1/8 over time, one line per solver."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for solver in solvers:
        r = v.rest(solver, [v.GRID["mass 1/8"]], seconds=seconds, sample_every=5)
        energy = r["energy"][:, 0, 0]
        ax.plot(r["times"], energy / 1e3, label=f"{solver.spec} ({solver.sweeps} sweeps / 5 ms)")
    ax.set_yscale("symlog", linthresh=0.1)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("mechanical energy (kJ)")
    ax.set_title("Passive drop of the starfish at mass 1/8, no motor noise")
    ax.legend()
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    for ext in ("png", "svg"):
        fig.savefig(out / f"energy_mass_1_8.{ext}", dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("--solver", action="append", help="solver(s) to validate (default: the default and paper)")
    parser.add_argument("--gaits", type=int, default=200, help="random gaits per morphology for convergence")
    parser.add_argument("--out", type=Path, help="write validation.md and the energy figure here")
    parser.add_argument("--cache", type=Path, default=None,
                        help=f"folder of the reference results cache (default {default_cache()})")
    parser.add_argument("--no-cache", action="store_true", help="compute the references, cache nothing")
    parser.add_argument("--skip-convergence", action="store_true")
    parser.add_argument("--voxel-gaits", type=int, default=0, help="also the voxel robot's convergence, "
                                                                   "with this many random gaits per morphology")
    parser.add_argument("--voxelyze-gaits", type=int, default=0,
                        help="also the Voxelyze port's convergence (model='voxelyze': its own step against dt/2 "
                             "and dt/4), with this many random gaits per morphology")
    parser.add_argument("--voxelyze-source", type=Path, metavar="CHECKOUT",
                        help="also the port against the real Voxelyze, built from a checkout of "
                             "skriegman/how-devo-can-guide-evo (needs g++ and make), gait by gait")
    parser.add_argument("--real-voxelyze-gaits", type=int, default=20,
                        help="random gaits per encoding and morphology for --voxelyze-source (default 20)")
    args = parser.parse_args(argv)
    if args.voxelyze_source is not None:        # a wrong checkout fails now, not after the other tables
        from devoevo_gym.benchmarks import real_voxelyze

        try:
            real_voxelyze.build(args.voxelyze_source.resolve())
        except FileNotFoundError as exc:
            parser.error(str(exc))
    if args.no_cache:
        args.cache = None
    elif args.cache is None:
        args.cache = default_cache()
    solvers = [Solver.parse(s) for s in (args.solver or [DEFAULT_SOLVER, "paper"])]

    start = time.perf_counter()
    reference = _cached(args.cache, _key("rest", v.REFERENCE), lambda: v.rest(v.REFERENCE, v.GRID.values()))
    noisy_reference = _cached(args.cache, _key("noisy-rest", v.REFERENCE), lambda: v.rest(
        v.REFERENCE, v.GRID.values(), seeds=NOISE_SEEDS, noise=True))
    lines = [f"References: `{v.REFERENCE.spec}` (dt/4, {v.REFERENCE.sweeps} sweeps a 5 ms step) for rest and "
             f"energy; `{v.FINER_REFERENCE.spec}` (dt/8, {v.FINER_REFERENCE.sweeps} sweeps) for random gaits, "
             f"whose upper tail the dt/4 one has not converged.", ""]
    all_ok = {}

    def emit(solver, title, columns, rows, ok):
        section = [f"### `{solver.spec}`: {title}", "", "| " + " | ".join(columns) + " | |",
                   "|" + "---|" * (len(columns) + 1), *rows, ""]
        lines.extend(section)
        all_ok[solver.spec] = all_ok.get(solver.spec, True) and ok
        print("\n".join(section), flush=True)

    for solver in solvers:
        emit(solver, f"rest and energy ({solver.sweeps} sweeps a 5 ms step)",
             ["morphology", "distance, no noise (m)", "KE at 60 s (J) (ref.)", "energy rise (%)",
              "worst rigid strain after settling (%) (ref. from the same pose; ref.)", "max distance, noise, 8 seeds (m) (ref.)",
              "max turns, noise (ref.)"], *rest_table(solver, reference, noisy_reference))
    gait_columns = ["median (ref.)", "90th percentile (ref.)", "KS p", "rolling (ref.)", "Spearman (dt/4 reference's)"]
    if not args.skip_convergence:
        refs, finer = ({name: _cached(args.cache, _key("gaits", r, name, args.gaits),
                                      lambda m=m, r=r: v.random_gaits(r, m, args.gaits))
                        for name, m in v.CONVERGENCE.items()} for r in (v.REFERENCE, v.FINER_REFERENCE))
        for solver in solvers:
            emit(solver, f"convergence, {args.gaits} random gaits with motor noise (m), against "
                         f"`{v.FINER_REFERENCE.spec}`", ["morphology", *gait_columns],
                 *convergence_table(solver, refs, finer, args.gaits))
    if args.voxel_gaits:
        for solver in solvers:
            emit(solver, f"voxel robot, convergence, {args.voxel_gaits} random gaits (body lengths), against "
                         f"`{v.VOXEL_FINER_REFERENCE.spec}`",
                 ["encoding, morphology", *gait_columns[:-1], "Spearman (dt/8 reference's)"],
                 *voxel_convergence_table(solver, args.voxel_gaits, args.cache))
    if args.voxelyze_gaits:
        section = v.VOXELYZE_STEP_FACTORS
        rows, ok = voxelyze_convergence_table(args.voxelyze_gaits, args.cache)
        block = [f"### `model=\"voxelyze\"`: convergence, {args.voxelyze_gaits} random gaits (body lengths), "
                 f"Voxelyze's step against dt × {section['finer reference']:g} (dt × {section['reference']:g}'s "
                 f"agreement as the bar)", "", "| encoding, morphology | " + " | ".join(gait_columns[:-1])
                 + " | Spearman (dt/2 reference's) | |", "|" + "---|" * (len(gait_columns) + 2), *rows, ""]
        lines.extend(block)
        all_ok["voxelyze"] = ok
        print("\n".join(block), flush=True)
    if args.voxelyze_source is not None:
        rows, ok = real_voxelyze_table(args.real_voxelyze_gaits, args.voxelyze_source)
        block = [f"### `model=\"voxelyze\"` against the real Voxelyze (g++ -O2, Kriegman's sources), "
                 f"{args.real_voxelyze_gaits} random gaits, distance (body lengths) gait by gait; passes when "
                 f"{100 * REAL_VOXELYZE_SHARE:.0f} % agree to {REAL_VOXELYZE_AGREE:g} and the correlation is at "
                 f"least {REAL_VOXELYZE_CORRELATION}", "",
                 "| encoding, morphology | largest distance | rolling (ours) | median difference | "
                 f"largest difference | within {REAL_VOXELYZE_AGREE:g} | 1 - correlation | |", "|" + "---|" * 8, *rows, ""]
        lines.extend(block)
        all_ok["voxelyze against Voxelyze"] = ok
        print("\n".join(block), flush=True)
    lines.append("Verdict: " + ", ".join(f"`{s}` {'passes' if ok else 'fails'}" for s, ok in all_ok.items())
                 + " (over the supported range).")
    print(lines[-1])
    if args.out is not None:
        energy_figure(solvers, args.out)
        (args.out / "validation.md").write_text("\n".join(lines) + "\n")
        print(f"wrote {args.out}/validation.md and energy_mass_1_8.png")
    print(f"({time.perf_counter() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
