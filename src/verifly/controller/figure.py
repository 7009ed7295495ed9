"""The mission in one figure (matplotlib's Agg backend: no display needed).

A 3D view, a top view and a side view of the box of operation, the obstacles (those that
appeared during the flight in red, with the simulated time they were seen; removed ones
dashed), every planned path, the flown trajectory, and the speed over simulated time.
Drawn from what `run_reader.py` read back; never influences the flight.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict

import numpy as np

from verifly.controller.run_reader import MissionPicture, ObstacleTrack, Sample
from verifly.world import Vec3, ned_to_unreal

if TYPE_CHECKING:
    from matplotlib.artist import Artist
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d import Axes3D  # no stubs: Any to mypy, named for the reader


class _Style(TypedDict):
    face: str
    edge: str
    alpha: float


PATH_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf")


def _faces(lo: np.ndarray, hi: np.ndarray) -> list[list[tuple[float, float, float]]]:
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    c = [
        (x0, y0, z0),
        (x1, y0, z0),
        (x1, y1, z0),
        (x0, y1, z0),
        (x0, y0, z1),
        (x1, y0, z1),
        (x1, y1, z1),
        (x0, y1, z1),
    ]
    idx = [(0, 1, 2, 3), (4, 5, 6, 7), (0, 1, 5, 4), (2, 3, 7, 6), (1, 2, 6, 5), (0, 3, 7, 4)]
    return [[c[i] for i in f] for f in idx]


def _speed_timeline(
    ax: Axes, samples: Sequence[Sample], zero_s: float | None, velocity: float | None
) -> None:
    """Speed over simulated time since take-off: segments show as plateaus, stops as dips."""
    t0 = zero_s if zero_s is not None else (samples[0][0] if samples else 0.0)
    ts = [t - t0 for t, _, _ in samples if t >= t0]
    vs = [float(np.linalg.norm(v)) for t, _, v in samples if t >= t0]
    ax.plot(ts, vs, color="black", lw=1.4, label="speed")
    if velocity is not None:
        ax.axhline(
            velocity, color="#1f77b4", ls="--", lw=1.0, label=f"[fly] velocity {velocity:g} m/s"
        )
        ax.legend(loc="upper right", fontsize=8, frameon=False)
    ax.set_xlabel("simulated time after take-off (s)")
    ax.set_ylabel("speed (m/s)")
    ax.set_title("timeline: speed", fontsize=11)
    ax.grid(True, lw=0.3, alpha=0.5)


@dataclass(frozen=True)
class _Views:
    """The figure's axes and the box of operation (metres) every drawing step shares."""

    ax3: Axes3D  # 3D view
    top: Axes  # x-y
    side: Axes  # x-z
    lo: np.ndarray  # the box of operation's lower corner
    hi: np.ndarray  # and its upper one
    alpha_cm: float  # grid spacing

    @property
    def flat(self) -> tuple[tuple[Axes, tuple[int, int]], ...]:
        """The two 2D views with the axes (x-y, x-z) each shows."""
        return ((self.top, (0, 1)), (self.side, (0, 2)))

    def grid_m(self, p: Sequence[int]) -> np.ndarray:
        """A grid point in metres."""
        return self.lo + np.array(p, dtype=float) * self.alpha_cm / 100.0


def draw_figure(
    path: Path,
    *,
    title: str,
    subtitle: str,
    origin_cm: Vec3,
    upper_cm: Vec3,
    start_cm: Vec3,
    goal_cm: Vec3,
    alpha_cm: float,
    picture: MissionPicture,
    samples: Sequence[Sample],
    story: Sequence[str] = (),
    zero_s: float | None = None,
    velocity: float | None = None,
) -> Path:
    """One PNG: 3D view, top view (x-y) and side view (x-z) of the mission, in metres."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(17, 8.5), dpi=110)
    gs = fig.add_gridspec(
        3, 2, width_ratios=(1.0, 1.1), height_ratios=(1.0, 1.0, 0.45), hspace=0.45, wspace=0.08
    )
    views = _Views(
        ax3=fig.add_subplot(gs[:, 0], projection="3d"),
        top=fig.add_subplot(gs[0, 1]),
        side=fig.add_subplot(gs[1, 1]),
        lo=np.array(origin_cm) / 100.0,
        hi=np.array(upper_cm) / 100.0,
        alpha_cm=alpha_cm,
    )
    _speed_timeline(fig.add_subplot(gs[2, 1]), samples, zero_s, velocity)
    _draw_box_of_operation(views)
    for ob in picture.obstacles:
        _draw_obstacle(views, ob)
    handles = _draw_paths(views, picture.paths)
    handles += _draw_trajectory(views, samples, start_cm)
    _draw_marks(views, picture, start_cm, goal_cm)
    handles += _mark_handles(picture)
    _set_axes(views)
    fig.legend(
        handles=handles, loc="lower center", ncol=min(5, len(handles)), fontsize=9, frameon=False
    )
    _captions(fig, title, subtitle, story)
    fig.savefig(path)
    plt.close(fig)
    return path


def _draw_box_of_operation(views: _Views) -> None:
    """The box of operation's edges, dotted, in every view."""
    from matplotlib.patches import Rectangle

    o, u = views.lo, views.hi
    for f in _faces(o, u):
        xs, ys, zs = zip(*(f + [f[0]]), strict=True)
        views.ax3.plot(xs, ys, zs, color="#999999", lw=0.6, ls=":")
    for ax, (a, b) in views.flat:
        ax.add_patch(
            Rectangle(
                (o[a], o[b]), u[a] - o[a], u[b] - o[b], fill=False, ec="#999999", ls=":", lw=1.0
            )
        )


