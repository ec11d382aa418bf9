"""The real Voxelyze, built from Kriegman's sources, as a reference for the port.

Kriegman, Cheney & Bongard's repository (``skriegman/how-devo-can-guide-evo``) holds Voxelyze 0.9's
C++ sources and evosoro, which writes his VXA files.  :func:`build` compiles that Voxelyze (g++ -O2,
its own ``Voxelyze/Makefile``) and a driver with the loop of its ``voxelyzeMain/main.cpp``;
:func:`write_vxa` writes a gait's VXA file with evosoro's own ``write_voxelyze_file`` and the
settings of his ``Evo.py`` (evo) or ``Evo_Devo.py`` (evo-devo); :func:`final_dist_y` runs it.
None of his code is in this package: it is read from the checkout given, at run time.  Needs g++
and make.

    python examples/real_voxelyze.py --source <checkout> runs/voxelyze/adult     # evolved gaits
    python -m devoevo_gym.benchmarks.engine --voxelyze-source <checkout>          # its speed
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from collections import OrderedDict
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from devoevo_gym.physics import voxelyze as vz
from devoevo_gym.robots import voxel as vx

DEFAULT_BUILD_DIR = Path.home() / ".cache" / "devoevo" / "real-voxelyze"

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
    build_dir.mkdir(parents=True, exist_ok=True)
    lib_src = source / "evosoro" / "_voxcad" / "Voxelyze"
    if not (lib_src / "VX_Sim.cpp").exists():
        raise FileNotFoundError(f"{source}: no evosoro/_voxcad/Voxelyze/VX_Sim.cpp; pass a checkout of "
                                "skriegman/how-devo-can-guide-evo")
    lib = build_dir / "Voxelyze"
    shutil.copytree(lib_src, lib, ignore=shutil.ignore_patterns("*.o", "*.d", "*.a"), dirs_exist_ok=True)
    subprocess.run(["make", "-C", str(lib), "CXXFLAGS=-O2 -std=c++11 -w -I. -IUtils"], check=True,
                   stdout=subprocess.DEVNULL)
    (build_dir / "driver.cpp").write_text(DRIVER)
    subprocess.run(["g++", "-O2", "-w", "-std=c++11", f"-I{lib}", f"-I{lib / 'Utils'}", str(build_dir / "driver.cpp"),
                    str(lib / "libvoxelyze.0.9.a"), "-lm", "-o", str(driver)], check=True)
    return driver


def vxa_layers(genotype, encoding: str = "evo") -> OrderedDict:
    """A genotype (normalised genes) -> the gene values v in [-1, 1] that its VXA file holds for
    each of Kriegman's cells, by tag, as (4, 4, 3) arrays indexed [X, Y, Z] (evosoro's ``state``),
    in the order his ``Evo.py`` (``InitialVoxelSize``, ``PhaseOffset``) or ``Evo_Devo.py`` (with
    ``FinalVoxelSize`` after the first and ``FinalPhaseOffset`` after the second) writes them.
    Size genes are mirrored onto every voxel."""
    v = 2.0 * np.asarray(genotype, np.float64) - 1.0
    if v.shape != (vx.n_genes(encoding),):
        raise ValueError(f"an {encoding!r} genotype has {vx.n_genes(encoding)} genes, got shape {v.shape}")
    n = int(np.prod(vx.LATTICE))
    n_sizes = vx.n_genes("evo") - n
    X, Y, Z = vz.KRIEGMAN_SHAPE

    def cells(values_in_lattice_order):
        # Voxelyze's order (X fastest, then Y, then Z) -> [X, Y, Z]
        return vz.from_lattice_order(values_in_lattice_order).reshape(Z, Y, X).transpose(2, 1, 0)

    def sizes(block):
        return cells(block[vx.mirror_index()])

    def phases(block):
        return cells(block[vx.kriegman_index()])

    if encoding == "evo":
        return OrderedDict([("InitialVoxelSize", sizes(v[:n_sizes])), ("PhaseOffset", phases(v[n_sizes:]))])
    return OrderedDict([("InitialVoxelSize", sizes(v[:n_sizes])), ("FinalVoxelSize", sizes(v[n_sizes:2 * n_sizes])),
                        ("PhaseOffset", phases(v[2 * n_sizes:2 * n_sizes + n])),
                        ("FinalPhaseOffset", phases(v[2 * n_sizes + n:]))])


def write_vxa(source: Path, folder: Path, ident: int, genotype, mass: float, encoding: str = "evo") -> Path:
    """The VXA file that evosoro (in the checkout ``source``) writes for this gait under Kriegman's
    ``Evo.py`` or ``Evo_Devo.py`` (the same settings), with the density times ``mass``; returns its
    path in ``folder``."""
    if str(source) not in sys.path:
        sys.path.insert(0, str(source))
    from evosoro.base import Env, Sim
    from evosoro.tools.read_write_voxelyze import write_voxelyze_file

    sim = Sim(dt_frac=0.35, simulation_time=10.5, min_temp_fact=0.25, fitness_eval_init_time=0.5)
    env = Env(temp_amp=39)
    env.add_param("growth_amplitude", 0.75, "<GrowthAmplitude>")
    mapping = OrderedDict(
        (tag, {"tag": f"<{tag}>", "env_kws": None, "params": None, "age_zero_overwrite": None,
               "switch_proportion": 0, "output_type": float, "state": state})
        for tag, state in vxa_layers(genotype, encoding).items())
    individual = SimpleNamespace(id=ident, age=1, genotype=SimpleNamespace(orig_size_xyz=vz.KRIEGMAN_SHAPE,
                                                                           to_phenotype_mapping=mapping))
    (folder / "voxelyzeFiles").mkdir(parents=True, exist_ok=True)
    path = folder / "voxelyzeFiles" / f"gait--id_{ident:05d}.vxa"
    try:
        write_voxelyze_file(sim, env, individual, str(folder), "gait")
    except TypeError:      # its last line, Python 2's md5 of a str, comes after the file is closed
        if not path.read_text().rstrip().endswith("</VXA>"):
            raise
    text = path.read_text()
    if "<Density>1e+006</Density>" not in text:
        raise RuntimeError(f"{path}: evosoro's writer no longer writes <Density>1e+006</Density>")
    path.write_text(text.replace("<Density>1e+006</Density>", f"<Density>{1e6 * mass:.17g}</Density>"))
    return path


def final_dist_y(driver: Path, vxa: Path) -> float:
    """Voxelyze's finalDistY (voxels) for one VXA file."""
    return float(subprocess.run([str(driver), str(vxa)], check=True, capture_output=True, text=True).stdout)


def run_gaits(genotypes, mass: float, source, build_dir=DEFAULT_BUILD_DIR, folder=None, encoding="evo") -> dict:
    """Gaits (n, genes) at ``mass`` through the real Voxelyze, one process each, in turn:
    ``distance`` (finalDistY / 4, body lengths) and ``cpu_s``, the CPU seconds they took."""
    source = Path(source).resolve()
    driver = build(source, Path(build_dir))
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        vxas = [write_vxa(source, Path(tmp), i, g, mass, encoding) for i, g in enumerate(np.atleast_2d(genotypes))]
        before = os.times()
        distance = np.array([final_dist_y(driver, vxa) for vxa in vxas]) / vz.BODY_LENGTH_VOXELS
        after = os.times()
    return {"distance": distance,
            "cpu_s": (after.children_user - before.children_user) + (after.children_system - before.children_system)}
