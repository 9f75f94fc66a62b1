#!/usr/bin/env python3
"""Time to reach 2x, 1x and 0.5x of the fixed beam default's error: the progressive beam
estimate against `path` passes (issue 32), on one scene at one size.

  scripts/progressive-vs-path.py SCENE WIDTH HEIGHT REF_A.pfm REF_B.pfm BEAM_PASSES PATH_SPP PATH_PASSES [OUT_PREFIX]

REF_A and REF_B are two independent `path` renders of the scene at that size (their mean is
the reference, (a - b)^2 / 4 its noise, subtracted from every error). The fixed beam default
is the scene's own beam render at seeds 0, 1, 2 (mean relMSE); the progressive beam and the
path passes (PATH_SPP samples per pass) run with scripts/convergence.sh at seed 0, so their
times are the passes' CPU seconds (user and system, both threads: a shared machine moves them
far less than wall time). Prints one row per target with the time each reaches it
(log-log interpolation between checkpoints; '>' when not reached). With OUT_PREFIX, also
writes OUT_PREFIX-beam.txt and OUT_PREFIX-path.txt (rows `passes - - relMSE-vs-truth -
cpu_seconds`) for scripts/plot-convergence.py --time.
"""
import json
import math
import os
import struct
import subprocess
import sys
import tempfile

BEAMRAD = os.environ.get("BEAMRAD", "target/release/beamrad")
HERE = os.path.dirname(os.path.abspath(__file__))


def read_pfm(path):
    with open(path, "rb") as f:
        assert f.readline().strip() == b"PF"
        w, h = map(int, f.readline().split())
        scale = float(f.readline())
        n = w * h * 3
        return w, h, struct.unpack(("<" if scale < 0 else ">") + "%df" % n, f.read())


def mean_reference(a, b, out):
    w, h, x = read_pfm(a)
    _, _, y = read_pfm(b)
    m = [(p + q) / 2 for p, q in zip(x, y)]
    noise = sum((p - q) ** 2 / 4 / (r * r + 1e-2) for p, q, r in zip(x, y, m)) / len(m)
    with open(out, "wb") as f:
        f.write(b"PF\n%d %d\n-1.0\n" % (w, h))
        f.write(struct.pack("<%df" % len(m), *m))
    return noise


def relmse(image, ref):
    out = subprocess.run([BEAMRAD, "compare", image, ref, "--json"], check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out)["relmse"]


def convergence(scene, ref, passes, flags):
    out = subprocess.run(["bash", os.path.join(HERE, "convergence.sh"), scene, ref, str(passes)]
                         + flags, check=True, capture_output=True, text=True,
                         env=dict(os.environ, BEAMRAD=BEAMRAD)).stdout
    rows = []
    for line in out.splitlines():
        if not line.startswith("#"):
            p, _, _, e, _, cpu = line.split()
            rows.append((int(p), float(cpu), float(e)))
    return rows


def time_to(rows, target, noise):
    prev = None
    for p, s, e in rows:
        e -= noise
        if e <= target:
            if prev is None:
                return f"<= {s:.2f}"
            (s0, e0) = prev
            t = math.log(target / e0) / math.log(e / e0)
            return f"{math.exp(math.log(s0) + t * (math.log(s) - math.log(s0))):.2f}"
        prev = (s, max(e, 1e-30))
    return f"> {rows[-1][1]:.2f}"


def main():
    scene, w, h, ra, rb, beam_passes, path_spp, path_passes = sys.argv[1:9]
    size = ["--set", f"render.width={w}", "--set", f"render.height={h}"]
    with tempfile.TemporaryDirectory() as d:
        ref = os.path.join(d, "ref.pfm")
        noise = mean_reference(ra, rb, ref)
        fixed = []
        for seed in range(3):
            img = os.path.join(d, f"fixed{seed}.pfm")
            subprocess.run([BEAMRAD, "render", scene, *size, "--seed", str(seed), "-o", img,
                            "--quiet"], check=True)
            fixed.append(relmse(img, ref) - noise)
        e0 = sum(fixed) / len(fixed)
        beam = convergence(scene, ref, int(beam_passes), size)
        path = convergence(scene, ref, int(path_passes),
                           size + ["--estimator", "path", "--set",
                                   f"integrator.path_spp={path_spp}"])
    print(f"# {scene} {w}x{h}: reference noise {noise:.3e}; fixed beam default relMSE vs "
          f"truth {e0:.3e} (seeds 0-2: {', '.join(f'{e:.3e}' for e in fixed)})")
    print("# progressive beam: passes CPU-seconds relMSE-vs-truth")
    for p, s, e in beam:
        print(f"#   {p} {s:.2f} {e - noise:.3e}")
    print(f"# path ({path_spp} spp per pass): passes CPU-seconds relMSE-vs-truth")
    for p, s, e in path:
        print(f"#   {p} {s:.2f} {e - noise:.3e}")
    if len(sys.argv) > 9:
        for name, rows in (("beam", beam), ("path", path)):
            with open(f"{sys.argv[9]}-{name}.txt", "w") as f:
                for p, s, e in rows:
                    f.write(f"{p} - - {e - noise:.4e} - {s:.2f}\n")
    print("| target | relMSE | progressive beam CPU s | path CPU s |")
    print("|---|---:|---:|---:|")
    for f in (2.0, 1.0, 0.5):
        t = f * e0
        print(f"| {f}x | {t:.3e} | {time_to(beam, t, noise)} | {time_to(path, t, noise)} |")


main()
