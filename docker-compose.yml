# Starts the robot: a Zenoh router and the six services. Filled in with the hardware back-ends.
services: {}
