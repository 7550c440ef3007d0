"""The project's own tasks, registered with gymnasium on import."""

import gymnasium

gymnasium.register(
    id="RobotGridWorld-v0",
    entry_point="env_server.tasks.grid_world:RobotGridWorldEnv",
    max_episode_steps=100,
)
gymnasium.register(
    id="Robot2DReach-v0",
    entry_point="env_server.tasks.robot_arm:Robot2DReachEnv",
    max_episode_steps=100,
)
gymnasium.register(
    id="RobotGrasp-v0",
    entry_point="env_server.tasks.grasp:RobotGraspEnv",
    max_episode_steps=50,
)
gymnasium.register(
    id="RobotGraspDiscrete-v0",
    entry_point="env_server.tasks.grasp:RobotGraspDiscreteEnv",
    max_episode_steps=50,
)
