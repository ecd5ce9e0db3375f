"""motion: the arm servos (SG-90 on the robot) that perform each action's motion."""
