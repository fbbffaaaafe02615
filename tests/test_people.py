"""thermalsynth_torch.people: body frame, poses, parts, phenotypes, LODs, errors.

One BodyModel for the module (anny loads in ~1-3 s from its cache; the first
build on a fresh machine takes ~1 min per topology).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from thermalsynth_torch import people
from thermalsynth_torch.people import PARTS, BodyModel, Phenotype

HEAD, TORSO, UPPER_ARM, LOWER_ARM, HAND, UPPER_LEG, LOWER_LEG, FOOT = range(len(PARTS))


@pytest.fixture(scope="module")
def body() -> BodyModel:
    return BodyModel()


@pytest.fixture(scope="module")
def rest(body) -> people.BodyMesh:
    return body.rest_mesh(Phenotype())


def side_mask(mesh: people.BodyMesh, part: int, side: str) -> np.ndarray:
    """Vertices of ``part`` on the person's left (x < 0) or right (x > 0) in the REST pose."""
    x = mesh.vertices[:, 0]
    return (mesh.vertex_part == part) & ((x < 0) if side == "l" else (x > 0))


def centroid(mesh: people.BodyMesh, mask: np.ndarray) -> np.ndarray:
    return mesh.vertices[mask].mean(0)


# ---------------------------------------------------------------- body frame


def test_rest_pose_stands_on_the_floor_at_the_origin(rest):
    v = rest.vertices
    assert abs(v[:, 2].min()) < 1e-5
    assert v[:, 2].max() == pytest.approx(rest.height_m, abs=1e-5)
    assert 1.4 < rest.height_m < 1.9
    feet = v[rest.vertex_part == FOOT]
    assert feet[:, 2].max() < 0.15  # the feet are at the bottom
    # Origin midway between the feet: one foot each side, symmetric about X = 0,
    # and the origin lies within the feet's front-to-back extent.
    left, right = feet[feet[:, 0] < 0], feet[feet[:, 0] > 0]
    assert len(left) == len(right) > 0
    assert left[:, 0].mean() == pytest.approx(-right[:, 0].mean(), abs=1e-3)
    assert feet[:, 1].min() < 0 < feet[:, 1].max()


def test_person_faces_plus_y(rest):
    feet = rest.vertices[rest.vertex_part == FOOT]
    # Toes reach much further in front of the ankles than the heels behind them.
    assert feet[:, 1].max() > 0.12
    assert feet[:, 1].max() > 2 * -feet[:, 1].min()
    # The nose is the front-most point of the head.
    head = rest.vertices[rest.vertex_part == HEAD]
    nose = head[np.argmax(head[:, 1])]
    assert abs(nose[0]) < 0.01 and nose[2] > rest.height_m - 0.25


def test_left_bones_are_on_the_persons_left(body, rest):
    """anny's ".L" bones skin the person's left side, which is -X here."""
    model = body.anny_model()
    dominant = model.vertex_bone_indices.gather(
        1, model.vertex_bone_weights.argmax(1, keepdim=True)
    )[:, 0].numpy()
    labels = np.array(body.bone_labels())
    x = rest.vertices[:, 0]
    on_left = np.char.endswith(labels[dominant], ".L")
    on_right = np.char.endswith(labels[dominant], ".R")
    assert on_left.sum() > 1000 and on_right.sum() > 1000
    assert (x[on_left] < 0).all() and (x[on_right] > 0).all()
    wrist_l = labels.tolist().index("wrist.L")
    assert x[dominant == wrist_l].mean() < -0.1


def test_rest_pose_has_the_arms_down(rest):
    h = rest.height_m
    for side in ("l", "r"):
        hand = centroid(rest, side_mask(rest, HAND, side))
        assert hand[2] < 0.55 * h  # at thigh level (anny's A-pose has them at ~0.6 h)
        assert 0.1 < abs(hand[0]) < 0.35
        upper = centroid(rest, side_mask(rest, UPPER_ARM, side))
        lower = centroid(rest, side_mask(rest, LOWER_ARM, side))
        assert upper[2] > lower[2] > hand[2]


# ---------------------------------------------------------------- poses


