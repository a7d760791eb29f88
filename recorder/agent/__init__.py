"""Exploration agent: frontiers, map post-processing, bump detector, Theta*, follower."""

from recorder.agent.actions import Action
from recorder.agent.bump import BumpDetector
from recorder.agent.explorer import Explorer, ScoredFrontier
from recorder.agent.follower import PathFollower
from recorder.agent.frontiers import Frontier, find_frontiers, frontier_cost
from recorder.agent.planner import AStar, Plan, PlanningMap, ThetaStar

__all__ = ["Action", "AStar", "BumpDetector", "Explorer", "Frontier", "PathFollower", "Plan",
           "PlanningMap", "ScoredFrontier", "ThetaStar", "find_frontiers", "frontier_cost"]
