"""router: a Zenoh router in a Python process; the robot's meeting point for every service."""
