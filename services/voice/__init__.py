"""voice: plays each action's words (the voice file) on the robot's speaker."""
