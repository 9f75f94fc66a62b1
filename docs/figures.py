#!/usr/bin/env python3
"""Side-by-side figures for docs/results.md from the PNGs a sweep keeps in DIR/renders/.

Standard library only (no Pillow on the build machine): reads 8-bit RGB/RGBA PNGs, places
images side by side (scaled up by pixel repetition, or down by a box filter when SCALE is 1/N,
2 px white gaps) and writes a PNG. Downscaling averages the 8-bit values: it is for an overview
of a 1024-wide render, and hides the noise a crop at SCALE 1 shows.

usage: figures.py OUT.png SCALE [--crop X0,Y0,X1,Y1] IN.png...
"""
import struct
import sys
import zlib


def read_png(path):
    data = open(path, "rb").read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    pos, idat, w, h, ctype = 8, b"", 0, 0, 2
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            w, h, depth, ctype, _, _, interlace = struct.unpack(">IIBBBBB", body)
            assert depth == 8 and ctype in (2, 6) and interlace == 0, (path, depth, ctype)
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    bpp = 3 if ctype == 2 else 4
    raw = zlib.decompress(idat)
    stride = w * bpp
    rows, prev = [], bytearray(stride)
    for y in range(h):
        f = raw[y * (stride + 1)]
        line = bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - bpp] if i >= bpp else 0
            b = prev[i]
            c = prev[i - bpp] if i >= bpp else 0
            if f == 1:
                line[i] = (line[i] + a) & 255
            elif f == 2:
                line[i] = (line[i] + b) & 255
            elif f == 3:
                line[i] = (line[i] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
                line[i] = (line[i] + pred) & 255
        rows.append([tuple(line[x * bpp:x * bpp + 3]) for x in range(w)])
        prev = line
    return rows


def write_png(path, rows):
    h, w = len(rows), len(rows[0])
    raw = b"".join(b"\x00" + bytes(c for px in row for c in px) for row in rows)

    def chunk(kind, body):
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))

    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")
    open(path, "wb").write(png)


def shrink(im, n):
    h, w = len(im) // n, len(im[0]) // n
    return [[tuple(sum(im[y * n + j][x * n + i][c] for j in range(n) for i in range(n)) // (n * n)
                   for c in range(3)) for x in range(w)] for y in range(h)]


def main(argv):
    out, rest = argv[0], argv[2:]
    scale, down = (1, int(argv[1][2:])) if argv[1].startswith("1/") else (int(argv[1]), 1)
    crop = None
    if rest and rest[0] == "--crop":
        crop = [int(v) for v in rest[1].split(",")]
        rest = rest[2:]
    images = []
    for p in rest:
        im = read_png(p)
        if crop:
            x0, y0, x1, y1 = crop
            im = [row[x0:x1] for row in im[y0:y1]]
        im = [[px for px in row for _ in range(scale)] for row in im for _ in range(scale)]
        if down > 1:
            im = shrink(im, down)
        images.append(im)
    h = max(len(im) for im in images)
    gap = [(255, 255, 255)] * 2
    rows = []
    for y in range(h):
        row = []
        for i, im in enumerate(images):
            if i:
                row += gap
            row += im[y] if y < len(im) else [(255, 255, 255)] * len(im[0])
        rows.append(row)
    write_png(out, rows)


if __name__ == "__main__":
    main(sys.argv[1:])
