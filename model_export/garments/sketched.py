"""A third garment family: silhouettes sketched in front view and inflated into 3-D.

Sketch-based garment tools (Turquin et al., "A sketch-based interface for clothing virtual
characters", 2007, and the Teddy-style inflation it builds on) make a garment from the outline an
artist draws in front view: the front and back surfaces are offset from the outline's plane by a
function of the distance to its seams, so the cloth comes out rounded where the outline is wide
and meets itself at the side seams. Nothing in it is measured from a body (the rest shapes) or
cut as a pattern to be sewn (the flat patterns): its proportions are the sketch's, and so are its
styles.

How an item is made (ranges stated once, here):

- the outline, drawn per class with styles of its own:
  - tops: a sleeve cut *set in* (shoulder point), *raglan* (straight from neck to cuff) or
    *batwing* (armpit at 0.3-0.6 of the body's height, the underside curving out and up to
    where a set-in sleeve's cuff would be); sleeves 0-60 degrees
    below the horizontal (arms-down sketches); body half-width 0.17-0.38 m, hem x0.85-1.2 of it;
    T-shirt sleeves 0.03-0.3 m along the underside, cuffs 0.09-0.2 m; shirt sleeves 0.35-0.7 m,
    cuffs 0.06-0.14 m; shirts' hems curved (shirt tails, the sides 0-8 cm higher); necks round
    or V, 5-12 cm half-width, 2-18 cm deep (shirts 2-6 cm);
  - pants and shorts: waist half-width 0.13-0.28 m, hips x1.0-1.2; rise 0.12-0.35 m, inseam
    0.4-0.85 m (shorts 0.03-0.3 m: hot pants to the knee); each leg leaning out
    by 0-12 degrees, its hem half-width 0.07-0.2 m (shorts 0.1-0.22 m), with a knee point that
    tapers or flares it (x0.8-1.25) where the leg is longer than 20 cm; a rounded crotch;
  - towels: a rectangle, long side 0.3-1.5 m, aspect 1-3, corners rounded by 0-8 cm;
- the mesh: `sewing.sew_panels` at an edge length of 1.5-3.5 cm (a sketching tool's
  resolution, not ours);
- the inflation: front and back move apart by k * sqrt(d (2 r - d)), d the distance to the
  nearest seam and r its local maximum (a circular section where k = 1), k 0.3-0.8 (flat to
  round); towels stay flat sheets;
- hanging: a fabric of the class (`patterns.sample_fabric`, as the rest shapes), a grasp at a
  point drawn by area or the regrasp at the lowest point, the product's XPBD solver
  (`rest_shapes.hang_rest_mesh`).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from model_export.garments.patterns import SEAM, Pattern
from model_export.garments.sewing import BACK, FRONT, _distance_to_edges, _segments, sew_panels

SKETCH_CLASSES = ("pants", "shorts", "shirt", "tshirt", "towel")
SLEEVE_STYLES = ("set_in", "raglan", "batwing")
EDGE_RANGE_M = (0.015, 0.035)
INFLATION_RANGE = (0.3, 0.8)
MAX_TRIES = 20


def _bezier(p0: np.ndarray, c: np.ndarray, p1: np.ndarray, n: int) -> list[np.ndarray]:
    """n interior points of the quadratic Bezier p0 -> p1 with control c (ends excluded)."""
    t = np.linspace(0.0, 1.0, n + 2)[1:-1, None]
    return list((1 - t) ** 2 * p0 + 2 * (1 - t) * t * c + t**2 * p1)


def _mirror(p: np.ndarray) -> np.ndarray:
    return np.array([-p[0], p[1]])


def _outline(class_name: str, named: list[tuple[str, np.ndarray, str]], two: bool) -> Pattern:
    outline = np.array([p for _, p, _ in named], dtype=np.float64)
    outline = outline - [0.0, outline[:, 1].min()]
    kinds = tuple(k for _, _, k in named)
    corners = {n: i for i, (n, _, _) in enumerate(named) if n}
    return Pattern(class_name, outline, kinds, corners, two_panels=two)


def _top(rng: np.random.Generator, shirt: bool) -> Pattern:
    hw = rng.uniform(0.17, 0.38)
    body_len = rng.uniform(0.55, 1.0) if shirt else rng.uniform(0.45, 0.95)
    hem_hw = hw * rng.uniform(0.85, 1.2)
    style = SLEEVE_STYLES[int(rng.integers(len(SLEEVE_STYLES)))]
    angle = np.radians(rng.uniform(0.0, 60.0))
    sleeve = rng.uniform(0.35, 0.7) if shirt else rng.uniform(0.03, 0.3)
    cuff = rng.uniform(0.06, 0.14) if shirt else rng.uniform(0.09, 0.2)
    neck_hw = min(rng.uniform(0.05, 0.12), 0.6 * hw)
    neck_depth = rng.uniform(0.02, 0.06) if shirt else rng.uniform(0.02, 0.18)
    v_neck = not shirt and rng.random() < 0.4
    drop = rng.uniform(0.02, 0.08)
    tails = rng.uniform(0.0, 0.08) if shirt else 0.0
    if style == "batwing":
        armpit_v = body_len * rng.uniform(0.3, 0.6)
    else:
        armpit_v = body_len - min(rng.uniform(0.15, 0.3), 0.45 * body_len)
    armpit = np.array([hw, armpit_v])
    direction = np.array([np.cos(angle), -np.sin(angle)])
    inward = np.array([-np.sin(angle), -np.cos(angle)])  # from the underside towards the top
    cuff_bottom = armpit + sleeve * direction
    if style == "batwing":  # the cuff where a set-in sleeve's would be; the underside runs low
        cuff_bottom = np.array([hw, body_len - min(0.22, 0.45 * body_len)]) + sleeve * direction
    cuff_top = cuff_bottom - cuff * inward
    shoulder = np.array([max(hw * rng.uniform(0.85, 1.0), neck_hw + 0.04), body_len - drop])
    neck_r = np.array([neck_hw, body_len])

    under = [("armpit_right", armpit, SEAM)]
    if style == "batwing":
        bend = np.array([cuff_bottom[0], armpit[1]])  # out from the body, then up to the cuff
        under += [("", p, SEAM) for p in _bezier(armpit, bend, cuff_bottom, 4)]
    top_side = [("sleeve_right_top", cuff_top, SEAM)]
    if style == "set_in":
        top_side.append(("shoulder_right", shoulder, SEAM))
    neck_t = np.linspace(0.0, np.pi, 9)[1:-1]
    if v_neck:
        neck = [np.array([neck_hw * np.cos(t), body_len - neck_depth * (1 - abs(np.cos(t)))])
                for t in neck_t]  # fmt: skip
    else:
        neck = [np.array([neck_hw * np.cos(t), body_len - neck_depth * np.sin(t)]) for t in neck_t]
    hem = [np.array([u, tails * (abs(u) / hem_hw) ** 2]) for u in np.linspace(-hem_hw, hem_hw, 9)]
    right = [("hem_right", hem[-1], SEAM), *under,
             ("sleeve_right_bottom", cuff_bottom, "sleeve_right"), *top_side,
             ("neck_right", neck_r, "neck"), *[("", p, "neck") for p in neck]]  # fmt: skip
    left = [("neck_left", _mirror(neck_r), SEAM)]
    for name, p, _ in reversed(top_side):
        left.append((name.replace("right", "left"), _mirror(p), SEAM))
    left[-1] = (left[-1][0], left[-1][1], "sleeve_left")
    left.append(("sleeve_left_bottom", _mirror(cuff_bottom), SEAM))
    left += [("", _mirror(p), SEAM) for _, p, _ in reversed(under[1:])]
    left.append(("armpit_left", _mirror(armpit), SEAM))
    named = [("hem_left", hem[0], "hem"), *[("", p, "hem") for p in hem[1:-1]], *right, *left]
    return _outline("shirt" if shirt else "tshirt", named, True)


def _bottom(rng: np.random.Generator, shorts: bool) -> Pattern:
    wh = rng.uniform(0.13, 0.28)
    rise = rng.uniform(0.12, 0.35)
    length = rise + (rng.uniform(0.03, 0.3) if shorts else rng.uniform(0.4, 0.85))
    hip = wh * rng.uniform(1.0, 1.2)
    hip_v = length - rise * rng.uniform(0.5, 0.8)
    crotch_v = length - rise
    crotch_hw = min(rng.uniform(0.01, 0.04), 0.5 * crotch_v)
    lean = np.radians(rng.uniform(0.0, 12.0))
    hem_hw = rng.uniform(0.1, 0.22) if shorts else rng.uniform(0.07, 0.2)
    knee = rng.uniform(0.8, 1.25)
    top_centre = 0.5 * (hip + crotch_hw)
    centre = top_centre + np.tan(lean) * crotch_v
    hem_out = centre + hem_hw
    hem_in = max(centre - hem_hw, crotch_hw + 0.02)
    knee_v = 0.5 * crotch_v
    knee_c = 0.5 * (top_centre + centre)
    knee_hw = max(knee * 0.5 * (hem_out - hem_in), 0.03)
    knee_out = knee_c + knee_hw
    knee_in = max(knee_c - knee_hw, crotch_hw + 0.02)
    crotch = [np.array([crotch_hw * np.cos(t), crotch_v - crotch_hw * (1 - np.sin(t))])
              for t in np.linspace(np.pi, 0.0, 5)]  # fmt: skip
    right_leg = [("leg_right_inner", np.array([hem_in, 0.0]), "leg_right"),
                 ("leg_right_outer", np.array([hem_out, 0.0]), SEAM)]  # fmt: skip
    if crotch_v > 0.2:
        right_leg.insert(0, ("", np.array([knee_in, knee_v]), SEAM))
        right_leg.append(("", np.array([knee_out, knee_v]), SEAM))
    named = [
        ("waist_left", np.array([-wh, length]), SEAM),
        ("hip_left", np.array([-hip, hip_v]), SEAM),
        *[
            (n.replace("right", "left"), _mirror(p), k.replace("right", "left"))
            for n, p, k in _left_of(right_leg)
        ],
        ("crotch_left", crotch[0], SEAM),
        *[("", p, SEAM) for p in crotch[1:-1]],
        ("crotch_right", crotch[-1], SEAM),
        *right_leg,
        ("hip_right", np.array([hip, hip_v]), SEAM),
        ("waist_right", np.array([wh, length]), "waist"),
    ]
    return _outline("shorts" if shorts else "pants", named, True)


def _left_of(right_leg: list[tuple[str, np.ndarray, str]]) -> list[tuple[str, np.ndarray, str]]:
    """The left leg's corners in counter-clockwise order (outer side down, hem, inner side up),
    from the right leg's: mirrored in `_bottom`; the hem edge leaves the outer hem corner."""
    out = list(reversed(right_leg))
    kinds = [SEAM] * len(out)
    hem_at = next(i for i, (n, _, _) in enumerate(out) if n == "leg_right_outer")
    kinds[hem_at] = "leg_right"
    return [(n, p, k) for (n, p, _), k in zip(out, kinds, strict=True)]


