"""The numba kernels of the XPBD cloth solver (see ``cloth.py`` for the model they step)."""

from __future__ import annotations

import numpy as np
from numba import njit

_BOTH = 2  # sewing.BOTH: a welded seam vertex belongs to both panels


@njit(cache=True)
def _cell_hash(ix: int, iy: int, iz: int, mask: int) -> int:
    return ((ix * 92837111) ^ (iy * 689287499) ^ (iz * 283923481)) & mask


@njit(cache=True)
def _build_pairs(x, uv, panel, coll_d, search_d, pairs):
    """Fill ``pairs`` with vertex pairs closer than ``search_d`` that may collide; count."""
    n = x.shape[0]
    size = 1
    while size < 2 * n:
        size *= 2
    mask = size - 1
    cells = np.empty((n, 3), np.int64)
    keys = np.empty(n, np.int64)
    inv = 1.0 / search_d
    for i in range(n):
        for k in range(3):
            cells[i, k] = int(np.floor(x[i, k] * inv))
        keys[i] = _cell_hash(cells[i, 0], cells[i, 1], cells[i, 2], mask)
    start = np.zeros(size + 1, np.int64)
    for i in range(n):
        start[keys[i] + 1] += 1
    for c in range(size):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        order[fill[keys[i]]] = i
        fill[keys[i]] += 1
    seen = np.empty(27, np.int64)
    count = 0
    cap = pairs.shape[0]
    exclude_d2 = (1.2 * coll_d) ** 2
    search_d2 = search_d * search_d
    for i in range(n):
        n_seen = 0
        for dx in range(-1, 2):
            for dy in range(-1, 2):
                for dz in range(-1, 2):
                    h = _cell_hash(cells[i, 0] + dx, cells[i, 1] + dy, cells[i, 2] + dz, mask)
                    dup = False
                    for s in range(n_seen):
                        if seen[s] == h:
                            dup = True
                    if dup:
                        continue
                    seen[n_seen] = h
                    n_seen += 1
                    for t in range(start[h], start[h + 1]):
                        j = order[t]
                        if j <= i:
                            continue
                        d2 = 0.0
                        for k in range(3):
                            d2 += (x[i, k] - x[j, k]) ** 2
                        if d2 > search_d2:
                            continue
                        same_sheet = panel[i] == panel[j] or panel[i] == _BOTH or panel[j] == _BOTH
                        if same_sheet:
                            du = (uv[i, 0] - uv[j, 0]) ** 2 + (uv[i, 1] - uv[j, 1]) ** 2
                            # Neighbours on the same sheet closer than the contact distance
                            # at rest are held apart by the mesh itself.
                            if du < exclude_d2:
                                continue
                        if count < cap:
                            pairs[count, 0] = i
                            pairs[count, 1] = j
                            count += 1
    return count


@njit(cache=True)
def _remove_spin(x, v, mass, pin):
    """Subtract the rigid rotation about the vertical axis through the pin from ``v``."""
    ang = 0.0
    inertia = 0.0
    for i in range(x.shape[0]):
        rx = x[i, 0] - x[pin, 0]
        ry = x[i, 1] - x[pin, 1]
        ang += mass[i] * (rx * v[i, 1] - ry * v[i, 0])
        inertia += mass[i] * (rx * rx + ry * ry)
    if inertia <= 0.0:
        return
    omega = ang / inertia
    for i in range(x.shape[0]):
        v[i, 0] += omega * (x[i, 1] - x[pin, 1])
        v[i, 1] -= omega * (x[i, 0] - x[pin, 0])


@njit(cache=True)
def _project_distance(x, w, pairs, rest, alpha_tilde):
    for c in range(pairs.shape[0]):
        a = pairs[c, 0]
        b = pairs[c, 1]
        wsum = w[a] + w[b]
        if wsum == 0.0:
            continue
        dx = x[a, 0] - x[b, 0]
        dy = x[a, 1] - x[b, 1]
        dz = x[a, 2] - x[b, 2]
        length = np.sqrt(dx * dx + dy * dy + dz * dz)
        if length < 1e-12:
            continue
        s = -(length - rest[c]) / ((wsum + alpha_tilde[c]) * length)
        x[a, 0] += w[a] * s * dx
        x[a, 1] += w[a] * s * dy
        x[a, 2] += w[a] * s * dz
        x[b, 0] -= w[b] * s * dx
        x[b, 1] -= w[b] * s * dy
        x[b, 2] -= w[b] * s * dz


