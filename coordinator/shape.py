"""What fixes the structure of the step's convex program (a new shape means a new build):
the key under which the planner keeps one backend per team shape. Pure."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ProblemShape:
    """Everything that fixes the structure of the program (a new shape means a new build)."""

    n: int
    m: int
    d: int
    formulation: str  # "sdp" | "socp"
    objective: str
    agent_agent: str | float
    network: bool  # the network LMI (eq. 7)
    coverage_ks: tuple[int, ...] | None
    coverage_method: str
    collision: bool
    band_caps: bool = True  # rows that can keep chosen agent-target pairs inside the band
    # (the planner builds them for the SDP only: n m cones triple the SOCP's solve time at n = 150)
    objective_tails: bool = False  # SDP, visibility metric: t bounds a second LMI on f_obj, g_obj
    link_cones: bool = False  # pair cones ||x_i - x_j + dx_i - dx_j|| <= cap (link caps, spanning-tree links)
