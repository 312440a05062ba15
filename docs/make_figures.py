#!/usr/bin/env python
"""Draw the figures of the method page (``docs/figures/*.png``) with the library itself.

Usage (from the repository root, a few seconds)::

    MUJOCO_GL=egl python docs/make_figures.py
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.patches import Circle, Rectangle

import pcbf_gym  # noqa: F401  (registers the environments)
from pcbf_gym.cbf import CBFQP, Vessel
from pcbf_gym.planning import Mariner
from pcbf_gym.utils.frames import to_body, to_world

SEMI_AXES = (0.5, 0.3, 0.2)
OBSTACLE = "#9c7b5c"


def save(fig: plt.Figure, path: Path) -> None:
    """Lay out, write and close one figure."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def draw_obstacles(ax: plt.Axes, world) -> None:
    """The world's cylinders and boxes, filled, above the contours."""
    for o in world.obstacles:
        if hasattr(o, "radius"):
            ax.add_patch(Circle(o.center, o.radius, color=OBSTACLE, alpha=0.6, zorder=3))
        else:
            hx, hy = o.half_size
            xy = (o.center[0] - hx, o.center[1] - hy)
            ax.add_patch(Rectangle(xy, 2 * hx, 2 * hy, color=OBSTACLE, alpha=0.6, zorder=3))


def first_scan(env_id: str, world_id: int | None = None):
    """The LiDAR hits (body frame, m), pose and world after a reset."""
    env = gym.make(env_id)
    options = None if world_id is None else {"world_id": world_id}
    obs, info = env.reset(seed=0, options=options)
    points_b = np.asarray(info["points_b"], dtype=np.float64)
    world, origin = env.unwrapped.world, np.asarray(env.unwrapped.cloud_origin_b)
    env.close()
    return points_b, np.asarray(info["pose"]), np.asarray(obs["goal"]), world, origin


def vessel_shapes(out: Path) -> None:
    """The Vessel's boundary alpha = 1 and margin alpha = beta for orders d = 1, 2, 4."""
    fig, ax = plt.subplots(figsize=(5.5, 4))
    xs = np.linspace(-0.9, 0.9, 361)
    x, y = np.meshgrid(xs, xs)
    a, b, _ = SEMI_AXES
    for d, color in ((1, "C0"), (2, "C1"), (4, "C2")):
        alpha = np.abs(x / a) ** (2 * d) + np.abs(y / b) ** (2 * d)
        ax.contour(x, y, alpha, levels=[1.0], colors=color, linewidths=2)
        ax.contour(x, y, alpha, levels=[1.5], colors=color, linewidths=1, linestyles="--")
        ax.plot([], [], color=color, lw=2, label=f"d = {d}")
    ax.plot([], [], "k--", lw=1, label=r"$\alpha = \beta = 1.5$")
    ax.plot(0, 0, "k+", ms=10)
    ax.set(xlabel="x (m, body frame, forward)", ylabel="y (m, body frame, left)", aspect="equal")
    ax.set_title("Vessel boundary $\\alpha = 1$, semi-axes (0.5, 0.3) m")
    ax.legend(loc="upper right", fontsize=8)
    save(fig, out / "vessel_shapes.png")


def vessel_level_sets(out: Path) -> None:
    """The barrier h over robot positions (heading fixed), one scan of paper world 0."""
    points_b, pose, _, world, origin = first_scan("pcbf_gym/Go2Nav-v0", world_id=0)
    points_w = to_world(points_b, pose)
    vessel = Vessel(semi_axes=SEMI_AXES, center_b=tuple(origin))
    xs = np.linspace(-5.5, 5.5, 221)
    ys = np.linspace(-5.5, 5.5, 221)
    h = np.empty((ys.size, xs.size))
    for i, py in enumerate(ys):
        for j, px in enumerate(xs):
            h[i, j] = vessel(to_body(points_w, np.array([px, py, pose[2]]))).h
    fig, ax = plt.subplots(figsize=(6.2, 5.4))
    draw_obstacles(ax, world)
    cs = ax.contourf(xs, ys, h, levels=[0.0, 0.5, 2.0, 8.0, 32.0], cmap="Blues_r", extend="max")
    ax.contourf(xs, ys, h, levels=[h.min() - 1.0, 0.0], colors=["#d62728"], alpha=0.5)
    ax.contour(xs, ys, h, levels=[0.0], colors="#d62728", linewidths=1.5)
    ax.scatter(points_w[:, 0], points_w[:, 1], s=2, c="k", label="LiDAR hits (one scan)")
    ax.plot(*pose[:2], "g^", ms=9, label="robot at the scan")
    cbar = fig.colorbar(cs, ax=ax, shrink=0.8)
    cbar.set_label("h (robot heading +x)")
    ax.plot([], [], "s", color="#d62728", alpha=0.5, label="h < 0: unsafe")
    ax.set(xlim=(-5.5, 5.5), ylim=(-5.5, 5.5), aspect="equal")
    ax.set(xlabel="x (m, world)", ylabel="y (m, world)")
    ax.set_title("Vessel barrier h of one point cloud, paper world 0")
    ax.legend(loc="upper left", fontsize=7)
    save(fig, out / "vessel_level_sets.png")


