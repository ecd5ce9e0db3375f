# manami on the robot: a Zenoh router and the six services, each in its own container.
#   docker-compose build && docker-compose up -d          (everything, the learner too)
#   docker-compose up -d router audio range vision motion voice   (learner on a PC instead:
#                                                          deploy/docker/compose.pc.yml there)
#   docker-compose run --rm voices                        (make the voice files once)
#   docker-compose run --rm fetch-weights                 (DeepFace's weights, robot online)
#   MANAMI_ROBOT_HOST=raspberrypi.local docker-compose run --rm certs   (first: the identities, into
#                                 /etc/manami/certs, made with `sudo install -d -m 0700 -o 1000 -g 1000`)
# Mutual TLS with the router's access control: each service shows its own certificate, from
# /etc/manami/certs/robot/<service> (made by the certs step; docs/security.md, says where the CA
# key goes and how to add a PC).
# Host networking: the router is reachable on the robot's address at 7447 and the services meet it
# on loopback; no Docker bridge, whose multicast many setups drop (scouting is off anyway).
# The services run as uid 1000 (MANAMI_UID, MANAMI_GID: the user who owns ./state, made before the first
# up with `install -d -m 0700 state`), never root; each one gets the group of the devices it is given
# (audio and video as on Raspberry Pi OS and Debian; gpio's number is MANAMI_GPIO_GID: `getent group gpio`).
# The configuration is deploy/robot.toml; voices, weights and the learner's data are in ./state.
version: "3.8"

x-manami: &manami
  image: manami:latest
  build:
    context: .
    dockerfile: deploy/docker/Dockerfile
  network_mode: host
  restart: unless-stopped
  user: "${MANAMI_UID:-1000}:${MANAMI_GID:-1000}"
  # an init as PID 1: a service that crashes then ends (and is restarted) even under qemu-user,
  # whose re-raised SIGSEGV PID 1 itself would ignore, hanging instead
  init: true
  volumes:
    - ./deploy/robot.toml:/etc/manami/robot.toml:ro
    - ./state:/var/lib/manami
    - /etc/manami/certs/robot:/etc/manami/tls:ro
  environment:
    MANAMI_CONFIG: /etc/manami/robot.toml
    DEEPFACE_HOME: /var/lib/manami
  stop_grace_period: 10s

x-gpio: &gpio
  devices:
    - /dev/gpiomem:/dev/gpiomem
    - /dev/gpiochip0:/dev/gpiochip0
  group_add: ["${MANAMI_GPIO_GID:-997}"]

services:
  router:
    <<: *manami
    command: ["run", "router", "--listen", "tls/0.0.0.0:7447", "--config", "/etc/manami/robot.toml"]

  audio:
    <<: *manami
    command: ["run", "audio", "--config", "/etc/manami/robot.toml"]
    depends_on: [router]
    devices:
      - /dev/snd:/dev/snd
    group_add: [audio]

  range:
    <<: [*manami, *gpio]
    command: ["run", "range", "--config", "/etc/manami/robot.toml"]
    depends_on: [router]

  vision:
    <<: *manami
    command: ["run", "vision", "--config", "/etc/manami/robot.toml"]
    depends_on: [router]
    devices:
      - /dev/video0:/dev/video0
    group_add: [video]

  motion:
    <<: [*manami, *gpio]
    command: ["run", "motion", "--config", "/etc/manami/robot.toml"]
    depends_on: [router]

  voice:
    <<: *manami
    command: ["run", "voice", "--config", "/etc/manami/robot.toml"]
    depends_on: [router]
    devices:
      - /dev/snd:/dev/snd
    group_add: [audio]

  learner:
    <<: *manami
    command: ["run", "learner", "--config", "/etc/manami/robot.toml"]
    depends_on: [router, audio, range, vision, motion, voice]

  # one-off tools (profile "setup": not started by `up`)
  voices:
    <<: *manami
    profiles: ["setup"]
    restart: "no"
    command: ["voices", "--out", "/var/lib/manami/voices"]

  certs:
    <<: *manami
    profiles: ["setup"]
    restart: "no"
    volumes:
      - /etc/manami/certs:/etc/manami/certs
    command: ["certs", "--out", "/etc/manami/certs", "--robot", "${MANAMI_ROBOT_HOST:-raspberrypi.local}"]

  fetch-weights:
    <<: *manami
    profiles: ["setup"]
    restart: "no"
    command: ["vision", "fetch-weights", "--home", "/var/lib/manami"]
