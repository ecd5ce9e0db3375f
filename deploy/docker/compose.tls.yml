# The robot over mutual TLS, the router with its access control (docs/security.md):
#   docker-compose -f docker-compose.yml -f deploy/docker/compose.tls.yml up -d router audio range vision motion voice
# The robot's identities (the robot/ folder of `manami certs`) are in /etc/manami/tls on the robot,
# mounted read-only: each service shows its own, /etc/manami/tls/<service>. Every service is a client
# of the router over TLS; the router accepts TLS only, with access control made from the service table.
# The learner runs on the PC, as the learner's identity: deploy/docker/compose.pc-tls.yml there.
version: "3.8"

x-tls: &tls
  volumes:
    - /etc/manami/tls:/etc/manami/tls:ro

services:
  router:
    <<: *tls
    command: ["run", "router", "--listen", "tls/0.0.0.0:7447", "--config", "/etc/manami/robot.toml"]
    environment:
      MANAMI__BUS__TLS__DIR: /etc/manami/tls/router
  audio:
    <<: *tls
    environment:
      MANAMI__BUS__TLS__DIR: /etc/manami/tls/audio
      MANAMI__BUS__CONNECT: '["tls/127.0.0.1:7447"]'
  range:
    <<: *tls
    environment:
      MANAMI__BUS__TLS__DIR: /etc/manami/tls/range
      MANAMI__BUS__CONNECT: '["tls/127.0.0.1:7447"]'
  vision:
    <<: *tls
    environment:
      MANAMI__BUS__TLS__DIR: /etc/manami/tls/vision
      MANAMI__BUS__CONNECT: '["tls/127.0.0.1:7447"]'
  motion:
    <<: *tls
    environment:
      MANAMI__BUS__TLS__DIR: /etc/manami/tls/motion
      MANAMI__BUS__CONNECT: '["tls/127.0.0.1:7447"]'
  voice:
    <<: *tls
    environment:
      MANAMI__BUS__TLS__DIR: /etc/manami/tls/voice
      MANAMI__BUS__CONNECT: '["tls/127.0.0.1:7447"]'