def test_knee_bend_moves_the_left_foot_back_and_up(body, rest):
    bent = body.posed_meshes(Phenotype(), [{"l_knee": people.knee_bend(math.pi / 2)}])[0]
    left, right = side_mask(rest, FOOT, "l"), side_mask(rest, FOOT, "r")
    move = centroid(bent, left) - centroid(rest, left)
    assert move[1] < -0.2 and move[2] > 0.2
    np.testing.assert_allclose(bent.vertices[right], rest.vertices[right], atol=1e-6)
    # A rotation about the body's X axis moves no vertex along X.
    np.testing.assert_allclose(bent.vertices[:, 0], rest.vertices[:, 0], atol=1e-5)


def test_hip_flex_swings_the_thigh_forward(body, rest):
    flexed = body.posed_meshes(Phenotype(), [{"r_hip": people.hip_flex(math.pi / 2)}])[0]
    knee = side_mask(rest, LOWER_LEG, "r")
    assert (centroid(flexed, knee) - centroid(rest, knee))[1] > 0.25


def test_shoulder_flex_raises_the_hand_forward(body, rest):
    raised = body.posed_meshes(Phenotype(), [{"l_shoulder": people.shoulder_flex(math.pi / 2)}])[0]
    hand = side_mask(rest, HAND, "l")
    move = centroid(raised, hand) - centroid(rest, hand)
    assert move[1] > 0.4 and move[2] > 0.4
    right = side_mask(rest, HAND, "r")
    np.testing.assert_allclose(raised.vertices[right], rest.vertices[right], atol=1e-6)
    np.testing.assert_allclose(raised.vertices[:, 0], rest.vertices[:, 0], atol=1e-5)


def test_shoulder_abduct_moves_each_arm_outwards(body, rest):
    a = math.pi / 2
    out = body.posed_meshes(
        Phenotype(), [{"l_shoulder": people.shoulder_abduct(a, "l"), "r_shoulder": people.shoulder_abduct(a, "r")}]
    )[0]
    for side, sign in (("l", -1.0), ("r", 1.0)):
        hand = side_mask(rest, HAND, side)
        assert sign * (centroid(out, hand) - centroid(rest, hand))[0] > 0.4
        assert centroid(out, hand)[2] > 0.75 * rest.height_m
    # In this T-pose the hands are at the ends of the arms.
    for side in ("l", "r"):
        reach = [abs(centroid(out, side_mask(rest, p, side))[0]) for p in (UPPER_ARM, LOWER_ARM, HAND)]
        assert reach[0] < reach[1] < reach[2]
        assert reach[2] > np.abs(out.vertices[out.vertex_part != HAND][:, 0]).max() - 0.05


def test_elbow_bend_brings_the_forearm_forward(body, rest):
    bent = body.posed_meshes(Phenotype(), [{"r_elbow": people.elbow_bend(math.radians(80))}])[0]
    hand = side_mask(rest, HAND, "r")
    move = centroid(bent, hand) - centroid(rest, hand)
    assert move[1] > 0.15 and abs(move[0]) < 0.08


def test_elbow_axis_follows_the_abducted_upper_arm(body, rest):
    """The chain composes: after a 90 deg abduction the elbow bends forward, not up."""
    pose = {"l_shoulder": people.shoulder_abduct(math.pi / 2, "l"), "l_elbow": people.elbow_bend(math.pi / 2)}
    straight, bent = body.posed_meshes(Phenotype(), [{"l_shoulder": pose["l_shoulder"]}, pose])
    hand = side_mask(rest, HAND, "l")
    move = centroid(bent, hand) - centroid(straight, hand)
    assert move[1] > 0.15 and abs(move[2]) < 0.12


def test_spine_bend_leans_the_trunk_forward(body, rest):
    bent = body.posed_meshes(Phenotype(), [{"spine": people.spine_bend(math.radians(45))}])[0]
    head = rest.vertex_part == HEAD
    move = centroid(bent, head) - centroid(rest, head)
    assert move[1] > 0.2 and move[2] < -0.05
    feet = rest.vertex_part == FOOT
    np.testing.assert_allclose(bent.vertices[feet], rest.vertices[feet], atol=1e-6)


def test_batched_poses_equal_single_calls(body):
    ph = Phenotype(gender=0.2, age=0.8, weight=0.7)
    poses = [
        {},
        {"l_knee": people.knee_bend(1.0), "spine": people.spine_bend(0.3)},
        {"r_shoulder": (0.3, -0.8, 0.2), "neck": (0.1, 0.0, 0.4), "l_ankle": (-0.4, 0.1, 0.0)},
    ]
    batch = body.posed_meshes(ph, poses)
    assert len(batch) == 3
    for mesh, pose in zip(batch, poses, strict=True):
        single = body.posed_meshes(ph, [pose])[0]
        np.testing.assert_allclose(mesh.vertices, single.vertices, atol=1e-5)
    assert not np.allclose(batch[0].vertices, batch[1].vertices)


