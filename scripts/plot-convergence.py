#!/usr/bin/env python3
"""A log-log SVG of relMSE against passes from scripts/convergence.sh outputs (standard
library only), with a dashed line of slope -2/3 (the rate alpha = 2/3 predicts) through each
curve's first point; with --time, against the passes' CPU seconds (the rows' last column),
without the slopes.

usage: plot-convergence.py [--time] OUT.svg LABEL=ROWS.txt[:NOISE] ...
       (NOISE: the reference's own relMSE, subtracted from every row)
"""
import math
import sys

W, H, L, R, T, B = 640, 420, 70, 170, 20, 50
COLOURS = ["#1f77b4", "#aec7e8", "#d62728", "#ff9896", "#2ca02c", "#98df8a"]


def rows(path, noise, time):
    out = []
    for line in open(path):
        if line.startswith("#") or not line.strip():
            continue
        fields = line.split()
        x, relmse = (fields[-1] if time else fields[0]), fields[3]
        out.append((float(x), max(float(relmse) - noise, 1e-12)))
    return out


def main():
    args = sys.argv[1:]
    time = args[0] == "--time"
    if time:
        args = args[1:]
    out, specs = args[0], args[1:]
    curves = []
    for spec in specs:
        label, rest = spec.split("=", 1)
        path, _, noise = rest.partition(":")
        curves.append((label, rows(path, float(noise or 0), time)))
    xs = [p for _, c in curves for p, _ in c]
    ys = [e for _, c in curves for _, e in c]
    x0, x1 = math.log10(min(xs)), math.log10(max(xs))
    y0, y1 = math.floor(math.log10(min(ys))), math.ceil(math.log10(max(ys)))
    px = lambda x: L + (math.log10(x) - x0) / (x1 - x0) * (W - L - R)
    py = lambda y: T + (y1 - math.log10(y)) / (y1 - y0) * (H - T - B)
    svg = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" '
           f'font-family="sans-serif" font-size="12">',
           f'<rect width="{W}" height="{H}" fill="white"/>']
    for e in range(y0, y1 + 1):
        y = py(10 ** e)
        svg.append(f'<line x1="{L}" y1="{y:.1f}" x2="{W - R}" y2="{y:.1f}" stroke="#ddd"/>')
        svg.append(f'<text x="{L - 6}" y="{y + 4:.1f}" text-anchor="end">1e{e}</text>')
    ticks = [1, 2, 5] if time else [1, 2, 4, 8]
    p = 10 ** math.floor(x0) if time else 1
    while p <= max(xs):
        for t in ticks if time else [1]:
            v = p * t
            if min(xs) <= v <= max(xs):
                x = px(v)
                svg.append(f'<line x1="{x:.1f}" y1="{T}" x2="{x:.1f}" y2="{H - B}" '
                           f'stroke="#ddd"/>')
                svg.append(f'<text x="{x:.1f}" y="{H - B + 16}" text-anchor="middle">'
                           f'{v:g}</text>')
        p *= 10 if time else 2
    xlabel = "CPU seconds" if time else "passes"
    svg.append(f'<text x="{(L + W - R) / 2}" y="{H - 12}" text-anchor="middle">{xlabel}</text>')
    svg.append(f'<text x="16" y="{(T + H - B) / 2}" text-anchor="middle" '
               f'transform="rotate(-90 16 {(T + H - B) / 2})">relMSE against the truth</text>')
    for i, (label, c) in enumerate(curves):
        colour = COLOURS[i % len(COLOURS)]
        pts = " ".join(f"{px(p):.1f},{py(e):.1f}" for p, e in c)
        svg.append(f'<polyline points="{pts}" fill="none" stroke="{colour}" stroke-width="2"/>')
        for p, e in c:
            svg.append(f'<circle cx="{px(p):.1f}" cy="{py(e):.1f}" r="3" fill="{colour}"/>')
        if not time:
            (pa, ea), pb = c[0], c[-1][0]
            eb = ea * (pb / pa) ** (-2 / 3)
            svg.append(f'<line x1="{px(pa):.1f}" y1="{py(ea):.1f}" x2="{px(pb):.1f}" '
                       f'y2="{py(eb):.1f}" stroke="{colour}" stroke-dasharray="4 4"/>')
        y = T + 16 + 18 * i
        svg.append(f'<line x1="{W - R + 10}" y1="{y - 4}" x2="{W - R + 30}" y2="{y - 4}" '
                   f'stroke="{colour}" stroke-width="2"/>')
        svg.append(f'<text x="{W - R + 36}" y="{y}">{label}</text>')
    if not time:
        y = T + 16 + 18 * len(curves)
        svg.append(f'<line x1="{W - R + 10}" y1="{y - 4}" x2="{W - R + 30}" y2="{y - 4}" '
                   f'stroke="black" stroke-dasharray="4 4"/>')
        svg.append(f'<text x="{W - R + 36}" y="{y}">slope -2/3</text>')
    svg.append("</svg>")
    open(out, "w").write("\n".join(svg) + "\n")


main()
