#!/usr/bin/env bash
# Build the manami image for amd64 and arm64 (emulated) with podman, check the robot extra's wheels
# and the emotion models in it, and run the robot from docker-compose.yml in it with simulated
# back-ends: a learning session of --steps steps whose step log lands in the state volume, then
# `docker-compose down`, which must stop every container within its grace period.
#
#   deploy/check-image.sh [--arch amd64,arm64] [--steps 5] [--vision-timeout 600] [--no-cache]
#   (as root; make image. --no-cache: build every layer again, for the cold figures)
#
# For machines without a Docker engine or a reachable container registry (Debian, root, with or
# without systemd). It sets up what it needs, each time only what is missing:
#   - apt: podman runc catatonit qemu-user-static binfmt-support debootstrap docker-compose;
#   - the binfmt_misc mount and qemu-aarch64's entry (arm64 binaries run under qemu-user);
#   - a containers.conf of its own (CONTAINERS_CONF, under the output folder; the machine's
#     config is not changed): runc (crun refuses hybrid cgroups), cgroupfs, nproc and nofile
#     within the machine's hard limits;
#   - a Debian bookworm base per architecture made with debootstrap (python3, python3-venv,
#     python3-dev), cached in $MANAMI_IMAGE_CACHE (/var/cache/manami-check-image) and as the podman
#     image localhost/manami-base:bookworm-ARCH, with this machine's extra certificate authorities
#     (for pip behind an egress proxy). The Dockerfile's default base is python:3.11-slim-bookworm.
# Emulated, the probes read a Raspberry Pi's /proc/cpuinfo (arm64_cpuinfo says why).
# The robot runs with docker-compose 1.29 (Debian's, the one the tests validate the compose files
# with and a robot's owner runs) against `podman system service`'s Docker API socket.
# Logs, states and the figures: build/check-image/ (MANAMI_CHECK_OUT). Slow: not part of make test.
# shellcheck disable=SC2317  # the stages are functions called through `stage`
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
ARCHES=(amd64 arm64)
STEPS=5
VISION_TIMEOUT=600
BUILD_CACHE=()
CACHE=${MANAMI_IMAGE_CACHE:-/var/cache/manami-check-image}
OUT=${MANAMI_CHECK_OUT:-$ROOT/build/check-image}
HOST_PYTHON=${PYTHON:-$ROOT/.venv/bin/python}
SUITE=bookworm
MIRROR=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
# catatonit: the init that podman run --init and compose's `init: true` start (a Recommended package of
# podman, which --no-install-recommends leaves out)
APT_PACKAGES=(podman runc catatonit qemu-user-static binfmt-support debootstrap docker-compose)
NICE=(nice -n 10)

usage() { sed -n '2,9p' "$0" | sed 's/^# \{0,1\}//'; }

while [[ $# -gt 0 ]]; do
    case $1 in
        --arch) IFS=, read -r -a ARCHES <<< "$2"; shift 2 ;;
        --steps) STEPS=$2; shift 2 ;;
        --vision-timeout) VISION_TIMEOUT=$2; shift 2 ;;
        --no-cache) BUILD_CACHE=(--no-cache); shift ;;
        -h|--help) usage; exit 0 ;;
        *) echo "check-image: unknown argument $1" >&2; usage >&2; exit 2 ;;
    esac
done
for arch in "${ARCHES[@]}"; do
    case $arch in amd64|arm64) ;; *) echo "check-image: --arch: $arch is not amd64 or arm64" >&2; exit 2 ;; esac
done
[[ $VISION_TIMEOUT =~ ^[1-9][0-9]*$ ]] || { echo "check-image: --vision-timeout: $VISION_TIMEOUT is not a positive whole number of seconds" >&2; exit 2; }
[[ $STEPS =~ ^[1-9][0-9]*$ ]] || { echo "check-image: --steps: $STEPS is not a positive whole number" >&2; exit 2; }
[[ $(id -u) == 0 ]] || { echo "check-image: run as root (podman builds, binfmt_misc, debootstrap)" >&2; exit 2; }

rm -rf "$OUT"
mkdir -p "$OUT" "$CACHE"
export CONTAINERS_CONF=$OUT/containers.conf
SOCKET=$OUT/podman.sock
export DOCKER_HOST=unix://$SOCKET
TABLE=()
FAILED=0

log() { printf '%s check-image: %s\n' "$(date +%H:%M:%S)" "$*"; }

