"""Finding tasks by name: the ``collective.tasks`` entry points, or ``package.module:attr``.

The bundled tasks are registered in the project's ``pyproject.toml`` like anybody
else's; a task in another distribution registers itself the same way::

    [project.entry-points."collective.tasks"]
    rendezvous = "rendezvous_task:TASK"

An entry point (or ``module:attr``) names a task object, or a class to instantiate.
"""

from __future__ import annotations

import importlib
import traceback
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

if TYPE_CHECKING:  # collective.task brings numpy in; looking names up must stay light
    from collective.task import Task

GROUP = "collective.tasks"
DEFAULT_TASK = "mapping"


class TaskError(ValueError):
    """An unknown task name, or a ``module:attr`` that is not a task."""


def known_tasks() -> list[str]:
    """The names registered under the ``collective.tasks`` entry-point group."""
    from importlib.metadata import entry_points  # slow to import: only when a task is looked up

    return sorted({ep.name for ep in entry_points(group=GROUP)})


def _unknown(name: str, why: str) -> TaskError:
    return TaskError(f"{why}; known tasks: {', '.join(known_tasks()) or 'none'} "
                     f"(or name one as package.module:attr)")


def load_task(name: str) -> Task:
    """The task called ``name``; raises :class:`TaskError` (listing the known ones) if none is."""
    if ":" in name:
        target, what = name, f"task {name!r}"
    else:
        from importlib.metadata import entry_points

        eps = [ep for ep in entry_points(group=GROUP) if ep.name == name]
        if not eps:
            raise _unknown(name, f"no task {name!r}")
        ep = eps[0]
        target = f"{ep.module}:{ep.attr}" if ep.attr else ep.module
        what = f"task {name!r} (entry point {target!r})"
    module, _, attr = target.partition(":")
    if not module:
        raise _unknown(name, f"{what}: no module named before the ':'")
    if ":" in target and not attr:
        raise _unknown(name, f"{what}: no attribute named after the ':'")
    try:
        loaded = _imported(what, lambda: importlib.import_module(module))
    except ImportError as err:
        if _is_missing(module, err):
            raise _unknown(name, f"{what}: cannot import {module!r} ({err})") from None
        raise _failed(what, err) from None  # the module is there; something it imports is not
    found: Any = loaded
    for part in attr.split(".") if attr else ():
        if not hasattr(found, part):
            raise _unknown(name, f"{what}: {module!r} has no {attr!r}")
        found = getattr(found, part)
    # A class must have a task's methods before it is made (making just any class could
    # fail, or do anything); what it is given when made (its name, say) is asked after.
    _require(name, found, _METHODS)
    task = found
    if isinstance(found, type):
        try:
            task = found()
        except Exception as err:  # the task's own constructor: one line, not a traceback
            raise TaskError(f"task {name!r} could not be made: {type(err).__name__}: {err}") from None
    _require(name, task, ("name", "options", "schema"))
    return task


_METHODS = ("build", "done", "team_done", "figures", "progress", "draw")


def _imported(what: str, load: Callable[[], Any]) -> Any:
    """``load()``; a failure of the task module's own code (not a missing module) is one
    line that says where it failed."""
    try:
        return load()
    except ImportError:
        raise
    except SyntaxError as err:  # the module's text itself: it says where (its message has no place)
        raise TaskError(f"{what}: its module failed as it was imported: {type(err).__name__}: {err.msg} "
                        f"({err.filename}:{err.lineno})") from None
    except Exception as err:
        raise _failed(what, err) from None


def _is_missing(module: str, err: ImportError) -> bool:
    """Whether ``err`` says ``module`` itself (or a package it is in) is not there, rather
    than something the module imports."""
    missing = err.name if isinstance(err, ModuleNotFoundError) else None
    return missing is not None and (module == missing or module.startswith(missing + "."))


def _failed(what: str, err: BaseException) -> TaskError:
    """A failure of the task module's own code, with the place in it: the first frame past
    this module's and importlib's."""
    frames = traceback.extract_tb(err.__traceback__)
    machinery = Path(importlib.__file__).parent
    where = next((f for f in frames if f.filename != __file__ and not f.filename.startswith("<")
                  and machinery not in Path(f.filename).parents), frames[-1] if frames else None)
    place = f" ({where.filename}:{where.lineno})" if where is not None else ""
    return TaskError(f"{what}: its module failed as it was imported: {type(err).__name__}: {err}{place}")


def _require(name: str, found: object, attributes: tuple[str, ...]) -> None:
    missing = [a for a in attributes if not hasattr(found, a)]
    if missing:
        raise TaskError(f"{name!r} is not a task: it lacks {', '.join(missing)} (subclass collective.task.BaseTask)")


def briefed(task: Task, world: object, given: dict[str, object]) -> dict[str, object]:
    """``given`` plus the mission briefing a simulated world gives a task that asks for it:
    an ``expect`` option hears how many light targets the world holds (never where),
    unless ``given`` says otherwise."""
    targets = getattr(world, "targets", [])
    if targets and "expect" not in given and any(o.name == "expect" for o in task.options):
        return {**given, "expect": len(targets)}
    return given
