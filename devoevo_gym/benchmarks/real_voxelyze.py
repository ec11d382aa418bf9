"""The real Voxelyze, built from Kriegman's sources, as a reference for the port.

Kriegman, Cheney & Bongard's repository (``skriegman/how-devo-can-guide-evo``) holds Voxelyze 0.9's
C++ sources and evosoro, which writes his VXA files.  :func:`build` compiles that Voxelyze with its
own ``Voxelyze/Makefile`` at g++ -O2 (the Makefile's rule leaves its flags empty: -O0) and a driver
with the loop of its ``voxelyzeMain/main.cpp``; :func:`write_vxa` writes a gait's VXA file with
evosoro's own ``write_voxelyze_file`` and the settings of his ``Evo.py`` (evo) or ``Evo_Devo.py``
(evo-devo); :func:`final_dist_y` runs it.
None of his code is in this package: it is read from the checkout given, at run time.  Needs g++
and make.

    python examples/real_voxelyze.py --source <checkout> runs/voxelyze/adult     # evolved gaits
    python -m devoevo_gym.benchmarks.engine --voxelyze-source <checkout>          # its speed
"""

from __future__ import annotations

import hashlib
import os
import random
import shutil
import subprocess
import sys
import tempfile
from collections import OrderedDict
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from devoevo_gym.morphology import Morphology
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


CXXFLAGS = "-O2 -std=c++11 -w -I. -IUtils"   # his Makefile's rule passes CXXFLAGS, which it leaves empty (-O0)


def _library_sources(source: Path) -> Path:
    lib = Path(source) / "evosoro" / "_voxcad" / "Voxelyze"
    writer = Path(source) / "evosoro" / "tools" / "read_write_voxelyze.py"
    if not (lib / "VX_Sim.cpp").exists() or not writer.exists():
        raise FileNotFoundError(f"{source}: no evosoro/_voxcad/Voxelyze/VX_Sim.cpp or evosoro/tools/"
                                "read_write_voxelyze.py; pass a checkout of skriegman/how-devo-can-guide-evo")
    return lib


def build(source: Path, build_dir: Path = DEFAULT_BUILD_DIR) -> Path:
    """Voxelyze from ``source`` (a checkout of skriegman/how-devo-can-guide-evo) and the driver;
    returns the driver's path.  A build lives in ``build_dir`` under a hash of the sources, the
    driver and the flags, so an edited checkout is rebuilt; it is made in a scratch folder and
    renamed into place whole, so an interrupted or concurrent build is never taken for one."""
    lib_src = _library_sources(Path(source))
    files = sorted(f for f in lib_src.rglob("*") if f.is_file() and f.suffix not in (".o", ".d", ".a"))
    digest = hashlib.sha256((DRIVER + CXXFLAGS).encode())
    for f in files:
        digest.update(str(f.relative_to(lib_src)).encode() + b"\0" + f.read_bytes())
    target = Path(build_dir) / digest.hexdigest()[:16]
    driver = target / "voxelyze-driver"
    if driver.exists():
        return driver
    Path(build_dir).mkdir(parents=True, exist_ok=True)
    print(f"building Voxelyze from {lib_src} into {target} (a minute or two, once)", file=sys.stderr, flush=True)
    scratch = Path(tempfile.mkdtemp(dir=build_dir, prefix=".build-"))
    try:
        lib = scratch / "Voxelyze"
        for f in files:
            (lib / f.relative_to(lib_src)).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(f, lib / f.relative_to(lib_src))
        subprocess.run(["make", "-C", str(lib), f"CXXFLAGS={CXXFLAGS}"], check=True, stdout=subprocess.DEVNULL)
        (scratch / "driver.cpp").write_text(DRIVER)
        subprocess.run(["g++", "-O2", "-w", "-std=c++11", f"-I{lib}", f"-I{lib / 'Utils'}", str(scratch / "driver.cpp"),
                        str(lib / "libvoxelyze.0.9.a"), "-lm", "-o", str(scratch / "voxelyze-driver")], check=True)
        try:
            scratch.rename(target)
        except OSError:                    # another process finished the same build first
            if not driver.exists():
                raise
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return driver


def vxa_layers(genotype, encoding: str = "evo") -> OrderedDict:
    """A genotype (normalised genes) -> the gene values v in [-1, 1] that its VXA file holds for
    each of Kriegman's cells, by tag, as (4, 4, 3) arrays indexed [X, Y, Z] (evosoro's ``state``),
    in the order his ``Evo.py`` (``InitialVoxelSize``, ``PhaseOffset``) or ``Evo_Devo.py`` (with
    ``FinalVoxelSize`` after the first and ``FinalPhaseOffset`` after the second) writes them.
    Size genes are mirrored onto every voxel."""
    v = 2.0 * np.asarray(genotype, np.float64) - 1.0
    if v.shape != (vx.n_genes(encoding),):
        raise ValueError(f"a {encoding!r} genotype has {vx.n_genes(encoding)} genes, got shape {v.shape}")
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