# stage NAME FUNCTION ARGS...: run it (set -e inside), time it, note its result in the table and
# in STAGE_OK. Never call it as a condition (`stage ... || x`): bash then ignores set -e inside.
STAGE_OK=true
stage() {
    local name=$1 started rc
    shift
    started=$(date +%s.%N)
    log "== $name"
    set +e
    ( set -e; "$@" )
    rc=$?
    set -e
    local took
    took=$(awk -v a="$started" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }')
    local note=""
    [[ -f $OUT/note ]] && { note=$(cat "$OUT/note"); rm -f "$OUT/note"; }
    if [[ $rc == 0 ]]; then
        TABLE+=("$(printf '%-16s %8s s  ok      %s' "$name" "$took" "$note")")
        STAGE_OK=true
    else
        TABLE+=("$(printf '%-16s %8s s  FAILED  %s' "$name" "$took" "$note")")
        STAGE_OK=false
        FAILED=1
    fi
}
note() { printf '%s' "$*" > "$OUT/note"; }

cleanup() {
    local pid
    for arch in "${ARCHES[@]}"; do
        if [[ -f $OUT/$arch/compose-up ]]; then
            compose "$arch" down --timeout 10 >/dev/null 2>&1 || true
        fi
    done
    if [[ -f $OUT/podman-service.pid ]]; then
        pid=$(cat "$OUT/podman-service.pid")
        kill "$pid" 2>/dev/null || true
        wait "$pid" 2>/dev/null || true
        rm -f "$OUT/podman-service.pid"
    fi
}
trap cleanup EXIT

