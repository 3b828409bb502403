"""Pictures of a world: a PNG (matplotlib) and a terminal rendering (plain text for rich)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cbfsac_cli.geometry import barn
from cbfsac_cli.geometry.world import World


def world_png(world: World, out: Path, title: str | None = None) -> Path:
    """Obstacles (cylinders), containment walls, start, goal and the A* path, in metres, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    geometry = barn.world_geometry(world.grid)
    fig, ax = plt.subplots(figsize=(4.0, 8.0), dpi=120)
    for cx, cy in geometry.cylinders:
        ax.add_patch(Circle((cx, cy), geometry.cylinder_radius, color="0.25", lw=0))
    for (x0, y0), (x1, y1) in geometry.walls:
        ax.plot([x0, x1], [y0, y1], color="0.25", lw=3, solid_capstyle="butt")
    path = barn.challenge_path_m(world.path)
    ax.plot(path[:, 0], path[:, 1], color="tab:blue", lw=1.5, label="A* path")
    sx, sy, _ = geometry.start
    ax.plot(sx, sy, "o", color="tab:green", ms=8, label="start")
    ax.plot(*geometry.goal, "*", color="tab:red", ms=12, label="goal")
    ax.set_aspect("equal")
    xmin, ymin, xmax, ymax = geometry.bounds
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or world.key)
    ax.legend(loc="upper right", fontsize=7)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return out


def world_text(world: World) -> str:
    """The grid as text, travel direction upward: '#' obstacle, '.' free C-space, ':' blocked in C-space,
    '*' A* path, 'S' start column, 'G' goal side."""
    grid = np.asarray(world.grid)
    chars = np.where(grid != 0, "#", np.where(np.asarray(world.cspace) != 0, ":", "."))
    for r, c in np.asarray(world.path):
        chars[r, c] = "*"
    # Columns run along travel (+y): print the last column first so the robot drives up the screen.
    lines = ["".join(chars[:, c]) for c in range(grid.shape[1] - 1, -1, -1)]
    width = grid.shape[0]
    return "\n".join(["G".center(width), *lines, "S".center(width)])
