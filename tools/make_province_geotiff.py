#!/usr/bin/env python3
"""Writes a GeoTIFF of a whole province for planning runs (`embedmatch-prep
--plan-only`) without a province of imagery: a tiled, deflate-compressed RGB
raster whose every 512 px tile points at the same compressed bytes, so that a
100 km x 100 km raster at 0.25 m/px (400 000 px square, 160 Gpx) is a file of a
few megabytes that reads like real imagery.

    python3 tools/make_province_geotiff.py OUT.tif [--km 100] [--gsd 0.25] [--epsg 32634]

The tile is procedural texture (several scales of structure and colour), not
real imagery: the plan and the per-window cost do not depend on what is imaged.
Only the Python standard library is used.
"""
import argparse
import math
import struct
import sys
import zlib

TILE = 512


def texture_tile():
    """RGB bytes of one TILE x TILE tile with structure at several scales."""
    rows = []
    for y in range(TILE):
        row = bytearray(3 * TILE)
        for x in range(TILE):
            r = 128 + 60 * math.sin(x / 23.0) + 40 * math.cos(y / 57.0)
            g = 128 + 70 * math.sin((x + 2 * y) / 41.0)
            b = (200 if (x // 37 + y // 29) % 3 == 0 else 60) + 20 * math.sin(y / 13.0)
            row[3 * x:3 * x + 3] = bytes(max(0, min(255, int(round(v)))) for v in (r, g, b))
        rows.append(bytes(row))
    return b"".join(rows)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out")
    p.add_argument("--km", type=float, default=100.0, help="side of the square, km")
    p.add_argument("--gsd", type=float, default=0.25, help="metres per pixel")
    p.add_argument("--epsg", type=int, default=32634, help="projected CRS (metres)")
    p.add_argument("--origin", type=float, nargs=2, default=(400000.0, 5600000.0),
                   metavar=("X", "Y"), help="map position of the top-left corner")
    a = p.parse_args()
    side = int(round(a.km * 1000.0 / a.gsd))
    if side < TILE or side > 4_000_000:
        sys.exit(f"make_province_geotiff: {side} px per side is outside {TILE}..4000000")
    across = math.ceil(side / TILE)
    count = across * across
    data = zlib.compress(texture_tile(), 6)

    # Layout: header, the one tile's bytes, the two tile arrays, the IFD and its
    # out-of-line values.
    data_off = 8
    offsets_off = data_off + len(data) + (len(data) & 1)
    counts_off = offsets_off + 4 * count
    ifd_off = counts_off + 4 * count
    geokeys = [1, 1, 0, 3, 1024, 0, 1, 1, 1025, 0, 1, 1, 3072, 0, 1, a.epsg]
    x0, y0 = a.origin
    entries = [  # (tag, type, count, value bytes)
        (256, 4, 1, struct.pack("<I", side)),
        (257, 4, 1, struct.pack("<I", side)),
        (258, 3, 3, struct.pack("<3H", 8, 8, 8)),
        (259, 3, 1, struct.pack("<H", 8)),
        (262, 3, 1, struct.pack("<H", 2)),
        (277, 3, 1, struct.pack("<H", 3)),
        (284, 3, 1, struct.pack("<H", 1)),
        (322, 3, 1, struct.pack("<H", TILE)),
        (323, 3, 1, struct.pack("<H", TILE)),
        (324, 4, count, None),
        (325, 4, count, None),
        (33550, 12, 3, struct.pack("<3d", a.gsd, a.gsd, 0.0)),
        (33922, 12, 6, struct.pack("<6d", 0.0, 0.0, 0.0, x0, y0, 0.0)),
        (34735, 3, len(geokeys), struct.pack(f"<{len(geokeys)}H", *geokeys)),
    ]
    extra_off = ifd_off + 2 + 12 * len(entries) + 4
    ifd = struct.pack("<H", len(entries))
    extra = b""
    for tag, typ, n, value in entries:
        if tag == 324:
            ifd += struct.pack("<HHII", tag, typ, n, offsets_off)
        elif tag == 325:
            ifd += struct.pack("<HHII", tag, typ, n, counts_off)
        elif len(value) <= 4:
            ifd += struct.pack("<HHI", tag, typ, n) + value.ljust(4, b"\0")
        else:
            ifd += struct.pack("<HHII", tag, typ, n, extra_off + len(extra))
            extra += value + (b"\0" if len(value) & 1 else b"")
    ifd += struct.pack("<I", 0)
    with open(a.out, "wb") as f:
        f.write(b"II" + struct.pack("<HI", 42, ifd_off))
        f.write(data + (b"\0" if len(data) & 1 else b""))
        f.write(struct.pack("<I", data_off) * count)
        f.write(struct.pack("<I", len(data)) * count)
        f.write(ifd + extra)
    print(f"{a.out}: {side} x {side} px at {a.gsd} m/px ({a.km:g} km square, "
          f"{count} tiles sharing one), EPSG:{a.epsg}", file=sys.stderr)


if __name__ == "__main__":
    main()
