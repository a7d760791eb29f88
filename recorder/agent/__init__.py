"""Exploration agent: frontiers, map post-processing, bump detector, Theta*, follower."""