def _obstacle_style(ob: ObstacleTrack) -> _Style:
    """Red for an obstacle that appeared in flight, grey for one known at take-off."""
    if ob.appeared is not None:
        return {"face": "#d62728", "edge": "#8b0000", "alpha": 0.35}
    return {"face": "#7f7f7f", "edge": "#404040", "alpha": 0.25}


def _draw_obstacle(views: _Views, ob: ObstacleTrack) -> None:
    """One obstacle, clipped to the box of operation (none if outside it), and its name."""
    from matplotlib.patches import Rectangle
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    lo = np.clip(np.array(ob.box.min) / 100.0, views.lo, views.hi)
    hi = np.clip(np.array(ob.box.max) / 100.0, views.lo, views.hi)
    if np.any(hi <= lo):
        return
    st = _obstacle_style(ob)
    ls = "--" if ob.removed is not None else "-"
    poly = Poly3DCollection(
        _faces(lo, hi),
        facecolor=st["face"],
        edgecolor=st["edge"],
        alpha=st["alpha"],
        linewidths=0.5,
    )
    views.ax3.add_collection3d(poly)
    for ax, (a, b) in views.flat:
        ax.add_patch(
            Rectangle(
                (lo[a], lo[b]),
                hi[a] - lo[a],
                hi[b] - lo[b],
                fc=st["face"],
                ec=st["edge"],
                alpha=st["alpha"] + 0.15,
                ls=ls,
                lw=1.0,
            )
        )
    _label_obstacle(views.top, ob, lo, hi)


