#!/usr/bin/env python3
"""Artist-style MatCaps for the tests and the README: painted-looking, LDR, 8-bit sRGB PNGs
of a lit sphere, made from scratch here (no third-party images), so they are the project's
own, under the project's licence.

Each MatCap is painted the way a MatCap artist paints one: a soft key light wrapped around
the ball, a cooler fill or rim, a bounce from below, one or two highlights with a hand-made
shape (a rectangular softbox, an elongated window, a round spot), and low-frequency
"brush" unevenness; values clipped to [0, 1] like any LDR painting. A mirror-like one
reflects a painted studio (horizon, floor, softboxes) with a slight blur.

    python3 tools/matcaps.py --out tests/data/matcaps        # needs numpy only (PNGs written by zlib)

Deterministic (fixed seeds); writes clay.png, chrome.png, jade.png at 256x256.
"""
import argparse
import os
import struct
import zlib

import numpy as np

SIZE = 256


def sphere(size):
    y, x = np.mgrid[0:size, 0:size]
    u = 2.0 * (x + 0.5) / size - 1.0
    v = 1.0 - 2.0 * (y + 0.5) / size
    r2 = u * u + v * v
    inside = r2 < 1.0
    z = np.sqrt(np.clip(1.0 - r2, 0.0, 1.0))
    return np.stack([u, v, z], -1), inside


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def brush_noise(size, seed, scale=6, amount=0.05):
    """Low-frequency value noise: bilinear upsampling of a coarse random grid."""
    rng = np.random.default_rng(seed)
    g = rng.standard_normal((scale + 2, scale + 2))
    t = np.linspace(0, scale, size)
    i = np.floor(t).astype(int)
    f = t - i
    a = g[np.ix_(i, i)] * (1 - f)[:, None] * (1 - f)[None, :]
    a += g[np.ix_(i + 1, i)] * f[:, None] * (1 - f)[None, :]
    a += g[np.ix_(i, i + 1)] * (1 - f)[:, None] * f[None, :]
    a += g[np.ix_(i + 1, i + 1)] * f[:, None] * f[None, :]
    return 1.0 + amount * a


def reflect(n):
    return 2.0 * n[..., 2:3] * n - np.array([0.0, 0.0, 1.0])


def box_light(r, centre, right, up, half_w, half_h, softness):
    """A soft rectangle seen in direction r: 1 inside, smooth falloff at the edges."""
    c, rt, upv = unit(centre), unit(right), unit(up)
    d = r @ c
    pu = (r @ rt) / np.maximum(d, 1e-3)
    pv = (r @ upv) / np.maximum(d, 1e-3)
    edge = lambda p, h: np.clip((h - np.abs(p)) / softness + 0.5, 0, 1)
    return np.where(d > 0, edge(pu, half_w) * edge(pv, half_h), 0.0)


def clay(n):
    key = unit([-0.5, 0.6, 0.65])
    wrap = np.clip((n @ key + 0.3) / 1.3, 0, 1) ** 1.4
    rim = np.clip(1.0 - n[..., 2], 0, 1) ** 3
    bounce = np.clip(-n[..., 1], 0, 1) ** 2
    base = np.array([0.72, 0.38, 0.28])
    col = base * (0.12 + 0.95 * wrap)[..., None] + np.array([0.25, 0.32, 0.45]) * (0.5 * rim)[..., None]
    col += np.array([0.35, 0.22, 0.12]) * (0.25 * bounce)[..., None]
    r = reflect(n)
    spot = np.exp(-(1.0 - np.clip(r @ key, -1, 1)) / 0.012)
    col += 0.45 * spot[..., None]
    return col


def chrome(n):
    r = reflect(n)
    up = r[..., 1]
    sky = np.array([0.75, 0.8, 0.88]) * (0.55 + 0.45 * np.clip(up, 0, 1))[..., None]
    floor = np.array([0.16, 0.14, 0.13]) * (0.6 + 0.4 * np.clip(-up, 0, 1))[..., None]
    horizon = 1.0 / (1.0 + np.exp(-up / 0.03))
    col = sky * horizon[..., None] + floor * (1 - horizon)[..., None]
    for centre, w, h in [([-0.6, 0.55, 0.58], 0.35, 0.2), ([0.75, 0.2, 0.63], 0.12, 0.45)]:
        col += 0.9 * box_light(r, centre, np.cross([0, 1, 0], unit(centre)), [0, 1, 0], w, h, 0.04)[..., None]
    return col


def jade(n):
    key = unit([0.45, 0.55, 0.7])
    diff = np.clip(n @ key, 0, 1)
    base = np.array([0.18, 0.55, 0.34])
    col = base * (0.08 + 0.85 * diff)[..., None] + np.array([0.1, 0.3, 0.25]) * (0.2 * np.clip(-n[..., 1], 0, 1))[..., None]
    r = reflect(n)
    window = box_light(r, key, np.cross([0, 1, 0], key), [0, 1, 0], 0.08, 0.18, 0.02)
    second = np.exp(-(1.0 - np.clip(r @ unit([-0.7, -0.2, 0.68]), -1, 1)) / 0.004)
    col += 0.95 * window[..., None] + 0.5 * second[..., None]
    return col


def srgb8(linear):
    c = np.clip(linear, 0.0, 1.0)
    s = np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)
    return (s * 255.0 + 0.5).astype(np.uint8)


def write_png(path, rgb8):
    h, w, _ = rgb8.shape
    raw = b"".join(b"\x00" + rgb8[y].tobytes() for y in range(h))
    chunk = lambda t, d: struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)
    data = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    data += chunk(b"sRGB", b"\x00") + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")
    with open(path, "wb") as f:
        f.write(data)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "tests", "data", "matcaps"))
    ap.add_argument("--size", type=int, default=SIZE)
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    n, inside = sphere(args.size)
    for k, (name, paint) in enumerate([("clay", clay), ("chrome", chrome), ("jade", jade)]):
        col = paint(n) * brush_noise(args.size, seed=k)[..., None]
        col = np.where(inside[..., None], col, 0.0)
        write_png(os.path.join(args.out, f"{name}.png"), srgb8(col))
        print(f"wrote {name}.png")


if __name__ == "__main__":
    main()
