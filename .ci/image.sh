#!/usr/bin/env bash
# CI: build the Dockerfile for real with Debian's podman, then smoke-test the image and
# bring up the cluster recipe (compose.yaml) and test it.  Runs as root.
#
# No image registry is reachable here, so the base image is made with debootstrap
# (Debian bookworm minbase with its python3, from the mirror apt already uses) and given
# to the build as BASE.  Podman keeps its images in a fresh directory for every run, so
# a layer cache left by an earlier run cannot make this run pass where a new machine
# would fail; BEAC_PODMAN_ROOT=DIR keeps one across runs while working on the image.
#
#   .ci/image.sh            everything: podman, base, build, smoke test, cluster test
#   .ci/image.sh build      stop after the build (and print the image's size)
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
STAGE=${1:-all}

export DEBIAN_FRONTEND=noninteractive
need=()
for tool in podman runc newuidmap slirp4netns debootstrap; do
  command -v "$tool" >/dev/null 2>&1 || need+=("$tool")
done
if [ ${#need[@]} -gt 0 ]; then
  apt-get update -q
  apt-get install -y -q --no-install-recommends podman runc uidmap slirp4netns debootstrap \
    containernetworking-plugins golang-github-containers-common
fi

# --- podman's configuration for this run: vfs storage in its own directory, cgroupfs,
# runc, and ulimits the kernel accepts (podman's defaults are refused here)
keep=${BEAC_PODMAN_ROOT:+yes}
WORK=${BEAC_PODMAN_ROOT:-$(mktemp -d /var/tmp/beac-podman.XXXXXX)}
mkdir -p "$WORK/conf" "$WORK/storage" "$WORK/run"
cleanup() {
  local rc=$?
  if [ -z "$keep" ]; then
    podman rm -a -f >/dev/null 2>&1 || true
    rm -rf "$WORK"
  fi
  exit "$rc"
}
trap cleanup EXIT
cat > "$WORK/conf/storage.conf" <<EOF
[storage]
driver = "vfs"
graphroot = "$WORK/storage"
runroot = "$WORK/run"
EOF
cat > "$WORK/conf/containers.conf" <<EOF
[containers]
default_ulimits = ["nofile=20000:20000", "nproc=32768:32768"]
[engine]
cgroup_manager = "cgroupfs"
events_logger = "file"
runtime = "runc"
EOF
export CONTAINERS_STORAGE_CONF=$WORK/conf/storage.conf
export CONTAINERS_CONF=$WORK/conf/containers.conf
ULIMITS=(--ulimit nofile=20000:20000 --ulimit nproc=32768:32768)

BASE=localhost/beac-base:bookworm
IMAGE=${BEAC_TEST_IMAGE:-localhost/beac-console:ci}

# --- the base image: Debian's own python3 on a minimal bookworm
if ! podman image exists "$BASE"; then
  t0=$(date +%s)
  mirror=$(apt-get indextargets --format '$(REPO_URI)' 'Created-By: Packages' \
           'Codename: bookworm' 'Label: Debian' | head -n 1)
  [ -n "$mirror" ] || { echo "no Debian bookworm mirror in apt's sources" >&2; exit 1; }
  rootfs=$WORK/rootfs
  rm -rf "$rootfs"
  debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates \
    bookworm "$rootfs" "$mirror" > "$WORK/debootstrap.log" 2>&1 \
    || { tail -n 30 "$WORK/debootstrap.log" >&2; exit 1; }
  # the same suites as this machine (security updates among them)
  if [ -f /etc/apt/sources.list.d/debian.sources ]; then
    cp /etc/apt/sources.list.d/debian.sources "$rootfs/etc/apt/sources.list.d/"
    rm -f "$rootfs/etc/apt/sources.list"
  fi
  rm -rf "$rootfs"/var/lib/apt/lists/* "$rootfs"/var/cache/apt/*
  tar -C "$rootfs" -c . | podman import --change 'CMD ["/bin/bash"]' - "$BASE" >/dev/null
  rm -rf "$rootfs"
  echo "image: base $BASE made in $(( $(date +%s) - t0 )) s"
fi

# --- the build: the project's Dockerfile as it is; pip inside it reads this machine's
# pip and npm configuration and CA bundle (mounted read-only, not copied into the image)
mounts=()
for f in /etc/pip.conf /etc/npmrc /etc/ssl/certs/ca-certificates.crt; do
  [ -f "$f" ] && mounts+=(-v "$f:$f:ro")
done
# a fresh store keeps no layer cache, so committing every step would only cost time
layers=--layers=false
[ -n "$keep" ] && layers=--layers=true
t0=$(date +%s)
podman build --isolation chroot --network host --format docker "${ULIMITS[@]}" "$layers" \
  --build-arg BASE="$BASE" "${mounts[@]}" -t "$IMAGE" -f Dockerfile . \
  > "$WORK/build.log" 2>&1 || { tail -n 60 "$WORK/build.log" >&2; exit 1; }
build_s=$(( $(date +%s) - t0 ))
size=$(podman image inspect --format '{{.Size}}' "$IMAGE")
echo "image: built $IMAGE in $build_s s, $(( size / 1000000 )) MB ($size bytes)"
limit=1000000000
if [ "$size" -gt "$limit" ]; then
  echo "image: $size bytes is over the $limit bytes the README promises" >&2
  exit 1
fi
[ "$STAGE" = build ] && exit 0

# --- the smoke test and the cluster test, against containers started by the tests
export BEAC_TEST_IMAGE=$IMAGE BEAC_TEST_COMPOSE=$ROOT/compose.yaml
PY=${PYTHON:-$ROOT/.venv/bin/python}
"$PY" -m pytest -p no:cacheprovider -q tests/deploy
