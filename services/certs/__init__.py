"""Certificates for Zenoh's mutual TLS: one CA, the robot's identity and the learner's (``manami certs``)."""
