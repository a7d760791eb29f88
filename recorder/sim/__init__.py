"""The simulated world: procedural apartments, the pybullet robot and camera, ground truth."""

from recorder.sim.generator import generate_apartment
from recorder.sim.gtmap import ground_truth_map
from recorder.sim.scene import SceneError, SceneSpec
from recorder.sim.world import World, world_from_config

__all__ = ["generate_apartment", "ground_truth_map", "SceneError", "SceneSpec", "World", "world_from_config"]
