"""collective: a team of small robots acting as one mind.

Every robot keeps a blackboard (:mod:`collective.blackboard`), independent behaviors
read and write it (:mod:`collective.behavior`), an attention-based arbiter decides who
drives (:mod:`collective.arbiter`), and the blackboards are kept in step across the team.
"""

__version__ = "0.1.0"

#: The task API (:mod:`collective.task`), re-exported here: ``from collective import Task``.
_TASK_API = frozenset({"Behavior", "Manager", "Cycle", "Body", "BodyError", "BodySpec", "Option", "BoardPath",
                       "Schema", "RobotSetup", "TaskRobot", "TeamView", "Drawing", "Task", "BaseTask"})


def __getattr__(name: str) -> object:
    # Lazily, so `collective --help` does not pay for numpy and the task modules.
    if name in _TASK_API:
        from collective import task

        return getattr(task, name)
    if name == "TaskBoard":
        from collective.taskboard import TaskBoard

        return TaskBoard
    raise AttributeError(f"module 'collective' has no attribute {name!r}")
