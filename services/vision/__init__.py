"""vision: the person's facial emotion (camera + DeepFace on the robot)."""