def write_vxa(source: Path, folder: Path, ident: int, genotype, morphology=None, encoding: str = "evo") -> Path:
    """The VXA file that evosoro (in the checkout ``source``) writes for this gait under Kriegman's
    ``Evo.py`` or ``Evo_Devo.py`` (the same settings), with the port's Young's modulus, gravity and
    density for ``morphology`` (:func:`devoevo_gym.robots.voxel.voxelyze_params`; a number is a
    mass); returns its path in ``folder``."""
    _library_sources(Path(source))
    if str(source) not in sys.path:
        sys.path.insert(0, str(source))
    from evosoro.base import Env, Sim
    from evosoro.tools.read_write_voxelyze import write_voxelyze_file

    if morphology is None or isinstance(morphology, (int, float)):
        morphology = Morphology(mass=1.0 if morphology is None else float(morphology))
    params = vx.voxelyze_params(morphology)
    sim = Sim(dt_frac=0.35, simulation_time=10.5, min_temp_fact=0.25, fitness_eval_init_time=0.5)
    env = Env(temp_amp=39, muscle_stiffness=params.young)
    env.add_param("growth_amplitude", 0.75, "<GrowthAmplitude>")
    mapping = OrderedDict(
        (tag, {"tag": f"<{tag}>", "env_kws": None, "params": None, "age_zero_overwrite": None,
               "switch_proportion": 0, "output_type": float, "state": state})
        for tag, state in vxa_layers(genotype, encoding).items())
    individual = SimpleNamespace(id=ident, age=1, genotype=SimpleNamespace(orig_size_xyz=vz.KRIEGMAN_SHAPE,
                                                                           to_phenotype_mapping=mapping))
    path = Path(folder) / "voxelyzeFiles" / f"gait--id_{ident:05d}.vxa"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.unlink(missing_ok=True)
    state = random.getstate()              # it draws the CTE's variance (0) from the global generator
    try:
        write_voxelyze_file(sim, env, individual, str(folder), "gait")
    except TypeError as exc:               # its last line, Python 2's md5 of a str, after the file is closed
        if "encoded" not in str(exc) or not path.exists() or not path.read_text().rstrip().endswith("</VXA>"):
            raise
    finally:
        random.setstate(state)
    text = path.read_text()
    for old, new in (("<Density>1e+006</Density>", f"<Density>{1e6 * params.mass_factor!r}</Density>"),
                     ("<GravAcc>-9.81</GravAcc>", f"<GravAcc>{params.gravity!r}</GravAcc>")):
        if old not in text:
            raise RuntimeError(f"{path}: evosoro's writer no longer writes {old}")
        text = text.replace(old, new)
    path.write_text(text)
    return path


def final_dist_y(driver: Path, vxa: Path) -> float:
    """Voxelyze's finalDistY (voxels) for one VXA file."""
    return float(subprocess.run([str(driver), str(vxa)], check=True, capture_output=True, text=True).stdout)


def run_gaits(genotypes, morphologies, source, build_dir=DEFAULT_BUILD_DIR, encoding: str = "evo",
              jobs: int = 1) -> dict:
    """Gaits (n, genes) through the real Voxelyze, one process each, ``jobs`` at once, each at its
    morphology (one for all, or a list; a number is a mass): ``distance`` (finalDistY / 4, body
    lengths) and ``cpu_s``, the CPU seconds they took."""
    from concurrent.futures import ThreadPoolExecutor

    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs}")
    genotypes = np.atleast_2d(genotypes)
    if not isinstance(morphologies, (list, tuple)):
        morphologies = [morphologies] * len(genotypes)
    if len(morphologies) != len(genotypes):
        raise ValueError(f"{len(genotypes)} genotypes but {len(morphologies)} morphologies")
    source = Path(source).resolve()
    driver = build(source, Path(build_dir))
    with tempfile.TemporaryDirectory() as tmp, ThreadPoolExecutor(jobs) as pool:
        vxas = [write_vxa(source, Path(tmp), i, g, m, encoding)
                for i, (g, m) in enumerate(zip(genotypes, morphologies))]
        before = os.times()
        distance = np.array(list(pool.map(lambda vxa: final_dist_y(driver, vxa), vxas))) / vz.BODY_LENGTH_VOXELS
        after = os.times()
    return {"distance": distance,
            "cpu_s": (after.children_user - before.children_user) + (after.children_system - before.children_system)}
