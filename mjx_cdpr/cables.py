"""Cable geometry and tensions of the CDPR: four cables from one attach point over four top pulleys. Pure JAX.

API (``index`` is a ``robot.ModelIndex``; only its cable fields are read):

- ``NUM_CABLES``: 4.
- ``cable_geometry(geo, attach, xp=jnp) -> (lengths, first wrap points, last wrap points)``: the EE-side
  length of each cable (attach point -> over the top pulley -> to the cable's mid-height site), computed
  exactly as MuJoCo wraps the tendon over a cylinder with a sidesite. ``geo`` is a ModelIndex or a dict
  of its pulley fields; ``xp=numpy`` runs it in float64 (``robot.make_index`` uses it at build time).
- ``cable_lengths(index, attach_pos)``: the EE-side lengths (..., 4) for attach point(s) (..., 3).
- ``cable_directions(index, attach_pos)``: unit vectors (..., 4, 3) from the attach point along each cable.
- ``measured_cable_lengths(index, data)``: the same lengths read off ``data.ten_length`` and the slider
  positions (works for ``mujoco.MjData`` and MJX ``Data`` of either impl).
- ``taut_slider_positions(index, ee_pos)``: slider positions that put every tendon at its length limit.
- ``tension_split(directions, force)``: cable tensions producing a net force, the slackest maximal
  (``tension_basis`` + ``split_force`` when one geometry serves several forces).
- ``static_tensions(index, ee_pos)``: static cable tensions (N) holding the EE at rest (> 2 N each
  anywhere in the workspace).

Conventions: tendon length = cable length + ``index.cable_const`` + ``index.slider_dl_dq`` * slider
position; the cables attach ``index.attach_offset`` above the EE base origin.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

NUM_CABLES = 4

_MINVAL = 1e-15


def cable_geometry(geo, attach, xp=jnp):
    """EE-side cable lengths for an attach point. ``geo``: a ModelIndex or a dict with its pulley fields.

    Returns (lengths (..., 4), first wrap point (..., 4, 3), last wrap point (..., 4, 3)). ``xp`` is the
    array module: ``jax.numpy`` (traceable, default) or ``numpy`` (float64, used at build time).
    """
    jnp = xp  # noqa: F811 -- the same code runs on numpy and jax.numpy
    get = geo.get if isinstance(geo, dict) else (lambda k: getattr(geo, k))
    c = jnp.asarray(get("pulley_pos"))
    mat = jnp.asarray(get("pulley_mat"))
    rad = jnp.asarray(get("pulley_radius"))
    side = jnp.asarray(get("pulley_side"))
    mid = jnp.asarray(get("cable_mid"))
    x0 = jnp.asarray(attach)[..., None, :]
    # local frames: p = R^T (x - c)
    p0 = jnp.einsum("cji,...cj->...ci", mat, x0 - c)
    p1 = jnp.einsum("cji,cj->ci", mat, mid - c)
    s = jnp.einsum("cji,cj->ci", mat, side - c)
    p1 = jnp.broadcast_to(p1, p0.shape)
    sd = s[:, :2] / jnp.linalg.norm(s[:, :2], axis=-1, keepdims=True) * rad[:, None]

    d0, d1 = p0[..., :2], p1[..., :2]
    sq0 = jnp.sum(d0 * d0, -1)
    sq1 = jnp.sum(d1 * d1, -1)
    r2 = rad * rad
    sqrt0 = jnp.sqrt(jnp.maximum(_MINVAL, sq0 - r2))
    sqrt1 = jnp.sqrt(jnp.maximum(_MINVAL, sq1 - r2))

    def tangents(sgn):
        a0 = (d0[..., 0] * r2 + sgn * rad * d0[..., 1] * sqrt0) / sq0
        a1 = (d0[..., 1] * r2 - sgn * rad * d0[..., 0] * sqrt0) / sq0
        b0 = (d1[..., 0] * r2 - sgn * rad * d1[..., 1] * sqrt1) / sq1
        b1 = (d1[..., 1] * r2 + sgn * rad * d1[..., 0] * sqrt1) / sq1
        return jnp.stack([a0, a1], -1), jnp.stack([b0, b1], -1)

    ta_p, tb_p = tangents(1.0)
    ta_m, tb_m = tangents(-1.0)

    def goodness(ta, tb):
        mean = ta + tb
        mean = mean / jnp.maximum(_MINVAL, jnp.linalg.norm(mean, axis=-1, keepdims=True))
        good = jnp.sum(mean * sd, -1)
        return jnp.where(_segments_cross(d0, ta, d1, tb, xp), -10000.0, good)

    use_plus = goodness(ta_p, tb_p) >= goodness(ta_m, tb_m)
    ta = jnp.where(use_plus[..., None], ta_p, ta_m)
    tb = jnp.where(use_plus[..., None], tb_p, tb_m)
    # arc length between the tangent points (MuJoCo's length_circle)
    na = ta / jnp.linalg.norm(ta, axis=-1, keepdims=True)
    nb = tb / jnp.linalg.norm(tb, axis=-1, keepdims=True)
    ang = jnp.arccos(jnp.clip(jnp.sum(na * nb, -1), -1.0, 1.0))
    cross = ta[..., 1] * tb[..., 0] - ta[..., 0] * tb[..., 1]
    flip = ((cross > 0) & ~use_plus) | ((cross < 0) & use_plus)
    arc = rad * jnp.where(flip, 2 * jnp.pi - ang, ang)
    # axial (cylinder z) interpolation and 3-D wrap length
    l0 = jnp.linalg.norm(d0 - ta, axis=-1)
    l1 = jnp.linalg.norm(d1 - tb, axis=-1)
    total = l0 + arc + l1
    z0 = p0[..., 2] + (p1[..., 2] - p0[..., 2]) * l0 / total
    z1 = p0[..., 2] + (p1[..., 2] - p0[..., 2]) * (l0 + arc) / total
    arc3 = jnp.sqrt(arc * arc + (z1 - z0) ** 2)
    w0 = jnp.einsum("cij,...cj->...ci", mat, jnp.concatenate([ta, z0[..., None]], -1)) + c
    w1 = jnp.einsum("cij,...cj->...ci", mat, jnp.concatenate([tb, z1[..., None]], -1)) + c
    length = jnp.linalg.norm(x0 - w0, axis=-1) + arc3 + jnp.linalg.norm(w1 - mid, axis=-1)
    return length, w0, w1


def _segments_cross(p1, p2, p3, p4, xp=jnp):
    """Whether 2-D segments p1-p2 and p3-p4 intersect (MuJoCo's is_intersect)."""
    jnp = xp  # noqa: F811
    det = (p4[..., 1] - p3[..., 1]) * (p2[..., 0] - p1[..., 0]) - (p4[..., 0] - p3[..., 0]) * (p2[..., 1] - p1[..., 1])
    safe = jnp.where(jnp.abs(det) < _MINVAL, 1.0, det)
    a = (
        (p4[..., 0] - p3[..., 0]) * (p1[..., 1] - p3[..., 1]) - (p4[..., 1] - p3[..., 1]) * (p1[..., 0] - p3[..., 0])
    ) / safe
    b = (
        (p2[..., 0] - p1[..., 0]) * (p1[..., 1] - p3[..., 1]) - (p2[..., 1] - p1[..., 1]) * (p1[..., 0] - p3[..., 0])
    ) / safe
    hit = (a >= 0) & (a <= 1) & (b >= 0) & (b <= 1)
    return jnp.where(jnp.abs(det) < _MINVAL, False, hit)


def cable_lengths(index: Any, attach_pos: jax.Array) -> jax.Array:
    """EE-side cable lengths (..., 4) for cable attach point(s) ``attach_pos`` (..., 3)."""
    return cable_geometry(index, attach_pos)[0]


def cable_directions(index: Any, attach_pos: jax.Array) -> jax.Array:
    """Unit vectors (..., 4, 3) from the attach point towards each cable's top pulley contact."""
    w0 = cable_geometry(index, attach_pos)[1]
    v = w0 - jnp.asarray(attach_pos)[..., None, :]
    return v / jnp.linalg.norm(v, axis=-1, keepdims=True)


def measured_cable_lengths(index: Any, data: Any) -> jax.Array:
    """EE-side cable lengths (4,) read from tendon lengths and slider positions of ``data``."""
    ten = jnp.asarray(data.ten_length)[index.tendon_ids]
    q = jnp.asarray(data.qpos)[index.slider_qpos_adr]
    return ten - index.cable_const - index.slider_dl_dq * q


def taut_slider_positions(index: Any, ee_pos: jax.Array) -> jax.Array:
    """Slider positions (..., 4) at which every tendon is exactly at its length limit."""
    attach = jnp.asarray(ee_pos) + index.attach_offset
    return (index.cable_max_length - index.cable_const - cable_lengths(index, attach)) / index.slider_dl_dq


def tension_basis(directions: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(pinv (..., 4, 3), null (..., 4)) of the cable direction matrix u (..., 4, 3).

    Every split of a net force f over four cables on one point is pinv @ f + a * null: the
    minimum-norm solution plus a multiple of the unit null vector of u^T.
    """
    u = directions
    pinv = jnp.einsum("...ci,...ij->...cj", u, jnp.linalg.inv(jnp.einsum("...ci,...cj->...ij", u, u)))
    cols = [[j for j in range(NUM_CABLES) if j != i] for i in range(NUM_CABLES)]
    n = jnp.stack([(-1.0) ** i * jnp.linalg.det(u[..., cols[i], :]) for i in range(NUM_CABLES)], -1)
    return pinv, n / jnp.linalg.norm(n, axis=-1, keepdims=True)


def split_force(pinv: jax.Array, null: jax.Array, force: jax.Array) -> jax.Array:
    """The split of ``force`` (..., 3) whose smallest tension is largest (see ``tension_basis``)."""
    t0 = jnp.einsum("...cj,...j->...c", pinv, force)
    # maximise min_i (t0_i + a n_i): the optimum is where a rising and a falling line cross
    num = t0[..., None, :] - t0[..., :, None]  # [i, j] = t0_j - t0_i
    den = null[..., :, None] - null[..., None, :]  # [i, j] = n_i - n_j
    ok = jnp.abs(den) > 1e-9
    a = jnp.where(ok, num / jnp.where(ok, den, 1.0), 0.0)
    a = a.reshape(a.shape[:-2] + (-1,))
    a = jnp.concatenate([a, jnp.zeros(a.shape[:-1] + (1,))], -1)
    t_all = t0[..., None, :] + a[..., :, None] * null[..., None, :]  # (..., candidates, 4)
    best = jnp.argmax(jnp.min(t_all, -1), -1)
    return jnp.take_along_axis(t_all, best[..., None, None], -2)[..., 0, :]


def tension_split(directions: jax.Array, force: jax.Array) -> jax.Array:
    """Cable tensions (..., 4) with sum_i t_i * directions_i == force, the smallest tension maximal.

    ``directions`` (..., 4, 3) are unit vectors from the attach point along each cable, ``force`` (..., 3)
    the net force the cables must apply. A negative result means no all-pulling split exists.
    """
    return split_force(*tension_basis(directions), force)


def static_tensions(index: Any, ee_pos: jax.Array) -> jax.Array:
    """Cable tensions (..., 4) in N holding the EE at rest at ``ee_pos`` (see ``tension_split``)."""
    u = cable_directions(index, jnp.asarray(ee_pos) + index.attach_offset)
    return tension_split(u, jnp.array([0.0, 0.0, index.ee_mass * index.gravity]))
