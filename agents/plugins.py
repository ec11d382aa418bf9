"""Plug-ins named on the command line or in a config: ``module:Attribute`` or ``path/to/file.py:Attribute``.

* ``module:Attribute`` imports ``module`` as ``python -m``, uvicorn and celery
  do: with the working directory first on ``sys.path``, so that
  ``examples.my_optimizer:OpenAIES`` works from the repository root whether
  the command is the installed ``devoevo`` script or ``python -m agents.cli``.
* ``path/to/file.py:Attribute`` imports that file (relative to the working
  directory, or absolute) as a module of its own.

Every failure is a ``ValueError`` whose message says what was looked for and
where.  Both forms are resolved again in each worker process (a pool's
workers start in the same working directory), so a config holds the spec as
the user wrote it.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import sys
from pathlib import Path


def is_file_spec(module_part: str) -> bool:
    """Whether the part before ``:`` names a file rather than a module."""
    return module_part.endswith(".py") or "/" in module_part or os.sep in module_part


def _import_file(path_text: str, what: str):
    path = Path(path_text).expanduser()
    if not path.is_absolute():
        path = Path.cwd() / path
    if not path.is_file():
        raise ValueError(f"{what} file {path_text!r} does not exist (looked for {path})")
    path = path.resolve()
    digest = hashlib.sha1(str(path).encode()).hexdigest()[:10]
    name = f"_devoevo_plugin_{path.stem}_{digest}"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ValueError(f"cannot import {what} file {path_text!r}: not a Python file")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module           # before running it: dataclasses, pickling and the like look it up
    try:
        spec.loader.exec_module(module)
    except Exception as exc:
        del sys.modules[name]
        raise ValueError(f"cannot import {what} file {path_text!r}: {type(exc).__name__}: {exc}") from None
    return module


def _import_module(module_name: str, what: str):
    cwd = os.getcwd()
    if cwd not in sys.path:
        sys.path.insert(0, cwd)
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and (module_name == exc.name or module_name.startswith(exc.name + ".")):
            raise ValueError(f"cannot import {what} module {module_name!r}: no module named {exc.name!r} "
                             f"on the Python path or in the working directory {cwd}; give a file instead, "
                             f"e.g. path/to/file.py:Class") from None
        raise ValueError(f"cannot import {what} module {module_name!r}: {exc}") from None
    except Exception as exc:
        raise ValueError(f"cannot import {what} module {module_name!r}: {type(exc).__name__}: {exc}") from None


def import_module_spec(module_part: str, what: str = "plug-in"):
    """The module named by the part of a spec before ``:`` (a module name or a file path)."""
    if not module_part:
        raise ValueError(f"{what}: expected module:NAME or path/to/file.py:NAME, the module is missing")
    return _import_file(module_part, what) if is_file_spec(module_part) else _import_module(module_part, what)


def load_attribute(spec: str, what: str = "plug-in"):
    """The object named by ``module:Attribute`` or ``path/to/file.py:Attribute``."""
    spec = str(spec)
    module_part, sep, attr = spec.rpartition(":")
    if not sep or not attr:
        raise ValueError(f"{what} {spec!r}: expected module:NAME or path/to/file.py:NAME")
    module = import_module_spec(module_part, what)
    obj = module
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            own = sorted(n for n, v in vars(module).items() if not n.startswith("_") and isinstance(v, type)
                         and v.__module__ == module.__name__)
            raise ValueError(f"{what} {spec!r}: {module_part!r} has no {attr!r}"
                             + (f" (its classes: {', '.join(own)})" if own else "")) from None
    return obj


def resolve_env_id(env_id: str) -> str:
    """A Gymnasium id, after importing the module or file that registers it.

    ``DevoEvo/StarfishGait-v0`` is returned as it is; ``my_envs:MyGait-v0``
    or ``path/to/envs.py:MyGait-v0`` first imports the module or file (which
    calls ``gymnasium.register``), then gives ``MyGait-v0``.
    """
    env_id = str(env_id)
    if ":" not in env_id:
        return env_id
    module_part, _, name = env_id.partition(":")
    if not name:
        raise ValueError(f"env {env_id!r}: expected module:ENV-ID or path/to/file.py:ENV-ID")
    import_module_spec(module_part, "env")
    return name


def env_class(env_id: str):
    """The class a Gymnasium id's vector env (else its env) is made by, without making it, or None
    if its entry point is not a class named by a string (a factory function, say)."""
    import gymnasium as gym
    from gymnasium.envs.registration import load_env_creator

    spec = gym.spec(resolve_env_id(env_id))
    entry = spec.vector_entry_point or spec.entry_point
    creator = load_env_creator(entry) if isinstance(entry, str) else entry
    return creator if isinstance(creator, type) else None