@settings(max_examples=15, deadline=None)
@given(
    joint=st.sampled_from(["l_hip", "l_knee", "l_ankle"]),
    rotvec=st.tuples(*[st.floats(-2.0, 2.0, allow_nan=False)] * 3),
)
def test_left_leg_joints_move_nothing_above_the_hips(body, rest, joint, rotvec):
    posed = body.posed_meshes(Phenotype(), [{joint: rotvec}])[0]
    still = np.isin(rest.vertex_part, [HEAD, UPPER_ARM, LOWER_ARM, HAND]) | side_mask(rest, FOOT, "r")
    np.testing.assert_allclose(posed.vertices[still], rest.vertices[still], atol=1e-5)


# ---------------------------------------------------------------- parts and arrays


def test_mesh_arrays_and_part_labels(rest):
    assert rest.vertices.dtype == np.float32 and rest.vertices.shape[1] == 3
    assert rest.faces.dtype == np.int32 and rest.faces.shape[1] == 3
    assert rest.faces.min() == 0 and rest.faces.max() == len(rest.vertices) - 1
    assert rest.vertex_part.dtype == np.int8 and rest.vertex_part.shape == (len(rest.vertices),)
    assert rest.face_part.dtype == np.int8 and rest.face_part.shape == (len(rest.faces),)
    assert set(np.unique(rest.vertex_part)) == set(range(len(PARTS)))
    assert not rest.vertices.flags.writeable and not rest.faces.flags.writeable
    heights = [rest.vertices[rest.vertex_part == p][:, 2].mean() for p in (HEAD, TORSO, UPPER_LEG, LOWER_LEG, FOOT)]
    assert heights == sorted(heights, reverse=True)
    head = rest.vertices[rest.vertex_part == HEAD]
    assert head[:, 2].min() > rest.vertices[rest.vertex_part != HEAD][:, 2].max() - 0.25
    shin_mean_z = rest.vertices[rest.vertex_part == LOWER_LEG][:, 2].mean()
    assert rest.vertices[rest.vertex_part == FOOT][:, 2].max() < shin_mean_z


def test_face_part_is_the_majority_of_its_vertices(rest):
    vp = rest.vertex_part[rest.faces]
    agree = (vp == rest.face_part[:, None]).sum(1)
    assert (agree >= 1).all()
    assert (agree[(vp[:, 0] == vp[:, 1]) | (vp[:, 1] == vp[:, 2]) | (vp[:, 0] == vp[:, 2])] >= 2).all()


def test_parts_agree_with_annys_uv_segmentation(body, rest):
    from anny.face_segmentation import get_face_segmentation_mask

    model = body.anny_model()
    cases = ((["head"], HEAD, 0.99), (["hand.L", "hand.R"], HAND, 0.98), (["foot.L", "foot.R"], FOOT, 0.98))
    for labels, part, min_agree in cases:
        uv = get_face_segmentation_mask(model, labels).numpy()
        assert uv.sum() > 1000
        assert (rest.face_part[uv] == part).mean() >= min_agree, labels


# ---------------------------------------------------------------- phenotypes


def test_sampled_heights_span_children_to_tall_adults(body):
    rng = np.random.default_rng(123)
    sample = [people.sample_phenotype(rng, body) for _ in range(200)]
    heights = np.array([p.height_m for p in sample])
    assert heights.min() < 1.4 and heights.max() > 1.8
    years = np.array([p.age_years for p in sample])
    assert 0.05 < (years < 15).mean() < 0.22
    assert 0.07 < (years >= 65).mean() < 0.25
    weights = np.array([p.weight for p in sample])
    assert (weights < 0.2).mean() > 0.1 and (weights > 0.8).mean() > 0.1  # slim and heavy
    for p in sample:
        assert all(0.0 <= v <= 1.0 for v in p.values())


def test_sampling_is_deterministic_and_measures_the_height(body):
    a = people.sample_phenotype(np.random.default_rng(11))
    b = people.sample_phenotype(np.random.default_rng(11), measure=False)
    assert a.values() == b.values() and a == b
    assert b.height_m is None
    assert a.height_m == pytest.approx(body.rest_mesh(b).height_m, abs=1e-6)
    assert people.sample_phenotype(np.random.default_rng(12), measure=False).values() != a.values()


