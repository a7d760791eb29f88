"""Exploration, planner and follower parameters (explore_lite's names where they exist)."""

from __future__ import annotations

from dataclasses import dataclass

from replay.config import param


@dataclass
class ExploreConfig:
    """explore_lite frontier exploration and the paper's enhancements."""

    potential_scale: float = param(3.0, "α: weight of the distance (or path length) to a frontier",
                                   range=(0.0, None))
    gain_scale: float = param(1.0, "β: weight of the frontier size", range=(0.0, None))
    gain_measure: str = param("length", "the size β weighs: the frontier's length (per m, explore_lite), "
                              "or the unknown area (per m²) within gain_radius of it that it opens onto",
                              choices=("length", "area"))
    gain_radius: float = param(2.0, "gain_measure area: how far from the frontier unknown cells count (m)",
                               range=(0.05, 20.0))
    orientation_scale: float = param(0.0, "γ: weight of |turn angle| (orient enhancement)",
                                     range=(0.0, None))
    min_frontier_size: float = param(0.75, "frontiers shorter than this (m) are ignored",
                                     range=(0.0, None))
    preferred_frontier_size: float = param(0.0, "frontiers at least this long (m) are the goals while "
                                           "any is left; shorter ones, down to min_frontier_size, "
                                           "only after (0: no preference)", range=(0.0, None))
    tour_scale: float = param(0.0, "weight of the length (m) of a short tour from a frontier through every "
                              "other one, added to its cost, so that the goal is the first of a short "
                              "tour rather than the nearest (0: explore_lite's one-at-a-time ranking)",
                              range=(0.0, None))
    tour_cell: float = param(0.2, "tour_scale: the cell size (m) of the coarse map the tour's distances "
                             "are measured on", range=(0.05, 2.0))
    planner_frequency: float = param(1.0, "frontier re-evaluation rate (Hz)", range=(0.01, 100.0))
    stall_timeout: float = param(2.0, "after the recovery turn, frontiers still unreachable this long (s) "
                                 "are blacklisted", range=(0.0, None))
    noise_recovery: bool = param(True, "the last recovery, after the refresh turn and the forgotten bump "
                                 "marks: plan once more on the SLAM map with the robot's own trail "
                                 "(its SLAM poses, within robot_radius + one cell) and obstacle specks "
                                 "(speck_cells) set free, kept until that goal is reached")
    speck_cells: int = param(4, "noise_recovery: 8-connected groups of at most this many occupied cells "
                             "are left out (0: none)", range=(0, 100))
    trail_step: float = param(0.1, "noise_recovery: the trail keeps a SLAM pose each time the robot has "
                              "moved this far (m)", range=(0.01, 10.0))
    progress_timeout: float = param(30.0, "blacklist a goal after this long without progress (s)",
                                    range=(0.1, None))
    progress_min: float = param(0.1, "progress: the planned path to the goal got this much shorter than "
                                "its best so far (m)", range=(0.0, None))
    progress_radius: float = param(0.5, "goals this close share one progress clock (m), so goals that "
                                   "alternate cannot reset each other's", range=(0.0, None))
    goal_switch_margin: float = param(1.0, "the goal changes only to a frontier cheaper by this much "
                                      "(cost units)", range=(0.0, None))
    frontier_map: str = param("slam", "where frontiers are found: the SLAM map with bump marks, or the "
                              "post-processed planning map (expand's pooled map)", choices=("slam", "planning"))
    use_path_cost: bool = param(False, "orient: cost uses planned path length, not straight distance")
    expand: bool = param(False, "expand: max-pool to 0.1 m and grow obstacles by one cell")
    bump: bool = param(False, "bump: mark the cell ahead occupied when forward makes no progress")
    bump_window: float = param(1.0, "bump: time with forward commanded and no motion (s)",
                               range=(0.1, None))
    bump_min_motion: float = param(0.05, "bump: SLAM motion below this over the window (m) is a bump",
                                   range=(0.0, None))
    bump_ahead: float = param(0.25, "bump: the marked point lies this far ahead of the robot's centre (m)",
                              range=(0.0, 2.0))
    bump_ttl: float = param(20.0, "bump: a mark is forgotten this long after it was made (s)",
                            range=(0.1, None))
    blacklist_radius: float = param(0.25, "frontiers whose centroid is this close to a blacklisted goal "
                                    "are skipped (m; explore_lite: 5 cells)", range=(0.0, None))


@dataclass
class PlannerConfig:
    """Theta* on the (post-processed) exploration map."""

    algorithm: str = param("theta_star", "path planner", choices=("theta_star", "a_star"))
    frequency: float = param(5.0, "replanning rate (Hz)", range=(0.01, 100.0))
    unknown_cost: float = param(2.0, "cost multiplier for travelling through unknown cells",
                                range=(1.0, None))
    robot_radius: float = param(0.2, "the body's radius: obstacles are inflated by it (m)",
                                range=(0.0, 2.0))
    clearance: float = param(0.05, "extra distance kept from obstacles beyond robot_radius (m)",
                             range=(0.0, 1.0))
    band_detour: float = param(1.5, "a narrower clearance band's path is taken when the wider band's "
                               "costs more than this times its cost (1: the shortest path; a large "
                               "value: the widest band with a path)", range=(1.0, None))
    heuristic_weight: float = param(0.98, "Theta* heuristic = this × grid distance to goal; "
                                    "1 is fastest, 1/1.0824 never overestimates a straight line",
                                    range=(0.5, 1.0))


@dataclass
class FollowerConfig:
    """Discrete-action path follower with look-around and tracking-loss recovery."""

    heading_tolerance_deg: float = param(5.0, "go forward when |heading error| is below this",
                                         range=(0.0, 180.0))
    look_around: bool = param(True, "turn 360° left at the start")
    waypoint_tolerance: float = param(0.15, "a path point counts as reached within this (m)",
                                      range=(0.0, None))
    recovery_forward: float = param(0.5, "recovery: forward time between the two 180° turns (s)",
                                    range=(0.0, None))
    commit_deviation: float = param(0.05, "a point reached in heading is driven to while the new path's "
                                    "points on the way lie within this of the straight line to it (m)",
                                    range=(0.0, None))
    lost_turn_radius: float = param(0.5, "a turn in place that lost tracking is taken the other way "
                                    "round within this distance (m) of where it was lost; 0: never",
                                    range=(0.0, None))
    relapse_limit: int = param(5, "tracking lost again within 1 s of coming back this many times in a row: "
                               "the recovery then runs to its end before the path is followed again "
                               "(0: never)", range=(0, None))
    reversal_limit: int = param(4, "a turn in place about to reverse (left after right or right after left, "
                                "tick after tick) for this many times in a row keeps its direction "
                                "instead, until the robot faces its target or has no path (0: never)",
                                range=(0, None))
