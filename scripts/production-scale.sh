#!/usr/bin/env bash
# The production-scale check of docs/benchmarks.md: the default scene with its glass sphere
# replaced by a one-million-triangle mesh (binary PLY, generated here), rendered at 4K (3840x2160).
# Usage: scripts/production-scale.sh [OUT_DIR]   (default /tmp/beamrad-production)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-/tmp/beamrad-production}
mkdir -p "$out"
python3 - "$out/sphere.ply" <<'PY'
import math, struct, sys
nu, nv = 1000, 500  # 2 * nu * nv = 1e6 triangles
verts = [(0.35 * math.sin(math.pi * j / nv) * math.cos(2 * math.pi * i / nu) + 0.4,
          0.35 * math.cos(math.pi * j / nv) + 0.6,
          0.35 * math.sin(math.pi * j / nv) * math.sin(2 * math.pi * i / nu) - 0.2)
         for j in range(nv + 1) for i in range(nu + 1)]
idx = lambda i, j: j * (nu + 1) + i
faces = [f for j in range(nv) for i in range(nu)
         for f in ((idx(i, j), idx(i + 1, j), idx(i, j + 1)), (idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)))]
with open(sys.argv[1], "wb") as f:
    f.write(("ply\nformat binary_little_endian 1.0\nelement vertex %d\nproperty float x\nproperty float y\n"
             "property float z\nelement face %d\nproperty list uchar int vertex_indices\nend_header\n"
             % (len(verts), len(faces))).encode())
    for v in verts:
        f.write(struct.pack("<3f", *v))
    for t in faces:
        f.write(struct.pack("<B3i", 3, *t))
PY
sed "s#^type = \"sphere\"#type = \"mesh\"\nfile = \"$out/sphere.ply\"#; /^center = \[0.45, 0.4, -0.2\]/d; /^radius = 0.4/d" \
  scenes/smoky-box.toml > "$out/box-mesh.toml"
target/release/beamrad info "$out/box-mesh.toml" | grep -E "mesh|memory"
/usr/bin/time -v target/release/beamrad render "$out/box-mesh.toml" --set render.width=3840 \
  --set render.height=2160 --spp 1 -o "$out/4k.png" --stats "$out/4k.json" --quiet 2>&1 \
  | grep -E "Maximum resident|Elapsed"
python3 -c "import json; s=json.load(open('$out/4k.json')); print({k: round(v, 2) for k, v in s['seconds'].items()})"
