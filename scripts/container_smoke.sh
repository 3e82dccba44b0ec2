#!/usr/bin/env bash
# Build the Dockerfile's image with podman and smoke-test it as deploy/ runs it: non-root, read-only
# root filesystem, /tmp a tmpfs; it must become ready and answer the README's curl on the sample
# capture. Writes reports/container.json. Not part of CI (it installs podman and takes minutes).
#
#   bash scripts/container_smoke.sh
#
# Where no container registry resolves (this project's machines), python:3.11-slim-bookworm
# cannot be pulled; the base is then stood in by a Debian bookworm made with debootstrap from the
# Debian mirror, with Debian's Python 3.11 as /usr/local/bin/python and the host's CA bundle (so
# that pip trusts what the host trusts), and `podman build --from` puts it under the Dockerfile.
set -euo pipefail
cd "$(dirname "$0")/.."
PORT="${PORT:-8011}"
export DEBIAN_FRONTEND=noninteractive
command -v podman >/dev/null && command -v runc >/dev/null && command -v debootstrap >/dev/null \
  || { apt-get update -q && apt-get install -y -q podman runc debootstrap; }
# Sandboxes without permission to set rlimits, and cgroup v1/v2 hybrids that crun refuses.
mkdir -p /etc/containers
[ -f /etc/containers/containers.conf ] || printf '[containers]\ndefault_ulimits = []\n' \
  > /etc/containers/containers.conf
PODMAN=(podman --runtime runc)
FROM=()
if ! "${PODMAN[@]}" pull -q docker.io/library/python:3.11-slim-bookworm >/dev/null 2>&1; then
  BASE=localhost/python-standin:3.11-bookworm
  if ! podman image exists "$BASE"; then
    ROOT=$(mktemp -d)
    debootstrap --variant=minbase --include=python3.11,python3-pip,ca-certificates \
      bookworm "$ROOT" http://deb.debian.org/debian
    rm -f "$ROOT/usr/lib/python3.11/EXTERNALLY-MANAGED"
    ln -sf /usr/bin/python3.11 "$ROOT/usr/local/bin/python"
    ln -sf /usr/bin/pip3 "$ROOT/usr/local/bin/pip"
    cp /etc/ssl/certs/ca-certificates.crt "$ROOT/etc/ssl/certs/ca-certificates.crt"
    rm -rf "$ROOT"/var/cache/apt/archives/*.deb "$ROOT"/var/lib/apt/lists/*
    tar -C "$ROOT" -c . | podman import --change 'CMD ["python"]' - "$BASE"
    rm -rf "$ROOT"
  fi
  FROM=(--from "$BASE")
fi
started=$(date +%s)
"${PODMAN[@]}" build --network host "${FROM[@]}" -t localhost/garment-classifier:local .
built=$(date +%s)
"${PODMAN[@]}" rm -f gc-smoke >/dev/null 2>&1 || true
"${PODMAN[@]}" run -d --name gc-smoke --network host --read-only --tmpfs /tmp \
  -e GARMENT_HOST=127.0.0.1 -e GARMENT_PORT="$PORT" localhost/garment-classifier:local >/dev/null
trap '"${PODMAN[@]}" rm -f gc-smoke >/dev/null 2>&1 || true' EXIT
t0=$(date +%s.%N)
for _ in $(seq 1 120); do
  [ "$(curl -s -o /dev/null -w '%{http_code}' "http://127.0.0.1:$PORT/v2/health/ready")" = 200 ] && break
  sleep 0.5
done
ready=$(python3 -c "import time; print(round(time.time() - $t0, 1))")
answer=$(curl -sf -F meta=@samples/capture/meta.json -F depth=@samples/capture/depth.npz \
  "http://127.0.0.1:$PORT/v1/classify")
user=$("${PODMAN[@]}" exec gc-smoke id -u)
if "${PODMAN[@]}" exec gc-smoke sh -c 'touch /app/probe' 2>/dev/null; then ro=false; else ro=true; fi
size=$(podman image inspect localhost/garment-classifier:local --format '{{.Size}}')
mkdir -p reports
python3 - "$answer" "$user" "$ro" "$size" "$((built - started))" "$ready" "${FROM[*]:-}" <<'PY'
import json, sys
answer, user, ro, size, build_s, ready_s, base = sys.argv[1:]
body = json.loads(answer)
report = {"command": "bash scripts/container_smoke.sh",
          "base": base.replace("--from ", "") or "docker.io/library/python:3.11-slim-bookworm",
          "build_s": int(build_s), "image_mb": round(int(size) / 1e6), "ready_after_s": float(ready_s),
          "uid": int(user), "read_only_root": ro == "true",
          "sample_answer": {k: body[k] for k in ("label", "probabilities", "n_points_fused")}}
open("reports/container.json", "w").write(json.dumps(report, indent=1) + "\n")
print(json.dumps(report, indent=1))
assert body["label"] == "tshirt" and report["uid"] != 0 and report["read_only_root"]
PY
