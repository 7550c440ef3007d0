"""The project's own tasks, registered with gymnasium on import."""

import gymnasium

# id, entry point in env_server.tasks, time limit in steps
TASKS = (
    ("RobotGridWorld-v0", "grid_world:RobotGridWorldEnv", 100),
    ("Robot2DReach-v0", "robot_arm:Robot2DReachEnv", 100),
    ("RobotGrasp-v0", "grasp:RobotGraspEnv", 50),
    ("RobotGraspDiscrete-v0", "grasp:RobotGraspDiscreteEnv", 50),
)

for env_id, entry_point, max_episode_steps in TASKS:
    gymnasium.register(id=env_id, entry_point=f"env_server.tasks.{entry_point}", max_episode_steps=max_episode_steps)
