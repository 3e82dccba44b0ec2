"""Claims about the pretraining shape corpus."""

from __future__ import annotations

import numpy as np
import pytest

from model_export.corpus.base_meshes import (
    BASE_MESH_GROUPS,
    dropped_names,
    group_of,
    load_base_meshes,
)
from model_export.corpus.build import (
    CLASS_NAMES,
    N_POINTS,
    WIDENED_CLASS_NAMES,
    ShapeCorpus,
    build_corpus,
    load_corpus,
    locate_base_meshes,
    save_corpus,
    stratified_split,
)
from model_export.corpus.families import CLOTH_LIKE_FAMILIES, PROCEDURAL_FAMILIES
from model_export.corpus.meshes import Mesh, triangulate_polygon
from model_export.corpus.sampling import sample_surface, triangle_areas

PER_FAMILY = 4


@pytest.fixture(scope="module")
def corpus() -> ShapeCorpus:
    return build_corpus(seed=0, shapes_per_family=PER_FAMILY)


def test_there_are_at_least_45_procedural_families():
    assert len(PROCEDURAL_FAMILIES) >= 45


def test_families_and_base_mesh_groups_make_55_distinct_classes_like_shapenet():
    assert len(CLASS_NAMES) == 55
    assert len(set(CLASS_NAMES)) == 55


@pytest.mark.parametrize("family", [*PROCEDURAL_FAMILIES, *CLOTH_LIKE_FAMILIES])
def test_every_family_draws_valid_meshes_with_varying_proportions(family):
    draw = {**PROCEDURAL_FAMILIES, **CLOTH_LIKE_FAMILIES}[family]
    extents = []
    for index in range(10):
        mesh = draw(np.random.default_rng([7, index]))
        assert mesh.vertices.shape[1] == 3 and mesh.faces.shape[1] == 3
        assert np.isfinite(mesh.vertices).all()
        assert mesh.faces.min() >= 0 and mesh.faces.max() < len(mesh.vertices)
        assert triangle_areas(mesh).sum() > 0
        extent = np.ptp(mesh.vertices, axis=0)
        extents.append(extent / extent.max())
    aspect_spread = np.std(np.log(np.maximum(np.array(extents), 1e-3)), axis=0).max()
    assert aspect_spread > 0.05, f"{family} barely varies: {aspect_spread:.3f}"


def test_corpus_holds_2048_point_float32_clouds_with_labels(corpus):
    n_base = len(load_base_meshes(locate_base_meshes()).points)
    assert corpus.points.shape == (len(PROCEDURAL_FAMILIES) * PER_FAMILY + n_base, N_POINTS, 3)
    assert corpus.points.dtype == np.float32 and corpus.labels.dtype == np.int64
    assert set(np.unique(corpus.labels)) == set(range(55))
    assert corpus.counts()["torus_knot"] == PER_FAMILY


def test_every_cloud_is_zero_mean_and_touches_the_unit_sphere_from_inside(corpus):
    means = corpus.points.mean(axis=1, dtype=np.float64)
    radii = np.linalg.norm(corpus.points, axis=2).max(axis=1)
    assert np.abs(means).max() < 1e-5
    assert radii.max() <= 1.0 + 1e-5
    assert radii.min() >= 1.0 - 1e-5


def test_sampling_splits_points_between_triangles_by_area():
    # two triangles of area 0.5 and 1.5: three quarters of the points must land on the larger one
    mesh = Mesh(
        np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-3, 0, 0], [0, -1, 0.0]]),
        np.array([[0, 1, 2], [0, 3, 4]]),
    )
    points = sample_surface(mesh, 40_000, np.random.default_rng(0))
    on_large = np.mean(points[:, 0] + points[:, 1] < -1e-9)
    assert on_large == pytest.approx(0.75, abs=0.01)


def test_sampling_is_uniform_inside_a_triangle():
    mesh = Mesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]), np.array([[0, 1, 2]]))
    points = sample_surface(mesh, 40_000, np.random.default_rng(1))
    assert (points[:, :2] >= 0).all() and (points.sum(axis=1) <= 1 + 1e-12).all()
    # the sub-triangle x + y < 0.5 holds a quarter of the area
    assert np.mean(points[:, 0] + points[:, 1] < 0.5) == pytest.approx(0.25, abs=0.01)


def test_ear_clipping_covers_a_non_convex_polygon_exactly():
    l_shape = np.array([[0, 0], [3, 0], [3, 1], [1, 1], [1, 2], [0, 2.0]])  # area 4
    triangles = triangulate_polygon(l_shape)
    a, b, c = (l_shape[triangles[:, k]] for k in range(3))
    u, v = b - a, c - a
    areas = 0.5 * np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])
    assert len(triangles) == 4 and areas.sum() == pytest.approx(4.0)


