"""Generate the visual meshes of the eight scene objects as Wavefront .obj files.

Run from anywhere: ``python assets/objects/make_meshes.py``. Writes ``assets/objects/meshes/*.obj``
(committed, so the package never needs to run this). Units are metres; every object's body origin is
the centre of its resting bottom (z = 0 is the support surface).

Meshes are closed (watertight) surfaces of revolution ("lathe" meshes) built from a 2-D profile, a
tube swept along the baseball seam and a C-shaped tube for the mug handle. They are visual-only in the
MJCF (contype/conaffinity 0); collisions use primitive proxies MJX supports.
"""

from __future__ import annotations

import os

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "meshes")


def _catmull_rom(points, samples_per_segment=3):
    """Smooth open curve through the given (r, z) control points (endpoints kept)."""
    p = np.asarray(points, float)
    p = np.vstack([2 * p[0] - p[1], p, 2 * p[-1] - p[-2]])
    out = []
    for i in range(1, len(p) - 2):
        p0, p1, p2, p3 = p[i - 1], p[i], p[i + 1], p[i + 2]
        for t in np.linspace(0, 1, samples_per_segment, endpoint=False):
            t2, t3 = t * t, t * t * t
            out.append(
                0.5
                * ((2 * p1) + (-p0 + p2) * t + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t2 + (-p0 + 3 * p1 - 3 * p2 + p3) * t3)
            )
    out.append(p[-2])
    out = np.array(out)
    out[:, 0] = np.maximum(out[:, 0], 0.0)
    return out


def lathe(profile, segments=32):
    """Revolve an (r, z) profile about the z axis. Profile points with r == 0 become single poles.

    The profile must start and end on the axis (r == 0) for a closed surface; it is traversed so that
    faces point outward when the profile runs bottom -> outside -> top (-> inside -> back to axis).
    """
    prof = np.asarray(profile, float)
    verts, rings = [], []
    ang = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    for r, z in prof:
        if r <= 1e-9:
            rings.append([len(verts)])
            verts.append((0.0, 0.0, z))
        else:
            idx = list(range(len(verts), len(verts) + segments))
            verts.extend((r * np.cos(a), r * np.sin(a), z) for a in ang)
            rings.append(idx)
    faces = []
    for ra, rb in zip(rings[:-1], rings[1:]):
        if len(ra) == 1 and len(rb) == 1:
            continue
        if len(ra) == 1:
            for j in range(segments):
                faces.append((ra[0], rb[j], rb[(j + 1) % segments]))
        elif len(rb) == 1:
            for j in range(segments):
                faces.append((ra[j], rb[0], ra[(j + 1) % segments]))
        else:
            for j in range(segments):
                k = (j + 1) % segments
                faces.append((ra[j], rb[j], rb[k]))
                faces.append((ra[j], rb[k], ra[k]))
    return np.array(verts), np.array(faces)


