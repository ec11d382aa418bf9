"""Run folders of older versions, read as the current format.

A run folder's ``_config.json`` says which format it is in
(``format_version``).  Folders written before that key existed are told
apart by what they hold:

======  ==========================================  ===============================================
format  written by                                  ``_config.json``
======  ==========================================  ===============================================
0       0.1.0, before the solver was a setting      ``run`` without ``solver``
1       0.1.x                                       ``run["solver"]``, no ``solver_settings``
2       0.2.0 to 0.3.0                              ``solver_settings``: the solver spelled out
3       0.4.0 and later                             ``format_version: 3``
======  ==========================================  ===============================================

:func:`read_config` reads a folder's config and applies, in order, the
migrations from its format to :data:`FORMAT_VERSION`: each turns a document
of one format into the next's (:data:`MIGRATIONS`).  It is the one place
where older layouts are understood; the runner, ``devoevo status`` and the
rest read configs through it and only ever see the current format.  A
folder of a later format than this version knows is refused with a
:class:`~agents.records.RunFolderError` that says to upgrade.

Reading never rewrites a folder: a run resumed from an older folder keeps
its ``_config.json`` as it was written (checkpoints and records have kept
their format throughout).
"""

from __future__ import annotations

from pathlib import Path

from agents import records

#: The format of the run folders this version writes.
FORMAT_VERSION = 3

#: What fields absent from the ``run`` section of format 0 meant: the paper's solver (before
#: the solver was a setting) and no re-evaluation on the adult (before evo-devo runs).
FORMAT_0_RUN_DEFAULTS = {"solver": "paper", "adult_reevaluation": 0}

#: The schedules whose meaning changed after format 0: alone, a characteristic then developed
#: linearly; it now follows the muscle model's path (stiffness s^2, mass and gravity s^3) and
#: the linear form is spelled ``linear-mass:...``.  (Size is linear either way.)
CHANGED_SCHEDULES = ("mass", "stiffness", "gravity")

#: The ``solver_settings`` of a format-1 folder simulated with another solver than the paper's:
#: version 0.1 computed in float64 with settings that have changed since, and recorded neither.
UNRECORDED_SETTINGS = "its float64 settings of version 0.1"


def format_of(document: dict) -> int:
    """The format of a config document (written, or told from what it holds)."""
    if "format_version" in document:
        return document["format_version"]
    if "solver" not in document["run"]:
        return 0
    if "solver_settings" not in document:
        return 1
    return 2


def solver_was_the_papers(document: dict) -> dict:
    """Format 0 to 1: folders from before the solver was a setting.

    They were simulated with the paper's solver, so ``run["solver"]`` is
    ``"paper"``; the earliest ones also lack ``adult_reevaluation``, which was 0
    (see :data:`FORMAT_0_RUN_DEFAULTS`).  Their ``mass:``, ``stiffness:`` and
    ``gravity:`` schedules developed the coefficient linearly, which is now
    spelled ``linear-mass:...``: the schedule is renamed so, and the folder
    resumes as the run it is (under ``--schedule linear-mass:...``).
    """
    run = {**FORMAT_0_RUN_DEFAULTS, **document["run"]}
    schedule = str(run.get("schedule", ""))
    if schedule.split(":")[0] in CHANGED_SCHEDULES:
        run["schedule"] = "linear-" + schedule
    return {**document, "run": run}


def record_solver_settings(document: dict) -> dict:
    """Format 1 to 2: folders from before the solver was spelled out.

    The paper's solver has not changed: its settings are recorded.  Any other
    (``"converged"`` of 0.1, or explicit settings) ran in float64 with
    settings of its time that nobody recorded: :data:`UNRECORDED_SETTINGS`
    stands for them, which no solver of today matches, so the runner refuses
    to resume such a run on other physics.
    """
    from devoevo_gym.physics import Solver

    paper = document["run"]["solver"] == "paper"
    return {**document, "solver_settings": Solver.parse("paper").settings if paper else UNRECORDED_SETTINGS}


def write_format_version(document: dict) -> dict:
    """Format 2 to 3: the format is written in the folder; nothing else changed."""
    return {"format_version": 3, **document}


#: ``MIGRATIONS[n]`` turns a document of format ``n`` into one of format ``n + 1``.
MIGRATIONS = (solver_was_the_papers, record_solver_settings, write_format_version)
assert len(MIGRATIONS) == FORMAT_VERSION


def upgrade(document: dict, where="the config") -> tuple[dict, list[str]]:
    """A config document of any format this version knows, in the current format.

    :param where: the folder or file, for error messages.
    :returns: the document, and the names of the migrations applied (none for a current one).
    :raises agents.records.RunFolderError: if it is not a run config, or of a later format.
    """
    if not isinstance(document, dict) or not isinstance(document.get("run"), dict):
        raise records.RunFolderError(f"{where}: not a devoevo run config")
    version = format_of(document)
    if isinstance(version, bool) or not isinstance(version, int) or version < 0:
        raise records.RunFolderError(f"{where}: format_version {version!r} is not a format; "
                                     f"delete the run folder to start it over")
    if version > FORMAT_VERSION:
        import devoevo_gym

        made_by = document.get("devoevo_gym_version", "a later version")
        raise records.RunFolderError(
            f"{where}: a run folder of format {version}, written by devoevo-gym {made_by}; this one "
            f"({devoevo_gym.__version__}) reads formats up to {FORMAT_VERSION}: upgrade devoevo-gym to use it")
    applied = []
    for migration in MIGRATIONS[version:]:
        document = migration(document)
        applied.append(migration.__name__)
    if "solver" not in document["run"] or "solver_settings" not in document:
        raise records.RunFolderError(f"{where}: a config of format {FORMAT_VERSION} without its solver "
                                     f"(run.solver, solver_settings); delete the run folder to start it over")
    return document, applied


def read_config(run_dir) -> tuple[dict, list[str]]:
    """A run folder's ``_config.json``, in the current format (:func:`upgrade`)."""
    path = Path(run_dir) / records.CONFIG
    return upgrade(records.read_json(path, "config"), path)
