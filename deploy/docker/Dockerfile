# The manami image: every service of the robot, chosen by the command (manami run <service>).
# Build on the robot (64-bit Raspberry Pi OS; arm64) or anywhere with buildx:
#   docker-compose build            (from the repository's root; see docker-compose.yml)
# BASE: any Debian bookworm with Python 3.11 and its headers. deploy/check-image.sh builds one with
# debootstrap (python3, python3-venv, python3-dev) where no container registry can be reached.
ARG BASE=python:3.11-slim-bookworm

# The dependencies of manami, its robot extra and its security extra (`manami certs`, and each service
# checking that its certificate is its own), exported from the lock file (uv.lock: every version
# pinned, with its hashes) by uv, itself pinned by hash. Copied from this stage, they are compared by
# content: a pyproject.toml or uv.lock change that moves no robot dependency keeps the wheels' layer
# below (on an emulated arm64 build the wheels take a quarter of an hour).
FROM ${BASE} AS requirements
COPY deploy/uv-requirements.txt /tmp/
RUN python3 -m venv /opt/uv \
 && /opt/uv/bin/pip install --no-cache-dir --disable-pip-version-check -q --require-hashes --no-deps -r /tmp/uv-requirements.txt
COPY pyproject.toml uv.lock /tmp/lock/
RUN cd /tmp/lock \
 && /opt/uv/bin/uv export --frozen --no-emit-project --no-header --quiet --only-group build \
      --format requirements-txt -o /tmp/build-requirements.txt \
 && /opt/uv/bin/uv export --frozen --no-emit-project --no-dev --no-header --quiet \
      --extra robot --extra security --format requirements-txt -o /tmp/robot-requirements.txt

FROM ${BASE}

# PortAudio for PyAudio (built from source, hence gcc), espeak-ng for `manami voices`,
# alsa-utils for arecord/aplay when checking the sound devices, v4l-utils for the camera.
RUN apt-get update \
 && apt-get install -y --no-install-recommends \
      portaudio19-dev gcc libc6-dev espeak-ng alsa-utils v4l-utils \
 && rm -rf /var/lib/apt/lists/*

# A venv: the same on the python image and on a Debian base (whose system Python refuses pip).
RUN python3 -m venv /opt/venv
ENV PATH=/opt/venv/bin:$PATH

# the dependencies first, so a change to the code or to pyproject.toml's other tables reuses this layer.
# --no-deps: the files hold every dependency, locked, and pip checks each against its hash; the locked
# setuptools builds what has no wheel (--no-build-isolation: no newer one fetched for the build)
COPY --from=requirements /tmp/build-requirements.txt /tmp/robot-requirements.txt /tmp/
RUN pip install --no-cache-dir --disable-pip-version-check --require-hashes --no-deps -r /tmp/build-requirements.txt \
 && pip install --no-cache-dir --disable-pip-version-check --require-hashes --no-deps --no-build-isolation \
      -r /tmp/robot-requirements.txt \
 && rm /tmp/build-requirements.txt /tmp/robot-requirements.txt

WORKDIR /opt/manami
COPY pyproject.toml README.md ./
COPY protocol protocol
COPY services services
COPY deploy deploy
# manami itself, a real install (not editable), built with the locked setuptools
RUN pip install --no-cache-dir --disable-pip-version-check --no-deps --no-build-isolation .

# the catalogue and Zenoh configs are package data; voices, DeepFace weights and the learner's data
# live in the volume
ENV DEEPFACE_HOME=/var/lib/manami \
    PYTHONUNBUFFERED=1
# the services run as an unprivileged user, uid 1000 (a Raspberry Pi's first user, who owns ./state and
# the TLS identity on the robot); docker-compose.yml adds each service's device group (audio, video, gpio)
RUN useradd --uid 1000 --user-group --no-create-home --home-dir /var/lib/manami --shell /usr/sbin/nologin manami \
 && install -d -m 0700 -o manami -g manami /var/lib/manami
WORKDIR /var/lib/manami
VOLUME ["/var/lib/manami"]
USER manami
ENTRYPOINT ["manami"]
CMD ["--help"]
