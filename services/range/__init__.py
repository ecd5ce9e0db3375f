"""range: the distance to the person (HC-SR04 ultrasonic sensor on the robot)."""