def _towel(rng: np.random.Generator) -> Pattern:
    long_side = rng.uniform(0.3, 1.5)
    w = long_side / rng.uniform(1.0, 3.0)
    r = min(rng.uniform(0.0, 0.08), 0.3 * w)
    r = r if r > 0.01 else 0.0
    named: list[tuple[str, np.ndarray, str]] = []
    for k, (cx, cy) in enumerate([(w / 2, 0.0), (w / 2, long_side), (-w / 2, long_side),
                                  (-w / 2, 0.0)]):  # fmt: skip
        sx, sy = np.sign(cx), 1.0 if cy > 0 else -1.0
        centre = np.array([cx - sx * r, cy - sy * r])
        start = np.arctan2(sy, sx) - np.pi / 4
        n = 4 if r > 0.0 else 1
        for j, t in enumerate(np.linspace(start, start + np.pi / 2, n)):
            point = centre + r * np.array([np.cos(t), np.sin(t)])
            named.append((f"corner_{k}" if j == 0 else "", point, "hem"))
    return _outline("towel", named, False)


def _simple(outline: np.ndarray) -> bool:
    """Whether the closed polygon is simple (no two non-adjacent edges cross) and runs
    counter-clockwise (positive area), as `sewing.sew_panels` needs its outline."""
    a, b = _segments(outline)
    n = len(a)

    def orient(p, q, r):
        return np.sign((q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1])
                       - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0]))  # fmt: skip

    i, j = np.triu_indices(n, 2)
    keep = ~((i == 0) & (j == n - 1))
    i, j = i[keep], j[keep]
    crossing = (orient(a[i], b[i], a[j]) * orient(a[i], b[i], b[j]) < 0) & (
        orient(a[j], b[j], a[i]) * orient(a[j], b[j], b[i]) < 0
    )
    area = 0.5 * np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1])
    return not crossing.any() and area > 0


