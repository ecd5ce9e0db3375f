"""``manami perception``: how well the robot's senses do on a researcher's own labelled recordings."""
