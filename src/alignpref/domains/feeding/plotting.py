"""Figure of the domain shift: spoon paths of both arms around the mouth and the goal box."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from alignpref._validation import as_float_array, positive_int
from alignpref.domains.feeding.scene import GOAL_BOX, MOUTH, Box
from alignpref.domains.feeding.trajectories import FeedingTrajectories
from alignpref.errors import InvalidInputError

_ARM_COLORS = {"sawyer": "tab:red", "jaco": "tab:blue"}
_PROJECTIONS = ((0, 1, "top view"), (0, 2, "front view"), (1, 2, "side view"))
_AXIS_LABELS = ("x (m)", "y (m)", "z (m)")


def plot_spoon_paths(
    trajectories: Sequence[FeedingTrajectories],
    path: str | Path,
    *,
    max_paths: int = 40,
    goal_box: Box = GOAL_BOX,
    mouth: Sequence[float] = tuple(MOUTH),
    goals: Sequence[Sequence[float]] | None = None,
    title: str | None = "Spoon paths: Sawyer (source) vs Jaco (target)",
    dpi: int = 120,
) -> Path:
    """Write a PNG with the spoon paths of each trajectory set in three 2-D projections.

    Each panel shows up to ``max_paths`` paths per set (start marked with a dot, end
    with a cross), the mouth and the goal box, in the world frame.

    Args:
        trajectories: one :class:`FeedingTrajectories` per arm (or per set to compare).
        path: output PNG file; its folder is created.
        max_paths: paths drawn per set (the first ones).
        goal_box: box drawn as the goal region.
        mouth: (3,) mouth position drawn as a star.
        goals: optional (n_goals, 3) true goals, drawn as diamonds.
        title: figure title, or ``None``.
        dpi: resolution.

    Returns:
        The path written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    if isinstance(trajectories, FeedingTrajectories):
        trajectories = [trajectories]
    if len(trajectories) == 0 or not all(isinstance(item, FeedingTrajectories) for item in trajectories):
        raise InvalidInputError("trajectories", "expected a non-empty sequence of FeedingTrajectories")
    max_paths = positive_int(max_paths, "max_paths")
    dpi = positive_int(dpi, "dpi")
    mouth_array = np.asarray(mouth, dtype=np.float64)
    if mouth_array.shape != (3,):
        raise InvalidInputError("mouth", f"expected shape (3,), got {mouth_array.shape}")
    goal_array = None if goals is None else as_float_array(goals, "goals", ndim=2)
    if goal_array is not None and goal_array.shape[1] != 3:
        raise InvalidInputError("goals", f"expected shape (n_goals, 3), got {goal_array.shape}")
    output = Path(path)
    if output.suffix.lower() != ".png":
        raise InvalidInputError("path", f"expected a .png file, got {output}")

    figure = Figure(figsize=(15, 5.2), layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(1, 3)
    for axis, (first, second, view) in zip(axes, _PROJECTIONS, strict=True):
        for index, trajectory_set in enumerate(trajectories):
            color = _ARM_COLORS.get(trajectory_set.arm, f"C{index + 2}")
            paths = trajectory_set.spoon_path[:max_paths]
            for number, spoon_path in enumerate(paths):
                axis.plot(
                    spoon_path[:, first],
                    spoon_path[:, second],
                    color=color,
                    alpha=0.35,
                    linewidth=0.9,
                    label=f"{trajectory_set.arm} ({len(paths)} paths)" if number == 0 else None,
                )
            axis.scatter(paths[:, 0, first], paths[:, 0, second], color=color, s=10, marker="o")
            axis.scatter(paths[:, -1, first], paths[:, -1, second], color=color, s=18, marker="x")
        low, high = goal_box.low, goal_box.high
        axis.add_patch(
            Rectangle(
                (low[first], low[second]),
                high[first] - low[first],
                high[second] - low[second],
                fill=False,
                edgecolor="black",
                linestyle="--",
                linewidth=1.2,
                label="goal box",
            )
        )
        axis.scatter(
            [mouth_array[first]],
            [mouth_array[second]],
            color="gold",
            edgecolor="black",
            s=160,
            marker="*",
            zorder=5,
            label="mouth",
        )
        if goal_array is not None:
            axis.scatter(
                goal_array[:, first],
                goal_array[:, second],
                color="black",
                s=22,
                marker="D",
                zorder=4,
                label="true goals",
            )
        axis.set_xlabel(_AXIS_LABELS[first])
        axis.set_ylabel(_AXIS_LABELS[second])
        axis.set_title(view)
        axis.set_aspect("equal", adjustable="datalim")
        axis.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    if title:
        figure.suptitle(title)
    output.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(output, dpi=dpi)
    return output