@njit(cache=True)
def _project_contacts(x, xp, w, pairs, n_pairs, coll_d, friction):
    for c in range(n_pairs):
        a = pairs[c, 0]
        b = pairs[c, 1]
        wsum = w[a] + w[b]
        if wsum == 0.0:
            continue
        n = np.empty(3)
        d2 = 0.0
        for k in range(3):
            n[k] = x[a, k] - x[b, k]
            d2 += n[k] * n[k]
        if d2 >= coll_d * coll_d or d2 < 1e-18:
            continue
        dist = np.sqrt(d2)
        n /= dist
        pen = coll_d - dist
        rel = np.empty(3)
        for k in range(3):
            x[a, k] += w[a] / wsum * pen * n[k]
            x[b, k] -= w[b] / wsum * pen * n[k]
            rel[k] = (x[a, k] - xp[a, k]) - (x[b, k] - xp[b, k])
        rn = rel[0] * n[0] + rel[1] * n[1] + rel[2] * n[2]
        tl2 = 0.0
        for k in range(3):
            rel[k] -= rn * n[k]
            tl2 += rel[k] * rel[k]
        tl = np.sqrt(tl2)
        if tl < 1e-15:
            continue
        # Coulomb in position form: stick below mu * penetration, slide otherwise.
        f = 1.0 if tl < friction * pen else friction * pen / tl
        for k in range(3):
            x[a, k] -= w[a] / wsum * f * rel[k]
            x[b, k] += w[b] / wsum * f * rel[k]


@njit(cache=True)
def _project_tether(x, w, pin, tether):
    for i in range(x.shape[0]):
        if w[i] == 0.0:
            continue
        d2 = 0.0
        for k in range(3):
            d2 += (x[i, k] - x[pin, k]) ** 2
        limit = tether[i]
        if d2 > limit * limit:
            s = limit / np.sqrt(d2)
            for k in range(3):
                x[i, k] = x[pin, k] + s * (x[i, k] - x[pin, k])


@njit(cache=True)
def run_frames(
    x, v, mass, w, pin, edges, edge_rest, bend, bend_rest, bend_compliance, tether, uv, panel,
    friction, dt, substeps, max_frames, min_frames, settle_speed, settle_frames, damping,
    coll_d, rebuild_every, stretch_passes, gravity,
):  # fmt: skip
    """Step ``x``, ``v`` in place until still; return (frames simulated, settled)."""
    n = x.shape[0]
    xp = np.empty_like(x)
    pairs = np.empty((64 * n, 2), np.int64)
    n_pairs = 0
    zero_alpha = np.zeros(edges.shape[0])
    bend_alpha = bend_compliance / (dt * dt)
    keep = np.exp(-damping * dt)
    pin_pos = x[pin].copy()
    calm = 0
    step = 0
    for frame in range(max_frames):
        max_v2 = 0.0
        for _ in range(substeps):
            if step % rebuild_every == 0:
                n_pairs = _build_pairs(x, uv, panel, coll_d, 2.0 * coll_d, pairs)
            step += 1
            for i in range(n):
                if w[i] > 0.0:
                    v[i, 2] -= gravity * dt
                    for k in range(3):
                        v[i, k] *= keep
                else:
                    v[i, :] = 0.0
            _remove_spin(x, v, mass, pin)
            xp[:] = x
            for i in range(n):
                if w[i] > 0.0:
                    for k in range(3):
                        x[i, k] += v[i, k] * dt
            x[pin] = pin_pos
            _project_distance(x, w, bend, bend_rest, bend_alpha)
            _project_contacts(x, xp, w, pairs, n_pairs, coll_d, friction)
            for _ in range(stretch_passes):
                _project_distance(x, w, edges, edge_rest, zero_alpha)
            _project_tether(x, w, pin, tether)
            inv_dt = 1.0 / dt
            for i in range(n):
                for k in range(3):
                    v[i, k] = (x[i, k] - xp[i, k]) * inv_dt
        for i in range(n):
            s = v[i, 0] ** 2 + v[i, 1] ** 2 + v[i, 2] ** 2
            if s > max_v2:
                max_v2 = s
        calm = calm + 1 if max_v2 < settle_speed * settle_speed else 0
        if frame + 1 >= min_frames and calm >= settle_frames:
            return frame + 1, True
    return max_frames, False
