#!/usr/bin/env bash
# Error against passes and time of one progressive render (issue 32): renders passes
# 1, 2, 4, ... up to MAX_PASSES of SCENE by resuming one checkpoint (so every image is the
# uninterrupted render of that many passes), compares each with REFERENCE, and prints
# `passes seconds rmse relmse relative_bias cpu_seconds` rows (seconds: the passes' wall time;
# cpu_seconds: their CPU time, which a shared machine disturbs far less), then the log-log
# slope of relMSE against passes over the last three octaves.
#
#   scripts/convergence.sh SCENE REFERENCE MAX_PASSES [render flags...]
#   scripts/convergence.sh scenes/single-scatter.toml exact.pfm 64 --set integrator.volume_photons=100000
set -euo pipefail
scene=$1 reference=$2 max=$3
shift 3
beamrad=${BEAMRAD:-target/release/beamrad}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
echo "# passes seconds rmse relmse relative_bias cpu_seconds"
cpu=0
n=1
while [ "$n" -le "$max" ]; do
    resume=()
    [ -f "$work/state" ] && resume=(--resume)
    "$beamrad" render "$scene" "$@" --passes "$n" --checkpoint "$work/state" "${resume[@]}" \
        -o "$work/image.pfm" --stats "$work/stats.json" --quiet
    read -r seconds cpu < <(python3 -c "import json,sys; p=json.load(open(sys.argv[1]))['progressive']; print(p['seconds_before_resume'] + sum(x['seconds'] for x in p['per_pass']), float(sys.argv[2]) + sum(x['cpu_seconds'] for x in p['per_pass']))" "$work/stats.json" "$cpu")
    "$beamrad" compare "$work/image.pfm" "$reference" --json |
        python3 -c "import json,sys; e=json.load(sys.stdin); print($n, '%.3f' % $seconds, '%.4e' % e['rmse'], '%.4e' % e['relmse'], '%+.4e' % e['relative_bias'], '%.2f' % $cpu)"
    n=$((n * 2))
done | tee "$work/rows"
python3 - "$work/rows" <<'PY'
import math, sys
rows = [list(map(float, l.split())) for l in open(sys.argv[1])]
tail = rows[-4:]
xs = [math.log(r[0]) for r in tail]
ys = [math.log(r[3]) for r in tail]
mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)
print(f"# relMSE slope over passes {int(tail[0][0])}-{int(tail[-1][0])}: {slope:.3f}")
PY
