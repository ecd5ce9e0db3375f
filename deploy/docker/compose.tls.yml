# The robot over mutual TLS, the router with its access control (docs/security.md):
#   docker-compose -f docker-compose.yml -f deploy/docker/compose.tls.yml up -d router audio range vision motion voice
# The robot's identity (the robot/ folder of `manami certs`) is in /etc/manami/tls on the robot,
# mounted read-only. Every service is a client of the router over TLS; the router accepts TLS only.
# The learner runs on the PC, as the learner's identity: deploy/docker/compose.pc-tls.yml there.
version: "3.8"

x-tls: &tls
  volumes:
    - /etc/manami/tls:/etc/manami/tls:ro
  environment:
    MANAMI__BUS__TLS__DIR: /etc/manami/tls
    MANAMI__BUS__CONNECT: '["tls/127.0.0.1:7447"]'

services:
  router:
    <<: *tls
    command: ["run", "router", "--listen", "tls/0.0.0.0:7447", "--config", "/etc/manami/robot.toml"]
    environment:
      MANAMI__BUS__TLS__DIR: /etc/manami/tls
      MANAMI__ROUTER__ACCESS_CONTROL: /opt/manami/deploy/zenoh/router-tls.json5
  audio: *tls
  range: *tls
  vision: *tls
  motion: *tls
  voice: *tls
