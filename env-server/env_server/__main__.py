from .cli import main  # cli sets MUJOCO_GL before anything imports mujoco

main()
