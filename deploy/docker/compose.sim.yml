# The robot's containers with simulated back-ends, on a machine without its hardware
# (deploy/check-image.sh runs it with podman):
#   docker-compose -f docker-compose.yml -f deploy/docker/compose.sim.yml up -d
# Every service takes its simulated back-end through the environment, a simulated participant
# answers, and the learner stops after MANAMI_STEPS steps (and is not started again). No device
# of the host is passed in: each one the robot's file names is /dev/null here. The variables:
#   MANAMI_IMAGE  the image (manami:latest)         MANAMI_STATE  the state folder (./state)
#   MANAMI_PORT   the router's port on loopback     MANAMI_ROBOT  the robot's name (manami)
#   MANAMI_STEPS  the learner's steps (5)       MANAMI_CERTS  the identities (/etc/manami/certs, of `manami certs`)
# Over mutual TLS with the router's access control, as the robot runs.
version: "3.8"

x-sim-environment: &sim-environment
  MANAMI__ROBOT: ${MANAMI_ROBOT:-manami}
  MANAMI__BUS__CONNECT: '["tls/127.0.0.1:${MANAMI_PORT:-7447}"]'
  MANAMI__AUDIO__BACKEND: simulated
  MANAMI__AUDIO__OPTIONS: "{}"
  MANAMI__RANGE__BACKEND: simulated
  MANAMI__RANGE__OPTIONS: "{}"
  MANAMI__VISION__BACKEND: simulated
  MANAMI__VISION__OPTIONS: "{}"
  MANAMI__MOTION__BACKEND: simulated
  MANAMI__MOTION__OPTIONS: "{}"
  MANAMI__VOICE__BACKEND: simulated
  MANAMI__VOICE__OPTIONS: "{}"

x-sim: &sim
  image: ${MANAMI_IMAGE:-manami:latest}
  volumes:
    - ${MANAMI_STATE:-./state}:/var/lib/manami
    - ${MANAMI_CERTS:-/etc/manami/certs}/robot:/etc/manami/tls:ro
  environment: *sim-environment

services:
  router:
    <<: *sim
    command: ["run", "router", "--listen", "tls/127.0.0.1:${MANAMI_PORT:-7447}", "--config", "/etc/manami/robot.toml"]
  audio:
    <<: *sim
    devices: ["/dev/null:/dev/snd"]
  range:
    <<: *sim
    devices: ["/dev/null:/dev/gpiomem", "/dev/null:/dev/gpiochip0"]
  vision:
    <<: *sim
    devices: ["/dev/null:/dev/video0"]
  motion:
    <<: *sim
    devices: ["/dev/null:/dev/gpiomem", "/dev/null:/dev/gpiochip0"]
  voice:
    <<: *sim
    devices: ["/dev/null:/dev/snd"]
  learner:
    <<: *sim
    restart: "no"
    environment:
      <<: *sim-environment
      MANAMI__LEARNER__STEPS: ${MANAMI_STEPS:-5}
      MANAMI__LEARNER__WAIT_FOR: '["audio", "range", "vision", "motion", "voice", "participant"]'
    depends_on: [participant]
  # the simulated person the simulated sensors hear and see
  participant:
    <<: *sim
    network_mode: host
    restart: unless-stopped
    init: true
    volumes:
      - ./deploy/robot.toml:/etc/manami/robot.toml:ro
      - ${MANAMI_STATE:-./state}:/var/lib/manami
      - ${MANAMI_CERTS:-/etc/manami/certs}/robot:/etc/manami/tls:ro
    environment:
      <<: *sim-environment
      MANAMI_CONFIG: /etc/manami/robot.toml
    command: ["run", "participant", "--config", "/etc/manami/robot.toml"]
    stop_grace_period: 10s
    depends_on: [router]
