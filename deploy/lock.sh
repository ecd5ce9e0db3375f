#!/usr/bin/env bash
# Refresh the lock on purpose (make lock): uv.lock for manami's dependencies, deploy/uv-requirements.txt
# for uv itself (the set-up's first install). With a package name, only that package moves.
# Usage: deploy/lock.sh [PACKAGE]; then review `git diff uv.lock deploy/uv-requirements.txt`, run make test, commit.
set -euo pipefail
cd "$(dirname "$0")/.."
uv=${UV:-.venv/bin/uv}
# uv from its hash file, not from the lock (which may not match pyproject.toml yet: that is why it is locked)
[[ -n "${UV:-}" ]] || MANAMI_SETUP_UV_ONLY=1 bash deploy/setup-dev.sh "${PYTHON:-python3}" .venv ""
if [[ $# -gt 0 ]]; then "$uv" lock --upgrade-package "$1"; else "$uv" lock --upgrade; fi
version=$(sed -n '/^name = "uv"$/{n;s/^version = "\(.*\)"$/\1/p;}' uv.lock)
[[ -n "$version" ]] || { echo "lock: uv.lock has no uv (the dev extra must list it)" >&2; exit 1; }
{
  echo "# uv itself, pinned by hash: deploy/setup-dev.sh installs it first, then everything else from uv.lock."
  echo "# Written by deploy/lock.sh (make lock) from uv.lock's uv; do not edit."
  echo "uv==$version" | "$uv" pip compile - --generate-hashes --universal --no-header --quiet --python-version 3.11
} > deploy/uv-requirements.txt.new
mv deploy/uv-requirements.txt.new deploy/uv-requirements.txt
echo "lock: uv.lock and deploy/uv-requirements.txt written; review: git diff --stat uv.lock deploy/uv-requirements.txt"