def sketch_outline(class_name: str, rng: np.random.Generator) -> Pattern:
    """One drawn outline of the class (redrawn until it is a simple counter-clockwise polygon)."""
    for _ in range(MAX_TRIES):
        if class_name in ("shirt", "tshirt"):
            p = _top(rng, class_name == "shirt")
        elif class_name in ("pants", "shorts"):
            p = _bottom(rng, class_name == "shorts")
        elif class_name == "towel":
            p = _towel(rng)
        else:
            raise ValueError(f"unknown garment class {class_name!r}")
        if _simple(p.outline_m):
            return p
    raise RuntimeError(f"no simple {class_name} outline in {MAX_TRIES} draws")


def inflate(uv: np.ndarray, panel: np.ndarray, pattern: Pattern, k: float) -> np.ndarray:
    """(V,) signed offset of every vertex from the outline's plane: +-k sqrt(d (2r - d)) for the
    front and back, d the distance to the nearest seam, r the largest d near it."""
    a, b = _segments(pattern.outline_m)
    seam = np.array([kind == SEAM for kind in pattern.edge_kinds])
    d = _distance_to_edges(uv, a[seam], b[seam]).min(axis=1)
    tree = cKDTree(uv)
    r = np.array([d[idx].max() for idx in tree.query_ball_point(uv, 2.0 * d + 0.02)])
    depth = k * np.sqrt(np.maximum(d * (2.0 * r - d), 0.0))
    return np.select([panel == FRONT, panel == BACK], [depth, -depth], 0.0)


