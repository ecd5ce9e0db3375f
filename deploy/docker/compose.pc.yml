# The learner on a PC, with the sensors and actuators on the robot, over mutual TLS:
#   MANAMI_ROBOT_HOST=raspberrypi.local docker-compose -f deploy/docker/compose.pc.yml up
# On the robot: docker-compose up -d router audio range vision motion voice
# The PC's identity (the pc/ folder of `manami certs`) is in /etc/manami/tls, mounted read-only;
# MANAMI_ROBOT_HOST must be a name the robot's certificate carries (`manami certs --robot HOST`).
version: "3.8"

services:
  learner:
    image: manami:latest
    build:
      context: ../..
      dockerfile: deploy/docker/Dockerfile
    restart: unless-stopped
    volumes:
      - ../pc.toml:/etc/manami/pc.toml:ro
      - ../../data:/var/lib/manami/data
      - /etc/manami/tls:/etc/manami/tls:ro
    command: ["run", "learner", "--config", "/etc/manami/pc.toml", "--mode", "client",
              "--connect", "tls/${MANAMI_ROBOT_HOST:-manami.local}:7447"]
