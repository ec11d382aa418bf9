"""The installed ``devoevo`` console script, run as a user would: from a folder outside the
repository, on the README's own commands (at tiny settings).

``python -m agents.cli`` puts the working directory on ``sys.path`` and the
console script does not, so only this catches plug-ins that resolve from a
checkout and nowhere else.
"""

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pandas as pd
import pytest

REPO = Path(__file__).resolve().parents[1]
TINY = ["--generations", "2", "--seeds", "1-2", "--episode-time", "12", "--quiet"]


def _script():
    beside = Path(sys.executable).parent / "devoevo"
    found = str(beside) if beside.exists() else shutil.which("devoevo")
    if found is None:
        pytest.skip("the devoevo console script is not installed (pip install -e .)")
    return found


@pytest.fixture(scope="module")
def user_dir(tmp_path_factory):
    """A folder outside the repository holding a copy of examples/my_optimizer.py."""
    home = tmp_path_factory.mktemp("user")
    assert REPO not in home.resolve().parents
    (home / "examples").mkdir()
    shutil.copy(REPO / "examples" / "my_optimizer.py", home / "examples" / "my_optimizer.py")
    return home


def devoevo(cwd, *args, expect=0):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONSTARTUP")}
    env["MPLBACKEND"] = "Agg"
    proc = subprocess.run([_script(), *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == expect, f"devoevo {' '.join(args)}: exit {proc.returncode}\n{proc.stderr}"
    return proc


def test_plugin_optimizer_as_module_from_the_cwd_and_as_a_file(user_dir):
    # the README's command, from a folder holding examples/my_optimizer.py
    out = devoevo(user_dir, "evolve", "--optimizer", "examples.my_optimizer:OpenAIES", "--schedule", "adult",
                  "--out", "runs/oes", *TINY).stdout
    assert "figure: runs/oes/_figures/fitness.png" in out
    devoevo(user_dir, "evolve", "--optimizer", "examples/my_optimizer.py:OpenAIES", "--schedule", "adult",
            "--out", "runs/oes-file", *TINY)
    module, file = (pd.read_parquet(user_dir / "runs" / name) for name in ("oes", "oes-file"))
    assert len(module) == 2 * 2 * 20 and sorted(module.generation.unique()) == [1, 2]
    # the same class either way: the same records
    pd.testing.assert_frame_equal(module, file)
    assert (user_dir / "runs" / "oes" / "_figures" / "fitness.png").stat().st_size > 10_000


def test_status_report_and_replay(user_dir):
    if not (user_dir / "runs" / "oes-file").exists():
        test_plugin_optimizer_as_module_from_the_cwd_and_as_a_file(user_dir)
    status = devoevo(user_dir, "status", "runs/oes", "runs/oes-file").stdout.splitlines()
    assert status[0].startswith("runs/oes: 2/2 runs done, 4/4 generations checkpointed, best fitness so far ")
    assert status[1].startswith("runs/oes-file: 2/2 runs done")

    out = devoevo(user_dir, "report", "runs/oes", "runs/oes-file", "--out", "report").stdout
    assert out.strip() == "report: report/report.md"
    report = (user_dir / "report" / "report.md").read_text()
    assert "| oes | 2 | 2 |" in report and "| oes-file | 2 | 2 |" in report
    assert (user_dir / "report" / "fig3b_fitness.png").stat().st_size > 10_000

    out = devoevo(user_dir, "replay", "runs/oes/seed_0001", "--video", "best.mp4").stdout
    assert "generation 2, member " in out and "recorded fitness" in out and "video: best.mp4" in out
    assert (user_dir / "best.mp4").stat().st_size > 10_000


def test_an_experiment_file_and_the_builtin_optimizers(user_dir):
    (user_dir / "demo.toml").write_text('out = "runs/demo"\ngenerations = 2\nseeds = "1-2"\npopulation = "1+2"\n'
                                        'episode_time = 12\n[conditions]\nadult = "adult"\n'
                                        '"muscle0.5" = "muscle:0.5@2"\n')
    out = devoevo(user_dir, "evolve", "--config", "demo.toml", "--workers", "2", "--quiet").stdout
    assert "figure: runs/demo/_figures/fitness.png" in out
    assert (user_dir / "runs" / "demo" / "_figures" / "fitness.png").stat().st_size > 10_000
    assert len(pd.read_parquet(user_dir / "runs" / "demo")) == 2 * 2 * 2 * 3
    devoevo(user_dir, "evolve", "--optimizer", "afpo", "--population", "2", "--schedule", "adult",
            "--out", "runs/afpo", *TINY)
    assert pd.read_parquet(user_dir / "runs" / "afpo").groupby("generation").size().tolist() == [2 * 2, 2 * 5]


@pytest.mark.parametrize("args, message", [
    (["--optimizer", "afpo", "--population", "5+15"], "afpo takes --population as the number of survivors"),
    (["--optimizer", "my_optimizer:OpenAIES"], "cannot import optimiser module 'my_optimizer': no module named "
                                               "'my_optimizer' on the Python path or in the working directory"),
    (["--optimizer", "my_optimizer.py:OpenAIES"], "optimiser file 'my_optimizer.py' does not exist"),
])
def test_what_cannot_work_is_refused_in_one_line(user_dir, args, message):
    err = devoevo(user_dir, "evolve", "--schedule", "adult", "--out", "runs/refused", *args, *TINY,
                  expect=2).stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("devoevo: error: ") and message in err[0], err
    assert not (user_dir / "runs" / "refused").exists()


def test_bench_runs_from_an_installed_package(user_dir):
    out = devoevo(user_dir, "bench", "--quick").stdout
    assert "paper, batch 20" in out and "converged, batch 20" in out
    assert "1.00x" in out                              # the default at batch 20 is the baseline



OPTIONAL = ("pymunk", "Box2D", "stable_baselines3", "torch", "ray", "nevergrad")
BENCHMARKS = ("engine", "physics", "peers", "runner", "rl")


def _python():
    """The interpreter of the installed console script (its shebang)."""
    first = Path(_script()).read_text().splitlines()[0]
    return first[2:].strip() if first.startswith("#!") else sys.executable


def _run(cwd, *args, **env):
    """Run a command as a user would (no PYTHONPATH unless given), return its stdout."""
    base = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONSTARTUP", "DEVOEVO_CACHE_DIR")}
    proc = subprocess.run([str(a) for a in args], cwd=cwd, env={**base, "MPLBACKEND": "Agg", **env},
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"{' '.join(map(str, args))}: exit {proc.returncode}\n{proc.stderr}"
    return proc.stdout


def test_the_benchmarks_are_modules_of_the_installed_package(user_dir):
    """python -m devoevo_gym.benchmarks.X from outside the checkout; devoevo bench names them."""
    for name in BENCHMARKS:
        out = _run(user_dir, _python(), "-m", f"devoevo_gym.benchmarks.{name}", "--help")
        assert out.startswith(f"usage: python -m devoevo_gym.benchmarks.{name}"), out
    assert "devoevo_gym.benchmarks.engine" in devoevo(user_dir, "bench", "--help").stdout
    # importing the package, the CLI and the benchmarks pulls none of the optional peers
    out = _run(user_dir, _python(), "-c", "import sys, devoevo_gym, agents.cli\n"
               + "".join(f"import devoevo_gym.benchmarks.{name}\n" for name in BENCHMARKS)
               + f"print(sorted({{m.split('.')[0] for m in sys.modules}} & {set(OPTIONAL)!r}))")
    assert out.strip() == "[]", out


def test_the_wheel_installs_only_devoevo_gym_and_agents(tmp_path, user_dir):
    """A wheel (not editable) of the repository: its top-level packages, and the benchmarks
    running from it, caching outside it."""
    source = tmp_path / "src"            # a clean copy: setuptools' build/ may hold stale packages
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, source / name)
    for package in ("devoevo_gym", "agents"):
        shutil.copytree(REPO / package, source / package, ignore=shutil.ignore_patterns("__pycache__", "*.nb[ic]"))
    _run(tmp_path, sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
         "--wheel-dir", tmp_path / "dist", source)
    (wheel,) = (tmp_path / "dist").glob("devoevo_gym-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert {n.split("/")[0] for n in names if ".dist-info/" not in n} == {"agents", "devoevo_gym"}
    assert {f"devoevo_gym/benchmarks/{name}.py" for name in BENCHMARKS} <= set(names)
    site = tmp_path / "site"
    _run(tmp_path, sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", site, wheel)
    env = {"PYTHONPATH": str(site), "XDG_CACHE_HOME": str(tmp_path / "cache")}
    out = _run(user_dir, sys.executable, "-c", "import devoevo_gym.benchmarks.physics as p\n"
               "print(p.__file__)\nprint(p.default_cache())", **env)
    module, cache = out.split()
    assert Path(module).is_relative_to(site) and Path(cache) == tmp_path / "cache" / "devoevo-gym" / "physics"
    assert _run(user_dir, sys.executable, "-m", "devoevo_gym.benchmarks.engine", "--help", **env).startswith("usage")
