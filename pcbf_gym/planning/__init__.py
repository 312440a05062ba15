"""Planning: global paths on 2D occupancy maps (RRT* via OMPL) and local targets."""

from __future__ import annotations