def test_age_mapping_follows_annys_calibration():
    assert people.age_to_years(0.77) == pytest.approx(18.0)
    assert people.age_to_years(0.83) == pytest.approx(64.0)
    for years in (3.0, 9.5, 30.0, 80.0):
        assert people.age_to_years(people.years_to_age(years)) == pytest.approx(years)


def test_measure_fills_the_height(body, rest):
    ph = body.measure(Phenotype())
    assert ph.height_m == pytest.approx(rest.height_m)
    assert Phenotype().height_m is None
    tall = body.measure(Phenotype(age=0.7, height=1.0))
    short = body.measure(Phenotype(age=0.7, height=0.0))
    assert tall.height_m > short.height_m + 0.15


# ---------------------------------------------------------------- LODs


def test_lod_meshes_are_smaller_and_the_same_height(body):
    ph = Phenotype(gender=0.8, age=0.75)
    previous = None
    for lod in people.LOD_LEVELS:
        mesh = body.rest_mesh(ph, lod=lod)
        if previous is None:
            full = mesh
        else:
            assert len(mesh.vertices) < len(previous.vertices)
            assert len(mesh.faces) < len(previous.faces)
            assert mesh.height_m == pytest.approx(full.height_m, abs=0.01)
            assert abs(mesh.vertices[:, 2].min()) < 1e-5
        assert set(np.unique(mesh.vertex_part)) == set(range(len(PARTS))), lod
        previous = mesh


def test_choose_lod_goes_coarser_for_smaller_figures():
    assert people.choose_lod(400.0) == "default"
    assert people.choose_lod(30.0) == people.LOD_LEVELS[-1]
    order = [people.LOD_LEVELS.index(people.choose_lod(h)) for h in np.linspace(0.0, 500.0, 201)]
    assert order == sorted(order, reverse=True)
    for bad in (float("nan"), -1.0):
        with pytest.raises(ValueError):
            people.choose_lod(bad)


def test_body_model_builds_lazily(monkeypatch):
    def refuse(*args, **kwargs):
        raise RuntimeError("built")

    monkeypatch.setattr(people, "_MODELS", {})
    monkeypatch.setattr(people, "_LodModel", refuse)
    model = BodyModel("notoes_collapse5pc")  # constructing builds nothing
    with pytest.raises(RuntimeError, match="built"):
        model.rest_mesh(Phenotype())


# ---------------------------------------------------------------- errors


def test_unknown_joint_names_it_and_lists_the_known_ones(body):
    with pytest.raises(ValueError, match="l_kne") as err:
        body.posed_meshes(Phenotype(), [{"l_kne": (0.1, 0.0, 0.0)}])
    assert "l_knee" in str(err.value) and "r_ankle" in str(err.value)


@pytest.mark.parametrize("rotvec", [(0.1, 0.2), (0.1, 0.2, 0.3, 0.4), 0.5, (0.0, float("nan"), 0.0)])
def test_bad_rotation_vectors_are_refused(body, rotvec):
    with pytest.raises(ValueError, match="l_elbow"):
        body.posed_meshes(Phenotype(), [{"l_elbow": rotvec}])


def test_bad_poses_argument(body):
    with pytest.raises(ValueError):
        body.posed_meshes(Phenotype(), [])
    with pytest.raises(ValueError):
        body.posed_meshes(Phenotype(), {"l_knee": (0.1, 0.0, 0.0)})
    with pytest.raises(TypeError):
        body.posed_meshes({"age": 0.5}, [{}])


@pytest.mark.parametrize("field,value", [("age", 1.2), ("weight", -0.1), ("gender", float("nan"))])
def test_phenotype_outside_annys_range(field, value):
    with pytest.raises(ValueError, match=rf"{field}.*\[0, 1\]"):
        Phenotype(**{field: value})


def test_unknown_lod(body):
    with pytest.raises(ValueError, match="notoes_collapse3pc"):
        BodyModel(topology="lowpoly")
    with pytest.raises(ValueError, match="unknown LOD 'x'"):
        body.posed_meshes(Phenotype(), [{}], lod="x")


def test_shoulder_abduct_needs_a_side():
    assert people.shoulder_abduct(0.5, "left") == people.shoulder_abduct(0.5, "l")
    with pytest.raises(ValueError, match="side"):
        people.shoulder_abduct(0.5, "up")
