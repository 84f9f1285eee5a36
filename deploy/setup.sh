#!/usr/bin/env bash
# Installs the Debian 12 packages RDAR needs to build, test and run. Idempotent: when every
# package is already installed it only checks and returns in well under a second.
# Usage: deploy/setup.sh [--check]   (--check: report what is missing, install nothing)
set -euo pipefail

PACKAGES=(
  build-essential cmake ninja-build pkg-config git
  libfastrtps-dev libfastcdr-dev fastddsgen fastdds-tools default-jre-headless
  libssl-dev libfoonathan-memory-dev libtinyxml2-dev
  libeigen3-dev
  libgoogle-perftools-dev
  sumo sumo-tools
  libyaml-cpp-dev libcli11-dev libspdlog-dev libfmt-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  clang-14 libclang-rt-14-dev
  libcairo2-dev libxxhash-dev nlohmann-json3-dev
  iproute2 procps python3 python3-yaml
  libcpp-httplib-dev prometheus
  cyclonedds-dev cyclonedds-tools
  slurmctld slurmd slurm-client munge util-linux
  openssl tcpdump
)

# One dpkg query for every package (fast when everything is there).
installed=$( (dpkg-query -W -f='${Package} ${Status}\n' "${PACKAGES[@]}" 2>/dev/null || true) | awk '$NF == "installed" {print $1}')
missing=()
for p in "${PACKAGES[@]}"; do
  grep -qx "$p" <<<"$installed" || missing+=("$p")
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "setup: all ${#PACKAGES[@]} packages present"
  exit 0
fi
if [ "${1:-}" = "--check" ]; then
  echo "setup: missing packages: ${missing[*]}"
  exit 1
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo >/dev/null || { echo "setup: not root and no sudo; install as root: ${missing[*]}" >&2; exit 1; }
  SUDO="sudo"
fi

echo "setup: installing ${#missing[@]} package(s): ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq || { echo "setup: apt-get update failed (is the Debian mirror reachable?)" >&2; exit 1; }
if ! $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/tmp/rdar-setup-apt.log 2>&1; then
  echo "setup: apt-get install failed; last lines of /tmp/rdar-setup-apt.log:" >&2
  tail -n 15 /tmp/rdar-setup-apt.log >&2
  for p in "${missing[@]}"; do
    apt-cache policy "$p" 2>/dev/null | grep -q 'Candidate: (none)' && echo "setup: package '$p' has no install candidate" >&2
  done
  exit 1
fi
echo "setup: done"
