"""The simulator's door: everything that calls PyBullet lives here (the world and its physics, the Panda and
its IK, the camera's optics, the object catalogue, the free-floating hand of the labeller and the benchmark,
the cell's drivers and the ground truth an operator in the sim knows). A test checks that no other module
imports PyBullet or reaches a world's raw client."""