def _label_obstacle(top: Axes, ob: ObstacleTrack, lo: np.ndarray, hi: np.ndarray) -> None:
    """Its name in the top view: beside it with the time it appeared, or in its middle."""
    if ob.appeared is not None:
        when = ob.appeared_rel
        label = f"{ob.name}\nappeared t={when:.1f} s" if when is not None else ob.name
        top.annotate(
            label,
            (hi[0], (lo[1] + hi[1]) / 2),
            xytext=(4, 0),
            textcoords="offset points",
            ha="left",
            va="center",
            fontsize=8,
            color="#8b0000",
            zorder=6,
            bbox={"fc": "white", "ec": "none", "alpha": 0.8, "pad": 1},
        )
    else:
        top.annotate(
            ob.name,
            ((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2),
            ha="center",
            va="center",
            fontsize=7,
            color="#303030",
        )


def _draw_paths(
    views: _Views, paths: Sequence[tuple[str, Sequence[Sequence[int]]]]
) -> list[Artist]:
    """Every planned path, dashed, one colour each; their legend entries."""
    from matplotlib.lines import Line2D

    handles: list[Artist] = []
    for n, (label, pts) in enumerate(paths):
        colour = PATH_COLOURS[n % len(PATH_COLOURS)]
        p = np.array([views.grid_m(q) for q in pts])
        views.ax3.plot(p[:, 0], p[:, 1], p[:, 2], color=colour, ls="--", lw=1.6, zorder=4)
        views.top.plot(p[:, 0], p[:, 1], color=colour, ls="--", lw=1.6, zorder=4)
        views.side.plot(p[:, 0], p[:, 2], color=colour, ls="--", lw=1.6, zorder=4)
        views.top.plot(p[0, 0], p[0, 1], "o", color=colour, ms=4)
        handles.append(
            Line2D([], [], color=colour, ls="--", lw=1.6, label=f"{label}: {len(pts) - 1} moves")
        )
    return handles


def _draw_trajectory(views: _Views, samples: Sequence[Sample], start_cm: Vec3) -> list[Artist]:
    """The flown trajectory, thick and black; its legend entry (none if nothing flew)."""
    from matplotlib.lines import Line2D

    if not samples:
        return []
    traj = np.array([ned_to_unreal(p, start_cm) for _, p, _ in samples]) / 100.0
    views.ax3.plot(traj[:, 0], traj[:, 1], traj[:, 2], color="black", lw=3.0, alpha=0.8, zorder=2)
    views.top.plot(traj[:, 0], traj[:, 1], color="black", lw=3.0, alpha=0.8, zorder=2)
    views.side.plot(traj[:, 0], traj[:, 2], color="black", lw=3.0, alpha=0.8, zorder=2)
    return [Line2D([], [], color="black", lw=3.0, label="flown trajectory")]


def _draw_marks(views: _Views, picture: MissionPicture, start_cm: Vec3, goal_cm: Vec3) -> None:
    """Start, goal, where the drone stopped for a blocked path, and collisions."""
    start, goal = np.array(start_cm) / 100.0, np.array(goal_cm) / 100.0
    ax3, top, side = views.ax3, views.top, views.side
    for ax, (a, b) in views.flat:
        ax.plot(start[a], start[b], "^", color="#2ca02c", ms=11, mec="black")
        ax.plot(goal[a], goal[b], "*", color="gold", ms=16, mec="black")
    ax3.scatter(*start, marker="^", s=90, color="#2ca02c", edgecolor="black", depthshade=False)
    ax3.scatter(*goal, marker="*", s=180, color="gold", edgecolor="black", depthshade=False)
    for point, _label in picture.stops:
        q = views.grid_m(point)
        top.plot(q[0], q[1], "X", color="magenta", ms=11, mec="black")
        side.plot(q[0], q[2], "X", color="magenta", ms=11, mec="black")
        ax3.scatter(*q, marker="X", s=110, color="magenta", edgecolor="black", depthshade=False)
    for c in picture.collisions:
        q = np.array(ned_to_unreal(c, start_cm)) / 100.0
        top.plot(q[0], q[1], "x", color="red", ms=14, mew=3)


def _mark_handles(picture: MissionPicture) -> list[Artist]:
    """Legend entries for the marks and the obstacles' colours (stops, removals if any)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles: list[Artist] = [
        Line2D([], [], marker="^", color="#2ca02c", mec="black", ls="", ms=10, label="start"),
        Line2D([], [], marker="*", color="gold", mec="black", ls="", ms=14, label="goal"),
        Patch(fc="#7f7f7f", ec="#404040", alpha=0.4, label="obstacle known at take-off"),
        Patch(fc="#d62728", ec="#8b0000", alpha=0.5, label="obstacle that appeared in flight"),
    ]
    if picture.stops:
        handles.append(
            Line2D(
                [],
                [],
                marker="X",
                color="magenta",
                mec="black",
                ls="",
                ms=10,
                label="drone stopped here: path blocked",
            )
        )
    if any(ob.removed is not None for ob in picture.obstacles):
        handles.append(Patch(fc="none", ec="#404040", ls="--", label="removed / moved away"))
    return handles


def _set_axes(views: _Views) -> None:
    """Limits, labels, titles and the 3D view's angle."""
    o, u, ax3, top, side = views.lo, views.hi, views.ax3, views.top, views.side
    ax3.set_xlim(o[0], u[0])
    ax3.set_ylim(o[1], u[1])
    ax3.set_zlim(o[2], u[2])
    ax3.set_box_aspect(tuple(u - o))
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("z up (m)")
    ax3.view_init(elev=28, azim=-60)
    ax3.set_title("3D view", fontsize=11)
    _flat_view(top, (o[0] - 1, u[0] + 1), (o[1] - 1, u[1] + 5), "y (m)", "top view (x-y)")
    _flat_view(side, (o[0] - 1, u[0] + 1), (o[2] - 1, u[2] + 1), "z up (m)",
               "side view (x-z): how high it flew")  # fmt: skip


def _flat_view(ax: Any, xlim: tuple[float, float], ylim: tuple[float, float], ylabel: str,
               title: str) -> None:  # fmt: skip
    """A 2D view against x, to scale, with a light grid."""
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=11)
    ax.grid(True, lw=0.3, alpha=0.5)


def _captions(fig: Figure, title: str, subtitle: str, story: Sequence[str]) -> None:
    """Title, subtitle and the story box (what happened, when)."""
    if story:
        fig.text(
            0.015,
            0.86,
            "what happened (simulated time after take-off)\n" + "\n".join(story),
            ha="left",
            va="top",
            fontsize=9,
            family="monospace",
            bbox={"fc": "#f7f7f7", "ec": "#cccccc", "pad": 6},
        )
    fig.suptitle(title, fontsize=14, fontweight="bold", y=0.985)
    fig.text(0.5, 0.935, subtitle, ha="center", fontsize=10)
    fig.subplots_adjust(left=0.02, right=0.98, top=0.9, bottom=0.12)
