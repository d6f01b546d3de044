"""Trajectories, arena and objects of a recording as a PNG (the kind of picture of the paper's
Figures 3 and 7): ``led-ros plot-bag FILE [--out PNG]``.

What is drawn comes from the recording alone, so it works the same for led_ros's own recordings,
for ``ros2 bag record`` and for the ``record`` node:

* ``odom`` (needed): the robot's path, coloured from the start (dark) to the end (light), with the
  start pose (a circle and a heading tick) and the final pose (a cross);
* ``markers`` (optional): the arena's walls and the cylinders, in their marker colours; a recording
  has one episode per marker array the sim published at a reset;
* ``episode/result`` (optional): each panel's title (trial, fitness, steps, how it ended).

For arenas of at most 2 m (exploration) the 10 x 10 cm cells the path visited are shaded: their
number is the exploration fitness.  One panel per episode, at most ``max_panels``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from led_ros.bags.reader import Bag, BagError, open_bag, stamp_ns
from led_ros.errors import UsageError

__all__ = ["PlotEpisode", "default_output", "episodes", "plot_bag"]

NEEDS = {
    "odom": ("nav_msgs/msg/Odometry",),
    "markers": ("visualization_msgs/msg/MarkerArray",),
    "episode/result": ("diagnostic_msgs/msg/DiagnosticArray",),
}
OPTIONAL = ("markers", "episode/result")
_DELETEALL, _LINE_STRIP, _CYLINDER = 3, 4, 3  # visualization_msgs/Marker constants (action, type, type)


@dataclass
class PlotEpisode:
    poses: list[tuple[float, float, float]] = field(default_factory=list)
    walls: list[np.ndarray] = field(default_factory=list)
    cylinders: list[tuple[float, float, float, tuple[float, float, float]]] = field(default_factory=list)
    result: dict | None = None
    start_ns: int | None = None


def _yaw(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


Cylinder = tuple[float, float, float, tuple[float, float, float]]  # centre x, y, radius, colour


def _arena(markers: Any) -> tuple[list[np.ndarray], list[Cylinder]]:
    walls: list[np.ndarray] = []
    cylinders: list[Cylinder] = []
    for marker in markers.markers:
        if marker.action == _DELETEALL:
            walls, cylinders = [], []
            continue
        if marker.type == _LINE_STRIP and marker.points:
            walls.append(np.array([[p.x, p.y] for p in marker.points]))
        elif marker.type == _CYLINDER:
            c = marker.color
            cylinders.append((marker.pose.position.x, marker.pose.position.y, marker.scale.x / 2.0,
                              (c.r, c.g, c.b)))
    return walls, cylinders


def episodes(bag: Bag, namespace: str | None = None) -> list[PlotEpisode]:
    """The recording cut into episodes: a new one at each marker array (a reset), results attached."""
    from led_ros.messages import result_from_msg

    topics = bag.require(NEEDS, namespace, optional=OPTIONAL)
    names = {topic: name for name, topic in topics.items()}
    out: list[PlotEpisode] = []
    current = PlotEpisode()
    for message, msg in bag.decoded(topics.values()):
        kind = names[message.topic]
        if kind == "markers":
            if current.poses or current.result is not None:
                out.append(current)
            current = PlotEpisode()
            current.walls, current.cylinders = _arena(msg)
        elif kind == "odom":
            if current.result is not None:  # odom after a result without a new arena: another episode
                out.append(current)
                current = PlotEpisode(walls=current.walls, cylinders=current.cylinders)
            p = msg.pose.pose
            current.poses.append((p.position.x, p.position.y, _yaw(p.orientation)))
            if current.start_ns is None:
                current.start_ns = stamp_ns(msg.header.stamp)
        else:
            try:
                current.result = result_from_msg(msg)
            except ValueError:  # not a result of ours: plotted without its numbers
                current.result = {}
    if current.poses or current.result is not None:
        out.append(current)
    out = [e for e in out if e.poses]
    if not out:
        raise BagError(f"{bag.path}: its odom topic holds no messages, there is no trajectory to plot")
    return out


def default_output(path: Path | str) -> Path:
    """``<bag directory>.png`` beside a bag directory, ``<file>.png`` beside an .mcap file."""
    path = Path(path)
    return path.with_suffix(".png") if path.suffix == ".mcap" else path.parent / f"{path.name}.png"


def _title(episode: PlotEpisode, index: int) -> str:
    r = episode.result or {}
    if "fitness" in r:
        parts = [f"trial {r.get('trial', '?')} (set {r.get('trial_seed', '?')})",
                 f"fitness {r['fitness']:.3g}", f"{r.get('steps', len(episode.poses) - 1)} steps"]
        if r.get("reason") and r["reason"] != "truncated":
            parts.append(str(r["reason"]))
        return ", ".join(parts)
    return f"episode {index + 1}: {len(episode.poses)} poses"


def _draw(ax: Any, episode: PlotEpisode, index: int) -> None:
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle, Rectangle

    xy = np.array([(x, y) for x, y, _ in episode.poses])
    points = [xy]
    for wall in episode.walls:
        ax.plot(wall[:, 0], wall[:, 1], color="0.35", lw=1.5, zorder=2)
        points.append(wall)
    size = None
    if episode.walls:
        allwall = np.vstack(episode.walls)
        size = float(max(np.ptp(allwall[:, 0]), np.ptp(allwall[:, 1])))
    if size is not None and size <= 2.0:  # exploration: shade the 10 cm cells visited
        x0, y0 = np.vstack(episode.walls).min(axis=0)
        cells = {(int((x - x0) // 0.1), int((y - y0) // 0.1)) for x, y in xy}
        n = int(round(size / 0.1))
        for i, j in cells:
            if 0 <= i < n and 0 <= j < n:
                ax.add_patch(Rectangle((x0 + 0.1 * i, y0 + 0.1 * j), 0.1, 0.1, color="#d9e8f5", lw=0, zorder=0))
        for k in range(1, n):
            ax.axvline(x0 + 0.1 * k, color="0.9", lw=0.5, zorder=1)
            ax.axhline(y0 + 0.1 * k, color="0.9", lw=0.5, zorder=1)
    for cx, cy, r, colour in episode.cylinders:
        ax.add_patch(Circle((cx, cy), r, color=colour, zorder=3))
        points.append(np.array([[cx - r, cy - r], [cx + r, cy + r]]))
    if len(xy) > 1:
        segments = np.stack([xy[:-1], xy[1:]], axis=1)
        # An (N, 2, 2) array, as matplotlib's documentation allows; its stubs ask for a sequence.
        lines = LineCollection(segments, cmap="viridis", lw=1.4, zorder=4)  # type: ignore[arg-type]
        lines.set_array(np.linspace(0.0, 1.0, len(segments)))
        ax.add_collection(lines)
    x, y, th = episode.poses[0]
    span = float(max(np.ptp(np.vstack(points)[:, 0]), np.ptp(np.vstack(points)[:, 1]), 0.2))
    tick = 0.04 * span
    ax.plot([x], [y], "o", ms=6, mfc="white", mec="black", zorder=5)
    ax.plot([x, x + tick * math.cos(th)], [y, y + tick * math.sin(th)], color="black", lw=1.5, zorder=5)
    xe, ye, the = episode.poses[-1]
    ax.plot([xe], [ye], "x", ms=7, mew=2, color="crimson", zorder=6)
    ax.plot([xe, xe + tick * math.cos(the)], [ye, ye + tick * math.sin(the)], color="crimson", lw=1.5, zorder=6)
    everything = np.vstack(points)
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    margin = 0.05 * max(float((hi - lo).max()), 0.2)
    if size is not None and size > 2.0:  # a large arena: zoom on the objects and the path
        keep = [xy] + [np.array([[cx - r, cy - r], [cx + r, cy + r]]) for cx, cy, r, _ in episode.cylinders]
        lo, hi = np.vstack(keep).min(axis=0), np.vstack(keep).max(axis=0)
        margin = 0.15 * max(float((hi - lo).max()), 0.3)
    ax.set_xlim(lo[0] - margin, hi[0] + margin)
    ax.set_ylim(lo[1] - margin, hi[1] + margin)
    ax.set_aspect("equal")
    ax.set_title(_title(episode, index), fontsize=8)
    ax.tick_params(labelsize=7)
    ax.set_xlabel("x (m)", fontsize=7)
    ax.set_ylabel("y (m)", fontsize=7)


def plot_bag(path: Path | str, out: Path | str | None = None, namespace: str | None = None,
             max_panels: int = 12, title: str | None = None,
             warn: Callable[[str], None] | None = None) -> Path:
    """Draw the recording at ``path`` into a PNG; returns its path (default ``default_output``).

    ``warn`` receives a line per file that was cut short (what was recovered).
    """
    target = Path(out) if out is not None else default_output(path)
    if target.suffix.lower() != ".png":  # checked before any work, and what is printed is what is written
        if target.suffix:
            raise UsageError(f"--out {target}: plot-bag writes PNG files (.png), not {target.suffix}")
        target = target.with_suffix(".png")
    bag = open_bag(path)
    try:
        found = episodes(bag, namespace)
    except BagError as exc:  # one line, saying too what a cut-short file still held
        raise BagError("; ".join([str(exc), *bag.recovery_lines()])) from None
    for line in bag.recovery_lines():
        if warn is not None:
            warn(line)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise UsageError("plot-bag needs matplotlib (pip install matplotlib)") from None
    shown = found[:max_panels]
    cols = min(len(shown), 3)
    rows = math.ceil(len(shown) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.2 * rows + 0.4), squeeze=False)
    for index, (ax, episode) in enumerate(zip(axes.flat, shown)):
        _draw(ax, episode, index)
    for ax in list(axes.flat)[len(shown):]:
        ax.axis("off")
    heading = title or Path(path).name
    if len(found) > len(shown):
        heading += f" (first {len(shown)} of {len(found)} episodes)"
    fig.suptitle(heading, fontsize=10)
    fig.tight_layout()
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(target, dpi=110)
    except OSError as exc:
        raise UsageError(f"cannot write {target}: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
    return target
