"""Run evolved gaits of voxelyze-model runs in the real Voxelyze, and compare its distances with ours.

    git clone https://github.com/skriegman/how-devo-can-guide-evo ~/how-devo-can-guide-evo
    python examples/real_voxelyze.py --source ~/how-devo-can-guide-evo runs/voxelyze/adult runs/voxelyze/mass0.1

For each run of each condition folder: its champion (or, with ``--last-generation``, every
evaluation of its last recorded generation) is written as a VXA file by evosoro's own
``write_voxelyze_file`` with the settings of Kriegman's ``Evo.py`` (density scaled by the run's
mass), simulated by Voxelyze built from that repository (``make`` in ``evosoro/_voxcad/Voxelyze``
with g++ -O2, linked to a driver with the loop of its ``voxelyzeMain/main.cpp``), and its
``finalDistY`` / 4 (in full precision) set beside the fitness our port recorded.  Nothing of Kriegman's code is in this
repository: it is read from ``--source`` at run time.  Needs g++ and make.
"""

import argparse
import shutil
import subprocess
import sys
import tempfile
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from agents import migrations
from agents.analysis.voxel import voxel_champions
from agents.records import load_records
from devoevo_gym.physics import voxelyze as vz
from devoevo_gym.registry import registered_kwargs
from devoevo_gym.robots import voxel as vx

# voxelyzeMain/main.cpp's loop without its shape descriptors (which need qhull)
DRIVER = r"""
#include <cstdio>
#include "VX_Object.h"
#include "VX_Environment.h"
#include "VX_SimGA.h"
#include "VX_MeshUtil.h"

int main(int argc, char *argv[])
{
    CVX_Object Object;
    CVX_Environment Environment;
    CVX_SimGA Simulator;
    CVX_MeshUtil DeformableMesh;
    double Time = 0.0;
    Simulator.pEnv = &Environment;
    Environment.pObj = &Object;
    Simulator.setInternalMesh(&DeformableMesh);
    if (argc < 2 || !Simulator.LoadVXAFile(argv[1])) { std::printf("cannot read the VXA file\n"); return 1; }
    std::string message;
    Simulator.Import(&Environment, 0, &message);
    Simulator.pEnv->UpdateCurTemp(Time);
    DeformableMesh.initializeDeformableMesh(&Simulator);
    while (!Simulator.StopConditionMet()) {
        Simulator.TimeStep(&message);
        Time += Simulator.dt;
        Simulator.pEnv->UpdateCurTemp(Time);
    }
    // finalDistY as CVX_SimGA::WriteResultFile computes it, in full precision (its file has 6 digits)
    std::printf("%.17g\n", (Simulator.SS.CurCM.y - Simulator.IniCM.y) / Simulator.LocalVXC.GetLatticeDim());
    return 0;
}
"""


def build(source: Path, build_dir: Path) -> Path:
    """Voxelyze from ``source`` (a checkout of skriegman/how-devo-can-guide-evo) and the driver,
    in ``build_dir`` (reused if already built); returns the driver's path."""
    driver = build_dir / "voxelyze-driver"
    if driver.exists():
        return driver
    lib_src = source / "evosoro" / "_voxcad" / "Voxelyze"
    if not (lib_src / "VX_Sim.cpp").exists():
        raise SystemExit(f"{source}: no evosoro/_voxcad/Voxelyze/VX_Sim.cpp; pass a checkout of "
                         "skriegman/how-devo-can-guide-evo")
    lib = build_dir / "Voxelyze"
    shutil.copytree(lib_src, lib, ignore=shutil.ignore_patterns("*.o", "*.d", "*.a"), dirs_exist_ok=True)
    subprocess.run(["make", "-C", str(lib), "CXXFLAGS=-O2 -std=c++11 -w -I. -IUtils"], check=True,
                   stdout=subprocess.DEVNULL)
    (build_dir / "driver.cpp").write_text(DRIVER)
    subprocess.run(["g++", "-O2", "-w", "-std=c++11", f"-I{lib}", f"-I{lib / 'Utils'}", str(build_dir / "driver.cpp"),
                    str(lib / "libvoxelyze.0.9.a"), "-lm", "-o", str(driver)], check=True)
    return driver


def vxa_states(genotype) -> tuple[np.ndarray, np.ndarray]:
    """An evo genotype (normalised genes) -> the gene values v in [-1, 1] that the VXA file holds
    for each of Kriegman's cells, as (4, 4, 3) arrays indexed [X, Y, Z] (evosoro's ``state``):
    ``InitialVoxelSize`` (the size genes mirrored onto every voxel) and ``PhaseOffset``."""
    v = 2.0 * np.asarray(genotype, np.float64) - 1.0
    n_sizes = vx.n_genes("evo") - int(np.prod(vx.LATTICE))
    X, Y, Z = vz.KRIEGMAN_SHAPE

    def cells(values_in_lattice_order):
        # Voxelyze's order (X fastest, then Y, then Z) -> [X, Y, Z]
        return vz.from_lattice_order(values_in_lattice_order).reshape(Z, Y, X).transpose(2, 1, 0)

    return cells(v[:n_sizes][vx.mirror_index()]), cells(v[n_sizes:][vx.kriegman_index()])