setup() {
    local missing=() package hard nproc nofile
    for package in "${APT_PACKAGES[@]}"; do
        dpkg-query -W -f='${Status}' "$package" 2>/dev/null | grep -q 'install ok installed' || missing+=("$package")
    done
    if [[ ${#missing[@]} -gt 0 ]]; then
        log "apt: installing ${missing[*]}"
        apt-get update -q
        DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${missing[@]}"
    fi
    if [[ " ${ARCHES[*]} " == *" arm64 "* ]]; then
        mountpoint -q /proc/sys/fs/binfmt_misc || mount -t binfmt_misc binfmt_misc /proc/sys/fs/binfmt_misc
        grep -qsx enabled /proc/sys/fs/binfmt_misc/qemu-aarch64 || update-binfmts --enable qemu-aarch64
        grep -qx enabled /proc/sys/fs/binfmt_misc/qemu-aarch64
    fi
    # podman's default nproc and nofile limits can be above this machine's hard limits, and then
    # runc fails ("error setting rlimit type 7")
    hard=$(ulimit -Hu)
    nproc=32768
    [[ $hard != unlimited && $hard -lt $nproc ]] && nproc=$hard
    hard=$(ulimit -Hn)
    nofile=1048576
    [[ $hard != unlimited && $hard -lt $nofile ]] && nofile=$hard
    cat > "$CONTAINERS_CONF" <<EOF
# written by deploy/check-image.sh for its own podman runs (CONTAINERS_CONF)
[containers]
default_ulimits = ["nproc=$nproc:$nproc", "nofile=$nofile:$nofile"]

[engine]
runtime = "runc"
cgroup_manager = "cgroupfs"
events_logger = "file"
EOF
    note "podman $(podman version --format '{{.Client.Version}}'), runc, $(docker-compose version --short 2>/dev/null | sed 's/^/docker-compose /')"
}

base() {
    local arch=$1 image=localhost/manami-base:$SUITE-$1 tarball=$CACHE/$SUITE-$1.tar rootfs=$CACHE/rootfs-$1.tmp
    if podman image exists "$image"; then
        note "cached ($image)"
        return 0
    fi
    if [[ ! -f $tarball ]]; then
        rm -rf "$rootfs"
        log "debootstrap $SUITE $arch (log: $OUT/$arch/debootstrap.log)"
        "${NICE[@]}" debootstrap --arch="$arch" --variant=minbase --include=python3,python3-venv,python3-dev,ca-certificates \
            "$SUITE" "$rootfs" "$MIRROR" > "$OUT/$arch/debootstrap.log" 2>&1
        printf 'deb %s %s main\ndeb %s %s-updates main\ndeb http://deb.debian.org/debian-security %s-security main\n' \
            "$MIRROR" "$SUITE" "$MIRROR" "$SUITE" "$SUITE" > "$rootfs/etc/apt/sources.list"
        chroot "$rootfs" apt-get clean
        rm -rf "$rootfs"/var/lib/apt/lists/* "$rootfs"/var/cache/apt/*.bin
        tar -C "$rootfs" --numeric-owner -cf "$tarball.part" .
        mv "$tarball.part" "$tarball"
        rm -rf "$rootfs"
    fi
    podman import --arch "$arch" --os linux --change 'CMD ["/bin/bash"]' "$tarball" "$image-debootstrap" > /dev/null
    # the certificate authorities this machine trusts beyond Debian's (an egress proxy's): pip in
    # the build reaches PyPI through them. Only this local base has them, not the Dockerfile.
    local context=$OUT/$arch/base
    mkdir -p "$context"
    cp /usr/local/share/ca-certificates/*.crt "$context/" 2>/dev/null || true
    printf 'FROM %s\nCOPY . /usr/local/share/ca-certificates/\nRUN %s\n' "$image-debootstrap" \
        'update-ca-certificates && printf "[global]\\ncert = /etc/ssl/certs/ca-certificates.crt\\n" > /etc/pip.conf' \
        > "$OUT/$arch/base.Containerfile"
    "${NICE[@]}" podman build --isolation chroot --arch "$arch" --pull=never -t "$image" \
        -f "$OUT/$arch/base.Containerfile" "$context" > "$OUT/$arch/base.log" 2>&1 \
        || { tail -n 20 "$OUT/$arch/base.log"; return 1; }
    note "$(size_of "$image"), with $(find "$context" -name '*.crt' | wc -l) local certificate authorities"
}

size_of() { podman image inspect --format '{{.Size}}' "$1" | awk '{ printf "%.0f MB", $1 / 1e6 }'; }

build() {
    local arch=$1
    log "podman build $arch (log: $OUT/$arch/build.log)"
    "${NICE[@]}" podman build --isolation chroot --arch "$arch" --pull=never "${BUILD_CACHE[@]}" \
        --build-arg "BASE=localhost/manami-base:$SUITE-$arch" \
        -t "localhost/manami:$arch" -f "$ROOT/deploy/docker/Dockerfile" "$ROOT" > "$OUT/$arch/build.log" 2>&1 \
        || { tail -n 30 "$OUT/$arch/build.log"; return 1; }
    note "image $(size_of "localhost/manami:$arch") (base $(size_of "localhost/manami-base:$SUITE-$arch"))"
}

# in_image ARCH SECONDS [--host-cpuinfo] ARGS...: the probe in a throw-away container. --init: a
# crashing probe must not be PID 1, which ignores the SIGSEGV qemu-user re-raises at itself (it
# then hangs instead of ending). Ended by timeout inside, and removed from outside if that fails.
# Emulated, the probe reads an arm64 /proc/cpuinfo (arm64_cpuinfo) unless --host-cpuinfo is given.
in_image() {
    local arch=$1 seconds=$2 name cpuinfo=() rc=0
    shift 2
    name=manami-check-probe-$arch-$$-$RANDOM
    if [[ $arch != "$(dpkg --print-architecture)" ]]; then
        if [[ ${1:-} == --host-cpuinfo ]]; then shift; else cpuinfo=(-v "$OUT/cpuinfo-$arch:/proc/cpuinfo:ro"); fi
    fi
    timeout -k 10 $((seconds + 60)) "${NICE[@]}" podman run --rm --init --name "$name" --network none \
        -v "$ROOT/deploy/docker/check_image_probe.py:/probe.py:ro" -v "$OUT/photos:/photos:ro" "${cpuinfo[@]}" \
        --entrypoint timeout "localhost/manami:$arch" -k 10 "$seconds" python3 -X faulthandler /probe.py "$@" \
        || rc=$?
    podman rm -f "$name" > /dev/null 2>&1 || true
    return "$rc"
}

# qemu-user (7.2) shows an emulated program the host's /proc/cpuinfo, an x86 one. The cpuinfo
# library in ONNX Runtime and in LiteRT (XNNPACK, ruy) finds no ARM core in it and crashes
# (SIGSEGV, whatever QEMU_CPU says). A Raspberry Pi 4's four Cortex-A72 cores stand in for it.
arm64_cpuinfo() {
    local core
    for core in 0 1 2 3; do
        printf 'processor\t: %d\nBogoMIPS\t: 108.00\nFeatures\t: fp asimd evtstrm crc32 cpuid\n' "$core"
        printf 'CPU implementer\t: 0x41\nCPU architecture: 8\nCPU variant\t: 0x0\nCPU part\t: 0xd08\nCPU revision\t: 3\n\n'
    done
    printf 'Hardware\t: BCM2835\nRevision\t: c03111\nModel\t\t: Raspberry Pi 4 Model B Rev 1.1\n'
}

wheels() {
    local arch=$1
    in_image "$arch" "$VISION_TIMEOUT" wheels 2>&1 | grep -v 'has been created' | tee "$OUT/$arch/wheels.log"
    local rc=${PIPESTATUS[0]}
    note "wheels: $(grep -c '^wheel .*: ok' "$OUT/$arch/wheels.log") ok, $(grep -c '^wheel .*FAILED' "$OUT/$arch/wheels.log") failed; pip check $(grep -q '^pip check: ok' "$OUT/$arch/wheels.log" && echo ok || echo FAILED)"
    return "$rc"
}

photos() {
    # scikit-image's photograph of a smiling astronaut, and a stand-in for DeepFace's weights
    # (services/vision/standin.py) that answers "surprise": both from the dev environment
    mkdir -p "$OUT/photos/.deepface/weights"
    cd "$ROOT"
    "$HOST_PYTHON" - "$OUT/photos" <<'EOF'
import sys
from pathlib import Path

import cv2
from skimage import data

from protocol.messages import Emotion
from services.vision.backends.deepface_model import weights_path
from services.vision.standin import write_standin_emotion_onnx

out = Path(sys.argv[1])
cv2.imwrite(str(out / "astronaut.png"), data.astronaut()[:, :, ::-1])
write_standin_emotion_onnx(weights_path(out), favourite=Emotion.SURPRISE)
EOF
}

vision() {
    local arch=$1 rc=0 code
    : > "$OUT/$arch/vision.log"
    if [[ $arch != "$(dpkg --print-architecture)" ]]; then
        # the emulator's fault, shown: the light model with the host's /proc/cpuinfo (a crash is expected)
        code=0
        in_image "$arch" "$VISION_TIMEOUT" --host-cpuinfo light /photos/astronaut.png > "$OUT/$arch/vision-host-cpuinfo.log" 2>&1 \
            || code=$?
        tail -n 3 "$OUT/$arch/vision-host-cpuinfo.log"
        echo "with the host's /proc/cpuinfo: exit code $code$( [[ $code == 139 ]] && echo ' (SIGSEGV)')" \
            | tee -a "$OUT/$arch/vision.log"
    fi
    # the robot's light model as the robot runs it (LiteRT with XNNPACK), then DeepFace via ONNX Runtime
    in_image "$arch" "$VISION_TIMEOUT" --expect happy light /photos/astronaut.png 2>&1 | tee -a "$OUT/$arch/vision.log"
    [[ ${PIPESTATUS[0]} == 0 ]] || rc=1
    in_image "$arch" "$VISION_TIMEOUT" --expect surprise deepface /photos /photos/astronaut.png --stand-in 2>&1 \
        | grep -v 'has been created' | tee -a "$OUT/$arch/vision.log"
    [[ ${PIPESTATUS[0]} == 0 ]] || rc=1
    note "$(grep -E '^(light|deepface|with the host)' "$OUT/$arch/vision.log" | sed 's/ (load.*//' | paste -sd ';' | sed 's/;/; /g')"
    return "$rc"
}

start_podman_service() {
    [[ -f $OUT/podman-service.pid ]] && return 0
    rm -f "$SOCKET"
    podman system service --time=0 "unix://$SOCKET" > "$OUT/podman-service.log" 2>&1 &
    echo $! > "$OUT/podman-service.pid"
    local waited=0
    until [[ -S $SOCKET ]]; do
        sleep 0.2
        waited=$((waited + 1))
        [[ $waited -lt 150 ]] || { echo "podman system service gave no socket in 30 s" >&2; return 1; }
    done
}

compose() {
    local arch=$1
    shift
    MANAMI_IMAGE=localhost/manami:$arch MANAMI_STATE=$OUT/$arch/state MANAMI_PORT=$(cat "$OUT/$arch/port") \
        MANAMI_CERTS=$OUT/$arch/certs \
        MANAMI_ROBOT=check-$arch MANAMI_STEPS=$STEPS \
        docker-compose --project-directory "$ROOT" -p "manami-check-$arch" \
        -f "$ROOT/docker-compose.yml" -f "$ROOT/deploy/docker/compose.sim.yml" "$@"
}

session() {
    local arch=$1 steplog learner code
    steplog=$OUT/$arch/state/data/steps-frac.jsonl
    # the state folder is the services' user's (uid 1000 in the image), as ./state is on a robot
    install -d -m 0700 "$OUT/$arch/state"
    chown -R 1000:1000 "$OUT/$arch/state"
    # the robot's identities, as the compose file's certs step makes them, for this run's robot id
    rm -rf "$OUT/$arch/certs"
    "$HOST_PYTHON" -m services.cli certs --out "$OUT/$arch/certs" --robot-id "check-$arch" > /dev/null
    chown -R 1000:1000 "$OUT/$arch/certs"
    python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])' > "$OUT/$arch/port"
    start_podman_service
    touch "$OUT/$arch/compose-up"
    compose "$arch" up -d --no-build 2>&1 | tee "$OUT/$arch/compose-up.log"
    [[ ${PIPESTATUS[0]} == 0 ]]
    learner=$(compose "$arch" ps -q learner)
    [[ -n $learner ]]
    # the learner stops by itself after STEPS steps; emulated, every Python start takes a while
    local deadline=$((SECONDS + 300))
    [[ $arch == amd64 ]] || deadline=$((SECONDS + 1200))
    until [[ $(podman inspect --format '{{.State.Status}}' "$learner") == exited ]]; do
        [[ $SECONDS -lt $deadline ]] || { echo "the learner did not finish $STEPS steps in time" >&2; break; }
        sleep 2
    done
    compose "$arch" logs --no-color > "$OUT/$arch/compose.log" 2>&1 || true
    code=$(podman inspect --format '{{.State.ExitCode}}' "$learner")
    local lines=0
    [[ -f $steplog ]] && lines=$(wc -l < "$steplog")
    log "learner exit code $code; step log $steplog: $lines lines"
    grep -E 'learner_1 .*step' "$OUT/$arch/compose.log" | tail -n 3 || true
    note "$lines steps logged, learner exit $code"
    [[ $code == 0 && $lines == "$STEPS" ]]
}

down() {
    local arch=$1 since started took unclean stopped killed
    since=$(date +%s)
    started=$(date +%s%N)
    compose "$arch" down 2>&1 | tee "$OUT/$arch/compose-down.log"
    took=$(awk -v a="$started" -v b="$(date +%s%N)" 'BEGIN { printf "%.1f", (b - a) / 1e9 }')
    rm -f "$OUT/$arch/compose-up"
    # each container's end: its exit code, and when it came after down began (the stop, without
    # the removal); a container that outlived its 10 s grace period gets a SIGKILL (a kill event, 137)
    podman events --stream=false --since "$since" --filter event=died \
        --filter "label=com.docker.compose.project=manami-check-$arch" \
        --format '{{.Name}} {{.ContainerExitCode}} {{.Time.UnixNano}}' | sort -u > "$OUT/$arch/exits.log"
    awk -v a="$started" '{ printf "%s exit code %s, ended %.1f s after down began\n", $1, $2, ($3 - a) / 1e9 }' \
        "$OUT/$arch/exits.log"
    unclean=$(awk '$2 != 0' "$OUT/$arch/exits.log" | wc -l)
    stopped=$(awk -v a="$started" 'BEGIN { m = 0 } { t = ($3 - a) / 1e9; if (t > m) m = t } END { printf "%.1f", m }' \
        "$OUT/$arch/exits.log")
    killed=$(podman events --stream=false --since "$since" --filter event=kill \
        --filter "label=com.docker.compose.project=manami-check-$arch" --format '{{.Name}}' | wc -l)
    note "all $(wc -l < "$OUT/$arch/exits.log") stopped in ${stopped} s (down ${took} s with removal); $unclean exit code not 0, $killed SIGKILLs"
    [[ $unclean == 0 && $killed == 0 ]] && awk -v t="$stopped" 'BEGIN { exit !(t < 10) }'
}

stage setup setup
$STAGE_OK || { printf '%s\n' "${TABLE[@]}"; exit 1; }
stage photos photos
PHOTOS=$STAGE_OK
for arch in "${ARCHES[@]}"; do
    mkdir -p "$OUT/$arch"
    [[ $arch == amd64 ]] || arm64_cpuinfo > "$OUT/cpuinfo-$arch"
    stage "base-$arch" base "$arch"
    $STAGE_OK || continue
    stage "build-$arch" build "$arch"
    $STAGE_OK || continue
    stage "wheels-$arch" wheels "$arch"
    if $PHOTOS; then
        stage "vision-$arch" vision "$arch"
    fi
    stage "session-$arch" session "$arch"
    # down also after a failed session: nothing may be left running
    stage "down-$arch" down "$arch"
done

echo
echo "stage             seconds  result  notes ($(nproc) cores; load $(cut -d' ' -f1-3 /proc/loadavg))"
printf '%s\n' "${TABLE[@]}" | tee "$OUT/times.txt"
exit "$FAILED"