def test_the_same_seed_gives_an_identical_corpus_and_another_seed_a_different_one(corpus):
    again = build_corpus(seed=0, shapes_per_family=PER_FAMILY)
    other = build_corpus(seed=1, shapes_per_family=PER_FAMILY)
    assert np.array_equal(again.points, corpus.points)
    assert np.array_equal(again.is_val, corpus.is_val)
    procedural = corpus.labels < len(PROCEDURAL_FAMILIES)
    assert not np.allclose(other.points[procedural], corpus.points[procedural])


def test_a_smaller_corpus_shares_the_first_shapes_of_a_larger_one(corpus):
    small = build_corpus(seed=0, shapes_per_family=2)
    for family in ("vase", "airplane", "gear"):
        first_big = corpus.points[corpus.labels == CLASS_NAMES.index(family)][:2]
        first_small = small.points[small.labels == CLASS_NAMES.index(family)]
        assert np.array_equal(first_big, first_small)


def test_split_holds_ten_percent_of_every_class():
    labels = np.repeat(np.arange(5), [200, 214, 41, 57, 10])
    is_val = stratified_split(labels, np.random.default_rng(0))
    per_class = np.bincount(labels[is_val], minlength=5)
    assert per_class.tolist() == [20, 21, 4, 6, 1]


def test_corpus_split_is_stratified_with_a_validation_shape_in_every_class(corpus):
    for c in range(55):
        members = corpus.labels == c
        assert 1 <= corpus.is_val[members].sum() <= max(1, round(0.1 * members.sum()))


def test_cache_round_trip_keeps_labels_split_and_points_to_float16_precision(corpus, tmp_path):
    path = tmp_path / "corpus.npz"
    save_corpus(corpus, path)
    loaded = load_corpus(path)
    assert loaded.class_names == corpus.class_names
    assert np.array_equal(loaded.labels, corpus.labels)
    assert np.array_equal(loaded.is_val, corpus.is_val)
    assert loaded.points.dtype == np.float32
    assert np.abs(loaded.points - corpus.points).max() < 1e-3


@pytest.mark.parametrize(
    ("name", "group"),
    [
        ("dining_chair_01", "real_furniture"),
        ("medieval_bookcase", "real_furniture"),
        ("wine_glass", "real_kitchenware"),
        ("butter_knife", "real_kitchenware"),
        ("wine_bottle", "real_containers"),
        ("roman_pottery_07", "real_containers"),
        ("hammer", "real_tools_weapons"),
        ("halberd", "real_tools_weapons"),
        ("throwing_knife", "real_tools_weapons"),
        ("cornice_05", "real_architecture"),
        ("kerb_hgv", "real_architecture"),
        ("painting_frame_11", "real_flat_panels"),
        ("loading_icon_04", "real_symbols"),
        ("question_mark", "real_symbols"),
        ("avocado_sliced", "real_food_nature"),
        ("rock_03", "real_food_nature"),
        ("acoustic_guitar", "real_electronics_instruments"),
        ("crt_monitor", "real_electronics_instruments"),
        ("padlock", "real_hardware"),
        ("d20_dice", "real_hardware"),
        ("skateboard_deck", None),
        ("wellington_boot", None),
    ],
)
def test_base_mesh_names_fall_into_their_intended_group(name, group):
    assert group_of(name) == group


def test_base_mesh_grouping_keeps_823_meshes_in_ten_groups_of_at_least_40():
    path = locate_base_meshes()
    base = load_base_meshes(path)
    assert len(BASE_MESH_GROUPS) == 10
    assert len(base.points) == 823 and len(dropped_names(path)) == 77
    counts = {g: int((base.groups == g).sum()) for g in BASE_MESH_GROUPS}
    assert min(counts.values()) >= 40, counts


def test_the_widened_corpus_keeps_every_shape_and_split_and_adds_the_cloth_like_classes_last(
    corpus,
):
    widened = build_corpus(seed=0, shapes_per_family=PER_FAMILY, cloth_like=True)
    n = len(corpus.labels)
    assert widened.class_names == WIDENED_CLASS_NAMES
    assert widened.class_names[: len(CLASS_NAMES)] == CLASS_NAMES
    np.testing.assert_array_equal(widened.points[:n], corpus.points)
    np.testing.assert_array_equal(widened.labels[:n], corpus.labels)
    np.testing.assert_array_equal(widened.is_val[:n], corpus.is_val)
    added = widened.labels[n:]
    assert sorted(set(added.tolist())) == list(range(len(CLASS_NAMES), len(WIDENED_CLASS_NAMES)))
    assert widened.counts()["draped_sheet"] == PER_FAMILY
    assert widened.is_val[n:].any() and not widened.is_val[n:].all()