def write_vxa(folder: Path, ident: int, genotype, mass: float) -> Path:
    """The VXA file evosoro writes for this evo gait under Kriegman's ``Evo.py``, density x ``mass``."""
    from evosoro.base import Env, Sim
    from evosoro.tools.read_write_voxelyze import write_voxelyze_file

    sim = Sim(dt_frac=0.35, simulation_time=10.5, min_temp_fact=0.25, fitness_eval_init_time=0.5)
    env = Env(temp_amp=39)
    env.add_param("growth_amplitude", 0.75, "<GrowthAmplitude>")
    sizes, phases = vxa_states(genotype)
    mapping = OrderedDict(
        (name, {"tag": tag, "env_kws": None, "params": None, "age_zero_overwrite": None,
                "switch_proportion": 0, "output_type": float, "state": state})
        for name, tag, state in (("init_size", "<InitialVoxelSize>", sizes), ("init_offset", "<PhaseOffset>", phases)))
    individual = SimpleNamespace(id=ident, age=1, genotype=SimpleNamespace(orig_size_xyz=vz.KRIEGMAN_SHAPE,
                                                                           to_phenotype_mapping=mapping))
    (folder / "voxelyzeFiles").mkdir(parents=True, exist_ok=True)
    try:
        write_voxelyze_file(sim, env, individual, str(folder), "gait")
    except TypeError:      # its last line, Python 2's md5 of a str, after the file is written and closed
        pass
    path = folder / "voxelyzeFiles" / f"gait--id_{ident:05d}.vxa"
    text = path.read_text()
    if "<Density>1e+006</Density>" not in text:
        raise RuntimeError(f"{path}: evosoro's writer no longer writes <Density>1e+006</Density>")
    path.write_text(text.replace("<Density>1e+006</Density>", f"<Density>{1e6 * mass:.17g}</Density>"))
    return path


def final_dist_y(driver: Path, vxa: Path) -> float:
    """Voxelyze's finalDistY (voxels) for one VXA file."""
    return float(subprocess.run([str(driver), str(vxa)], check=True, capture_output=True, text=True).stdout)


def gaits(condition_dir, last_generation: bool):
    """(seed, generation, recorded fitness, turns, genotype as the env saw it, mass) of the runs' gaits."""
    runs = [migrations.read_config(run)[0]["run"] for run in sorted(Path(condition_dir).glob("seed_*"))]
    kwargs = [{**registered_kwargs(run["env_id"]), **run["env_kwargs"]} for run in runs]
    if not runs or any((k.get("model", "lattice"), k.get("encoding", "evo")) != ("voxelyze", "evo") for k in kwargs):
        raise SystemExit(f"{condition_dir}: not a folder of evo runs on model='voxelyze'")
    frame = load_records(condition_dir)
    if last_generation:
        last = frame[frame.generation == frame.groupby("seed").generation.transform("max")]
        rows = [row for _, row in last.iterrows()]
    else:
        rows = []
        for champion in voxel_champions(frame).itertuples():
            run = frame[(frame.seed == champion.seed) & (frame.generation == champion.champion_generation)]
            rows.append(run[run.fitness == champion.fitness].iloc[0])
    for row in rows:
        genotype = np.asarray(row.genotype, np.float32).astype(np.float64)      # float32, as the env saw it
        yield int(row.seed), int(row.generation), float(row.fitness), float(row.revolutions), genotype, float(row.mass)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dirs", nargs="+", help="condition folders of evo runs on model='voxelyze'")
    parser.add_argument("--source", type=Path, required=True, help="a checkout of skriegman/how-devo-can-guide-evo")
    parser.add_argument("--build-dir", type=Path, default=Path.home() / ".cache" / "devoevo" / "real-voxelyze")
    parser.add_argument("--last-generation", action="store_true",
                        help="every evaluation of each run's last recorded generation, not only its champion")
    parser.add_argument("--jobs", type=int, default=2, help="Voxelyze processes at once")
    args = parser.parse_args()
    args.build_dir.mkdir(parents=True, exist_ok=True)
    driver = build(args.source.resolve(), args.build_dir)
    sys.path.insert(0, str(args.source.resolve()))                # evosoro's writer
    with tempfile.TemporaryDirectory() as tmp, ThreadPoolExecutor(args.jobs) as pool:
        folder = Path(tmp)
        for d in args.dirs:
            todo = list(gaits(d, args.last_generation))
            vxas = [write_vxa(folder, i, g[4], g[5]) for i, g in enumerate(todo)]
            theirs = np.array(list(pool.map(lambda vxa: final_dist_y(driver, vxa), vxas))) / 4.0
            ours = np.array([g[2] for g in todo])
            for (seed, generation, fitness, turns, _, _), real in zip(todo, theirs):
                print(f"{Path(d).name} seed {seed} generation {generation}: ours {fitness:.5f} body lengths "
                      f"({turns:.1f} turns), Voxelyze {real:.5f}")
            worst = np.abs(theirs - ours)
            print(f"{d}: {len(todo)} gaits; |Voxelyze - ours| at most {worst.max():.2e} body lengths, "
                  f"relative {np.max(worst / np.maximum(np.abs(ours), 1e-12)):.2e}")
            shutil.rmtree(folder / "voxelyzeFiles")      # the next folder's gaits reuse the identifiers


if __name__ == "__main__":
    main()
