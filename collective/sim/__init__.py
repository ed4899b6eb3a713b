"""The simulator: worlds, ground truth, sensor and motion models, and the team runner."""

#: The worlds that come with the package (``collective/sim/worlds/<name>.world``).
BUNDLED = ("tabletop", "office", "nested", "hall")


def robot_names(n: int) -> list[str]:
    """A simulated team's robots: ``r1`` .. ``rN``, in ring order."""
    return [f"r{i + 1}" for i in range(n)]
