"""The simulator: worlds, ground truth, sensor and motion models, and the team runner."""

#: The worlds that come with the package (``collective/sim/worlds/<name>.world``).
BUNDLED = ("tabletop", "office", "nested", "hall")
