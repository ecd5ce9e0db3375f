# The learner on a PC, with the sensors and actuators on the robot:
#   MANAMI_ROBOT_HOST=192.168.1.20 docker-compose -f deploy/docker/compose.pc.yml up
# On the robot: docker-compose up -d router audio range vision motion voice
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
    command: ["run", "learner", "--config", "/etc/manami/pc.toml", "--mode", "client",
              "--connect", "tcp/${MANAMI_ROBOT_HOST:-manami.local}:7447"]