def sketched_garment(class_name: str, item_seed: int) -> tuple[np.ndarray, np.ndarray]:
    """One garment of this family at rest: (V, 3) float64 metres (z up, lowest point at 0,
    centred in x and y), (F, 3) int32, an open surface with its openings. An outline whose
    mesh leaves an opening closed (an opening shorter than an edge) is drawn again, from the
    same stream: the items that mesh at the first draw are what they always were."""
    klass = SKETCH_CLASSES.index(class_name)
    rng = np.random.default_rng([item_seed, klass, 0x5C])
    for _ in range(MAX_TRIES):
        pattern = sketch_outline(class_name, rng)
        edge = rng.uniform(*EDGE_RANGE_M)
        k = rng.uniform(*INFLATION_RANGE)
        try:
            mesh = sew_panels(pattern, edge, rng, gap_m=0.0)
            break
        except RuntimeError:
            continue
    else:
        raise RuntimeError(f"no {class_name} outline of item {item_seed} meshed in {MAX_TRIES}")
    v = np.column_stack([mesh.uv_m[:, 0], np.zeros(len(mesh.uv_m)), mesh.uv_m[:, 1]])
    if pattern.two_panels:
        v[:, 1] = inflate(mesh.uv_m, mesh.panel, pattern, k)
    v = v - [v[:, 0].mean(), v[:, 1].mean(), v[:, 2].min()]
    return v, mesh.faces.astype(np.int32)
