"""Planning: the Planner interface and its registry, the gripper's grasps and collision check, the analytic
antipodal planner and the learned planners on their grid around the target."""
