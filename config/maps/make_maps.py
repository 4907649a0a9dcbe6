"""Write the gridded maps of the example scenarios (config/grid_*.yaml) into config/maps/.

    .venv/bin/python config/maps/make_maps.py        # rewrites the files below

* ``fig4_eq36.npz``: eq. (36) (psi = (6 + cos 3x + cos 3y) exp(-|q|^2/25)) sampled at
  0.05 m on [-15, 15]^2 (601 x 601 nodes), array ``psi``, float32 in a compressed
  .npz (1.4 MB instead of 2.9 MB of float64; the rounding, <= 4.8e-7 of psi <= 8, moves
  the orbit centres by < 1e-5 m, test/test_grid_fields.py) -- config/grid_fig4.yaml;
* ``two_sources.pgm`` + ``two_sources.yaml``: a ROS map-server map (16-bit PGM, 0.1 m
  cells on [-10, 10]^2) of :func:`two_sources`: a strong narrow source, a weaker broad
  one, a ridge and a broad background -- config/grid_two_sources.yaml (value_min 0, value_max
  :data:`TWO_SOURCES_MAX`).

The data are deterministic: running the script again writes the same arrays.
"""
from __future__ import annotations

import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))

#: eq. (36) sample spacing (m) and half-width of the square (m)
EQ36_H, EQ36_HALF = 0.05, 15.0
#: two_sources: cell side (m), half-width (m), the signal of the brightest grey level
TWO_SOURCES_H, TWO_SOURCES_HALF, TWO_SOURCES_MAX = 0.1, 10.0, 1.25
#: (amplitude, centre, width): the strong narrow source and the weak broad one
STRONG = (1.0, (4.0, 3.0), 1.0)
WEAK = (0.6, (-3.0, -3.0), 2.2)
#: the ridge: amplitude, from, to, half-width (a Gaussian profile across a segment)
RIDGE = (0.3, (-6.0, 3.5), (1.5, 3.5), 0.35)
#: a broad background (amplitude, width): no region of the map is flat to the 16-bit grey
#: levels (a plateau of one grey level would give psi_bar degenerate critical points)
BACKGROUND = (0.1, 8.0)


def eq36(x, y):
    """eq. (36) with the paper's constants."""
    return (6.0 + np.cos(3.0 * x) + np.cos(3.0 * y)) * np.exp(-(x * x + y * y) / 25.0)


def two_sources(x, y):
    """psi of the two-sources map: STRONG + WEAK (Gaussians) + RIDGE + BACKGROUND (signal units)."""
    out = BACKGROUND[0] * np.exp(-(x * x + y * y) / (2 * BACKGROUND[1] ** 2))
    for a, (cx, cy), w in (STRONG, WEAK):
        out += a * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * w * w))
    a, p0, p1, w = RIDGE
    d = np.subtract(p1, p0)
    s = np.clip(((x - p0[0]) * d[0] + (y - p0[1]) * d[1]) / (d @ d), 0.0, 1.0)
    dist2 = (x - p0[0] - s * d[0]) ** 2 + (y - p0[1] - s * d[1]) ** 2
    return out + a * np.exp(-dist2 / (2 * w * w))


def axis(half, h):
    """The nodes -half, -half + h, .., half (exactly 2 half / h + 1 of them)."""
    n = int(round(2 * half / h)) + 1
    return -half + h * np.arange(n)


def write_eq36(directory=HERE):
    x = axis(EQ36_HALF, EQ36_H)
    X, Y = np.meshgrid(x, x)                       # [j, i]: rows along y
    path = os.path.join(directory, 'fig4_eq36.npz')
    np.savez_compressed(path, psi=eq36(X, Y).astype(np.float32))
    return path


def write_two_sources(directory=HERE):
    from PIL import Image
    x = axis(TWO_SOURCES_HALF, TWO_SOURCES_H)
    X, Y = np.meshgrid(x, x)
    psi = two_sources(X, Y)
    if psi.max() > TWO_SOURCES_MAX:
        raise SystemExit(f'two_sources: max psi {psi.max():g} exceeds TWO_SOURCES_MAX')
    grey = np.rint(psi / TWO_SOURCES_MAX * 65535).astype(np.uint16)[::-1]   # image row 0 = top
    image = os.path.join(directory, 'two_sources.pgm')
    Image.fromarray(grey).save(image)
    half = 0.5 * TWO_SOURCES_H
    with open(os.path.join(directory, 'two_sources.yaml'), 'w', encoding='utf-8') as fh:
        fh.write('# ROS map-server map written by make_maps.py: two sources and a ridge (16-bit PGM).\n'
                 '# The origin is the lower-left corner of the lower-left pixel; pixel centres are at\n'
                 f'# -{TWO_SOURCES_HALF:g} .. {TWO_SOURCES_HALF:g} m every {TWO_SOURCES_H:g} m.\n'
                 'image: two_sources.pgm\n'
                 f'resolution: {TWO_SOURCES_H}\n'
                 f'origin: [{-TWO_SOURCES_HALF - half}, {-TWO_SOURCES_HALF - half}, 0.0]\n'
                 'negate: 0\n'
                 'occupied_thresh: 0.65\n'
                 'free_thresh: 0.196\n')
    return image


if __name__ == '__main__':
    for p in (write_eq36(), write_two_sources()):
        print(p, os.path.getsize(p), 'bytes', file=sys.stderr)
