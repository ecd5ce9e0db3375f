# The learner on a PC over mutual TLS, as the learner's identity (docs/security.md):
#   MANAMI_ROBOT_HOST=raspberrypi.local docker-compose -f deploy/docker/compose.pc.yml -f deploy/docker/compose.pc-tls.yml up
# The PC's identity (the pc/ folder of `manami certs`) is in /etc/manami/tls, mounted read-only.
# MANAMI_ROBOT_HOST must be a name the robot's certificate carries (`manami certs --robot HOST`).
version: "3.8"

services:
  learner:
    volumes:
      - /etc/manami/tls:/etc/manami/tls:ro
    environment:
      MANAMI__BUS__TLS__DIR: /etc/manami/tls
    command: ["run", "learner", "--config", "/etc/manami/pc.toml", "--mode", "client",
              "--connect", "tls/${MANAMI_ROBOT_HOST:-manami.local}:7447"]
