"""The search task: a team finds the light targets of a world (``collective sim --task search``).

See :mod:`collective.search.task` for the task, :mod:`collective.search.board` for what the
robots share, :mod:`collective.search.sensing` for how light becomes knowledge and
:mod:`collective.search.behaviors` for what drives the robots.
"""
