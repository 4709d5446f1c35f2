"""Perception: from an RGB-D frame and a prompt to the target mask, its occlusion level, and the clouds and
grids in the task frame that the planners read."""