def cbf_qp(out: Path) -> None:
    """The CBF-QP in the (vx, vy) plane for a point ahead: the half-plane and the solution."""
    vessel = Vessel(semi_axes=SEMI_AXES)
    r = vessel(np.array([[0.75, 0.0, 0.0]]))
    qp = CBFQP(gamma=2.0, weights=(1.0, 1.1, 1.2))
    u_ref = np.array([0.9, 0.4, 0.0])
    u, _ = qp.solve(u_ref, r.h, r.grad)
    fig, ax = plt.subplots(figsize=(5, 4.2))
    vx = np.linspace(-1, 1, 201)
    gx, gy = np.meshgrid(vx, vx)
    lhs = r.grad[0] * gx + r.grad[1] * gy + r.grad[2] * u_ref[2] + 2.0 * r.h
    ax.contourf(gx, gy, lhs, levels=[-1e9, 0.0], colors=["#d62728"], alpha=0.3)
    ax.contour(gx, gy, lhs, levels=[0.0], colors="#d62728")
    ax.annotate("", u[:2], u_ref[:2], arrowprops={"arrowstyle": "->", "color": "k"})
    ax.plot(*u_ref[:2], "ko", label="$u_{ref}$ (performance controller)")
    ax.plot(*u[:2], "g*", ms=14, label="$u^*$ (CBF-QP)")
    ax.plot([], [], "s", color="#d62728", alpha=0.3, label=r"$L_g h\,u < -\gamma h$")
    ax.set(xlabel="$v_x$ (m/s)", ylabel="$v_y$ (m/s)", aspect="equal", xlim=(-1, 1), ylim=(-1, 1))
    ax.set_title(f"one obstacle point 0.75 m ahead (h = {r.h:.2f})")
    ax.legend(loc="lower left", fontsize=8)
    save(fig, out / "cbf_qp.png")


def mariner_needles(out: Path) -> None:
    """One Mariner update in front of the ablation wall: scaled needles, the chosen tip."""
    points_b, _, goal_b, _, origin = first_scan("pcbf_gym/Go2NavWall-v0")
    shift = np.array([1.8, 0.9, 0.0])  # the wall face 1 m ahead, its left end 0.3 m left
    cloud = points_b - shift - origin
    target = goal_b - shift[:2]
    r = Mariner()(cloud, target)
    fig, ax = plt.subplots(figsize=(6, 5))
    for k, (tip, ok) in enumerate(zip(r.tips_b, r.valid, strict=True)):
        color = "C0" if ok else "0.6"
        ax.plot([0, tip[0]], [0, tip[1]], color=color, lw=2.5 if k == r.index else 0.8)
    ax.scatter(cloud[:, 0], cloud[:, 1], s=3, c="k", label="LiDAR hits (wall)")
    ax.plot(*target[:2], "r*", ms=14, label="target (goal)")
    if r.subgoal_b is not None:
        ax.plot(*r.subgoal_b[:2], "go", ms=9, label="chosen tip: the subgoal")
    ax.plot([], [], color="C0", label="valid needle ($s_i \\geq s_{min}$)")
    if not r.valid.all():
        ax.plot([], [], color="0.6", label="too short ($s_i < s_{min}$)")
    ax.set(xlabel="x (m, body frame)", ylabel="y (m, body frame)", aspect="equal")
    ax.set(xlim=(-3.5, 4.5), ylim=(-3.5, 3.5))
    ax.set_title("Mariner: 100 needles, each grown until a point touches it")
    ax.legend(loc="lower left", fontsize=7)
    save(fig, out / "mariner_needles.png")


def main(argv: list[str] | None = None) -> int:
    """Draw every figure into ``--out``."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "figures")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for draw in (vessel_shapes, vessel_level_sets, cbf_qp, mariner_needles):
        draw(args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