def tube(curve, radius, sides=8, closed=True):
    """Tube of the given radius swept along a 3-D polyline (parallel-transport frames)."""
    c = np.asarray(curve, float)
    n = len(c)
    tang = np.roll(c, -1, 0) - np.roll(c, 1, 0) if closed else np.gradient(c, axis=0)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    ref = np.array([0.0, 0.0, 1.0]) if abs(tang[0, 2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    nrm = np.cross(tang[0], ref)
    nrm /= np.linalg.norm(nrm)
    verts, frames = [], []
    for i in range(n):
        nrm = nrm - tang[i] * np.dot(nrm, tang[i])
        nrm /= np.linalg.norm(nrm)
        frames.append((nrm.copy(), np.cross(tang[i], nrm)))
    ang = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    for i in range(n):
        a, b = frames[i]
        for t in ang:
            verts.append(c[i] + radius * (np.cos(t) * a + np.sin(t) * b))
    faces = []
    last = n if closed else n - 1
    for i in range(last):
        i2 = (i + 1) % n
        for j in range(sides):
            k = (j + 1) % sides
            a0, a1, b0, b1 = i * sides + j, i * sides + k, i2 * sides + j, i2 * sides + k
            faces.append((a0, b0, b1))
            faces.append((a0, b1, a1))
    verts = np.array(verts)
    if not closed:  # cap the ends
        for ring, flip in ((0, True), (n - 1, False)):
            centre = len(verts)
            verts = np.vstack([verts, c[ring]])
            for j in range(sides):
                k = (j + 1) % sides
                f = (centre, ring * sides + k, ring * sides + j)
                faces.append(f if flip else f[::-1])
    return verts, np.array(faces)


def signed_volume(verts, faces):
    """Volume enclosed by a triangle mesh; positive when the faces wind outward."""
    a, b, c = (verts[faces[:, i]] for i in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def outward(verts, faces):
    """Flip the winding if needed so that the normals point outward (the renderer culls back faces)."""
    return (verts, faces) if signed_volume(verts, faces) > 0 else (verts, faces[:, ::-1])


def write_obj(name, verts, faces):
    os.makedirs(OUT, exist_ok=True)
    path = os.path.join(OUT, f"{name}.obj")
    with open(path, "w") as f:
        f.write(f"# {name}: generated by assets/objects/make_meshes.py\n")
        for v in verts:
            f.write(f"v {v[0]:.6f} {v[1]:.6f} {v[2]:.6f}\n")
        for a, b, c in faces:
            f.write(f"f {a + 1} {b + 1} {c + 1}\n")
    return path


def meshes():
    """name -> (verts, faces) of every generated mesh."""
    out = {}
    # Apple: round, slightly wider than tall, dimples at both poles.
    out["apple_body"] = lathe(
        _catmull_rom(
            [
                (0.0, 0.007),
                (0.008, 0.003),
                (0.02, 0.0005),
                (0.032, 0.007),
                (0.039, 0.022),
                (0.0405, 0.037),
                (0.038, 0.053),
                (0.031, 0.066),
                (0.019, 0.0725),
                (0.008, 0.069),
                (0.0, 0.063),
            ]
        )
    )
    # Peach: rounder and a little smaller, shallow top dimple.
    out["peach_body"] = lathe(
        _catmull_rom(
            [
                (0.0, 0.002),
                (0.015, 0.0005),
                (0.029, 0.008),
                (0.0365, 0.024),
                (0.0375, 0.038),
                (0.034, 0.053),
                (0.025, 0.064),
                (0.012, 0.0695),
                (0.0, 0.066),
            ]
        )
    )
    # Pear: bulbous bottom, narrow neck, ~10 cm tall.
    out["pear_body"] = lathe(
        _catmull_rom(
            [
                (0.0, 0.003),
                (0.016, 0.0005),
                (0.029, 0.009),
                (0.0345, 0.024),
                (0.033, 0.038),
                (0.026, 0.051),
                (0.019, 0.062),
                (0.0165, 0.073),
                (0.0145, 0.084),
                (0.009, 0.093),
                (0.0, 0.0955),
            ]
        )
    )
    # Bowl: 12 cm wide, 5 cm tall, foot ring, thin wall.
    outer = _catmull_rom([(0.032, 0.006), (0.042, 0.010), (0.052, 0.021), (0.058, 0.035), (0.0605, 0.05)])
    inner = _catmull_rom(
        [(0.0565, 0.05), (0.0545, 0.036), (0.048, 0.023), (0.036, 0.013), (0.018, 0.009), (0.0, 0.0085)]
    )
    out["bowl_body"] = lathe(
        np.vstack([[(0.0, 0.0), (0.03, 0.0), (0.031, 0.004)], outer, [(0.0605, 0.0515), (0.0585, 0.052)], inner])
    )
    # Cup: tapered beaker, 9 cm tall, no handle.
    out["cup_body"] = lathe(
        [
            (0.0, 0.0),
            (0.027, 0.0),
            (0.0285, 0.002),
            (0.0355, 0.09),
            (0.0365, 0.091),
            (0.0365, 0.0925),
            (0.0335, 0.0925),
            (0.0255, 0.005),
            (0.0, 0.005),
        ]
    )
    # Mug: straight cylinder, 8.5 cm tall, thick wall.
    out["mug_body"] = lathe(
        [
            (0.0, 0.0),
            (0.033, 0.0),
            (0.035, 0.002),
            (0.035, 0.083),
            (0.034, 0.085),
            (0.031, 0.085),
            (0.030, 0.083),
            (0.030, 0.007),
            (0.0, 0.007),
        ]
    )
    # Mug handle: C-shaped tube on +x, in the x-z plane.
    t = np.linspace(-np.pi / 2 - 0.25, np.pi / 2 + 0.25, 28)
    handle = np.stack([0.031 + 0.024 * np.cos(t), np.zeros_like(t), 0.044 + 0.026 * np.sin(t)], 1)
    out["mug_handle"] = tube(handle, 0.0055, sides=10, closed=False)
    # Plate: 12.4 cm wide, 1.5 cm tall, with a raised rim.
    out["plate_body"] = lathe(
        [
            (0.0, 0.0),
            (0.038, 0.0),
            (0.041, 0.003),
            (0.044, 0.0045),
            (0.055, 0.011),
            (0.0615, 0.0145),
            (0.062, 0.0155),
            (0.0605, 0.0158),
            (0.054, 0.0128),
            (0.044, 0.0075),
            (0.0, 0.0068),
        ],
        segments=40,
    )
    # Plate rim band (coloured ring just above the rim surface).
    out["plate_rim"] = lathe(
        [(0.0545, 0.0132), (0.0548, 0.0136), (0.0600, 0.0163), (0.0596, 0.0167), (0.0541, 0.0138), (0.0545, 0.0132)],
        segments=40,
    )
    # Baseball seam: the classic two-lobe curve on a sphere of radius 0.0372 centred at z = 0.0372.
    s = np.linspace(0, 2 * np.pi, 160, endpoint=False)
    a, b = 0.68, 0.32
    seam = np.stack(
        [a * np.cos(s) + b * np.cos(3 * s), a * np.sin(s) - b * np.sin(3 * s), 2 * np.sqrt(a * b) * np.sin(2 * s)], 1
    )
    seam = 0.0372 * seam / np.linalg.norm(seam, axis=1, keepdims=True) + np.array([0, 0, 0.0372])
    out["baseball_seam"] = tube(seam, 0.0024, sides=6, closed=True)
    return out


def main():
    for name, (v, f) in meshes().items():
        v, f = outward(v, f)
        print(write_obj(name, v, f), len(v), "verts", len(f), "faces", f"volume {signed_volume(v, f) * 1e6:.1f} cm^3")


if __name__ == "__main__":
    main()
