"""People: posed, part-labelled human meshes from ``anny``, in one body frame.

A thin wrapper over the ``anny`` parametric body model (NAVER Labs, Apache-2.0),
used by the dataset's workers to get the same person in the few poses of a clip.

Body frame (every mesh this module returns)
-------------------------------------------
Metres, right-handed, +Z up. The origin is on the floor (the lowest vertex of
the rest pose is at Z = 0) midway between the feet (between the two ankle
joints, ``foot.L``/``foot.R`` bone heads, in X and Y). The person faces +Y and
+X is the person's RIGHT side, so the left hand is at -X.

anny's own frame is also Z-up metres, but the person faces -Y with the left
side at +X; the body frame is anny's rotated 180 deg about Z and translated.

Rest pose
---------
Standing upright, arms hanging down along the body: upper arms
:data:`ARM_HANG_DEG` away from the vertical, out to the side, elbows bent
:data:`ELBOW_REST_DEG` (forearms slightly forward). anny's template is an
A-pose (arms ~43 deg from vertical, elbows bent ~43 deg forwards), so the arms
are brought down by a default rotation at ``upperarm01.L/R`` and the elbows
straightened at ``lowerarm01.L/R``, computed per phenotype from its skeleton;
``{}`` (a pose with no entries) is this arms-down pose.

Poses
-----
``Pose = dict[str, (rx, ry, rz)]``: axis-angle rotation vectors in radians,
expressed in BODY-FRAME axes of the rest pose and applied at the joints of
:data:`JOINTS`, as in SMPL: a joint's rotation turns everything below it in
the chain about the joint, and the chain composes (a child's rotation vector
is in the rest-pose axes carried along by its parents' rotations, so
``elbow_bend`` still bends the elbow of a raised arm). Joints map to anny
bones by :data:`JOINT_BONES`. Signs (right-hand rule about the body axes):

* +X (right) rotations swing what hangs below a joint FORWARD (+Y) and what
  stands above it backward: ``hip_flex(a) = shoulder_flex(a) =
  elbow_bend(a) = (a, 0, 0)``; the knee bends the other way, ``knee_bend(a) =
  (-a, 0, 0)`` (foot goes backward, towards -Y, and up); a forward bend of
  the trunk, head or foot tip-down are negative: ``spine_bend(a) = (-a, 0,
  0)``.
* Abduction (arm sideways and up): ``(0, +a, 0)`` for the left arm (hand goes
  to -X), ``(0, -a, 0)`` for the right one: ``shoulder_abduct(a, side)``.

Parts
-----
:data:`PARTS` ids = tuple index; left/right merged. Each vertex gets the part
whose bones carry the largest summed skinning weight (:data:`_BONE_PARTS`
maps bone names to parts; the neck goes with the head). Skinning weights are
used rather than anny's UV segmentation image because that image only labels
head, hands and feet (the rest is one "body" region) and the reduced
topologies have no texture coordinates; the two agree on the full mesh
(tests/test_people.py). Each face takes the majority part of its three
vertices (the first vertex's when all three differ).

Phenotypes
----------
:class:`Phenotype` holds anny's six "default" phenotype values, all in [0, 1]
(anny clamps outside that range, so this module refuses such values): gender
(0 male, 1 female), age, muscle, weight, height, proportions (0 ideal, 1
uncommon). anny's age anchors its blend shapes at -1/3 newborn, 0 baby,
1/3 child, 2/3 young adult, 1 old; anny's shape calibration
(``data/shape_calibration``, fitted to WHO height-for-age) maps age to
"morphological" years by piecewise-linear anchors: 0 -> 0 y, 0.05 -> 1 y,
0.215 -> 4 y, 0.415 -> 11 y, 0.67 -> 16 y, 0.77 -> 18 y, 0.83 -> 64 y,
1.0 -> 110 y (:func:`age_to_years`, :func:`years_to_age`).
:func:`sample_phenotype` draws the age in years from a mixture (see there) and
the other values from anny's calibrated age-conditional Beta distributions,
then measures ``height_m`` on the rest mesh.

Levels of detail
----------------
:data:`LOD_LEVELS`, full to coarsest: ``"default"`` (anny's full mesh,
topology ``"anny"``, 13 718 vertices), then anny's reduced topologies
``notoes`` (12 272), ``notoes_collapse10pc`` (1 229), ``notoes_collapse5pc``
(615), ``notoes_collapse3pc`` (369), all with the same skeleton and
phenotypes (anny re-projects them onto the full body). :func:`choose_lod` picks
one from the on-screen height; see benchmarks/people_lod.py for the numbers.

Offline
-------
``anny.Anny`` builds from the files shipped inside the anny wheel
(``anny/data``: MakeHuman mesh, targets, rigs, cached orientations,
topologies) and caches the result under ``$ANNY_CACHE_DIR`` (default
``~/.cache/anny``); nothing downloads. anny's only network access
(``anny.paths.download_noncommercial_data``) is for the SMPL/SMPL-X
topologies, which this module never asks for; a build into an empty cache
with every socket call blocked works (checked by hand: 53 s for the full
mesh, 4.6 s more for ``notoes_collapse3pc``). The first build of a topology
takes ~5-55 s (the reduced ones need ``warp-lang`` for the projection onto the
full mesh); later loads take ~0.01-2 s (plus ~2 s to import anny).
"""
from __future__ import annotations

import contextlib
import dataclasses
import math
import threading
from collections import OrderedDict
from collections.abc import Mapping, Sequence

import numpy as np
import torch

# The pose convention is shared with the motions: one definition of the joints,
# the rest-pose arm angles, the sign helpers, pose validation and rotations.
from .motion.pose import (  # noqa: F401
    ARM_HANG_DEG,
    ELBOW_REST_DEG,
    JOINTS,
    Pose,
    elbow_bend,
    hip_flex,
    knee_bend,
    pose_arrays,
    pose_to_array,
    rotation_between,
    rotvec_to_matrix,
    shoulder_abduct,
    shoulder_flex,
    spine_bend,
)

pose_array = pose_to_array
"""Validate a :data:`Pose` -> (len(JOINTS), 3) float64 rotation vectors (``motion.pose.pose_to_array``)."""

PARTS: tuple[str, ...] = (
    "head", "torso", "upper_arm", "lower_arm", "hand", "upper_leg", "lower_leg", "foot",
)
"""Body part names; a part's id is its index (``vertex_part``, ``face_part``)."""

JOINT_BONES: dict[str, str] = {
    "spine": "spine03",  # lumbar: bends the whole trunk above the navel
    "chest": "spine01",  # upper thoracic
    "neck": "neck01",
    "l_shoulder": "upperarm01.L", "r_shoulder": "upperarm01.R",
    "l_elbow": "lowerarm01.L", "r_elbow": "lowerarm01.R",
    "l_hip": "upperleg01.L", "r_hip": "upperleg01.R",
    "l_knee": "lowerleg01.L", "r_knee": "lowerleg01.R",
    "l_ankle": "foot.L", "r_ankle": "foot.R",
}
"""anny bone rotated by each joint (``.L`` = the person's left, -X here)."""

LOD_LEVELS: tuple[str, ...] = (
    "default", "notoes", "notoes_collapse10pc", "notoes_collapse5pc", "notoes_collapse3pc",
)
"""Available topologies, full mesh first, coarsest last."""

LOD_THRESHOLDS_PX: tuple[tuple[float, str], ...] = (
    (150.0, "default"),
    (80.0, "notoes_collapse10pc"),
    (48.0, "notoes_collapse5pc"),
    (0.0, "notoes_collapse3pc"),
)
"""(minimum on-screen height in px, LOD), tallest first: a figure gets the first
LOD whose minimum it reaches. From benchmarks/people_lod.py: a LOD is used only
where its silhouette differs from the full mesh's by fewer pixels than the full
mesh moved by 0.25 px does (3pc: up to ~43 px tall, 5pc up to ~85 px, 10pc up to
~142 px); switches sit between the measured heights, on the safe side.
``notoes`` would pass everywhere but saves nothing measurable, so close figures
keep the full mesh (and its toes)."""

PHENOTYPE_FIELDS: tuple[str, ...] = ("gender", "age", "muscle", "weight", "height", "proportions")
"""anny's default phenotype labels, in anny's order."""

# anny's shape calibration (data/shape_calibration/{boys,girls}.pth,
# morphological_age_mapping): anny age value -> morphological age in years.
_AGE_ANCHORS = np.array([0.0, 0.05, 0.215, 0.415, 0.67, 0.77, 0.83, 1.0])
_YEARS_ANCHORS = np.array([0.0, 1.0, 4.0, 11.0, 16.0, 18.0, 64.0, 110.0])

# Rotation taking anny's frame (faces -Y, left at +X) to the body frame.
_ANNY_TO_BODY = np.diag([-1.0, -1.0, 1.0])

# Bone-name prefixes -> part; first match wins (checked in this order).
_BONE_PARTS: tuple[tuple[str, str], ...] = (
    ("head", "head"), ("neck", "head"), ("eye", "head"), ("jaw", "head"), ("tongue", "head"),
    ("upperarm", "upper_arm"), ("lowerarm", "lower_arm"),
    ("wrist", "hand"), ("metacarpal", "hand"), ("finger", "hand"),
    ("upperleg", "upper_leg"), ("lowerleg", "lower_leg"),
    ("foot", "foot"), ("toe", "foot"),
    ("root", "torso"), ("pelvis", "torso"), ("spine", "torso"), ("clavicle", "torso"),
    ("shoulder", "torso"), ("breast", "torso"),
)

_REST_CACHE_SIZE = 32
"""Rest bodies kept per LOD by default (least recently used dropped first)."""


# --------------------------------------------------------------------------- phenotypes


def age_to_years(age: float) -> float:
    """anny age value in [0, 1] -> morphological age in years (anny's calibration)."""
    return float(np.interp(age, _AGE_ANCHORS, _YEARS_ANCHORS))


def years_to_age(years: float) -> float:
    """Morphological age in years [0, 110] -> anny age value in [0, 1]."""
    return float(np.interp(years, _YEARS_ANCHORS, _AGE_ANCHORS))


@dataclasses.dataclass(frozen=True)
class Phenotype:
    """anny phenotype values, each in anny's range [0, 1] (0.5 = average).

    gender: 0 male .. 1 female; age: see :func:`age_to_years` (0.5 = 12.7 y,
    0.77 = 18 y, 0.83 = 64 y); muscle, weight: min .. max; height: short ..
    tall for the age; proportions: 0 ideal .. 1 uncommon. ``height_m`` is the
    standing height in metres measured on the rest mesh (top of the head minus
    the floor), filled in by :func:`sample_phenotype` and
    :meth:`BodyModel.measure`; None until measured. It is derived, so it is
    not part of the body's identity: meshes depend on the six values only.
    """

    gender: float = 0.5
    age: float = 0.5
    muscle: float = 0.5
    weight: float = 0.5
    height: float = 0.5
    proportions: float = 0.5
    height_m: float | None = dataclasses.field(default=None, compare=False)

    def __post_init__(self) -> None:
        for name in PHENOTYPE_FIELDS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise TypeError(f"Phenotype.{name} must be a real number, got {value!r}")
            if not (0.0 <= float(value) <= 1.0):  # also rejects NaN
                raise ValueError(
                    f"Phenotype.{name}={value!r} is outside anny's range [0, 1] "
                    "(anny would silently clamp it)"
                )
            object.__setattr__(self, name, float(value))
        if self.height_m is not None and not (float(self.height_m) > 0.0):
            raise ValueError(f"Phenotype.height_m must be positive metres or None, got {self.height_m!r}")

    @property
    def age_years(self) -> float:
        """Morphological age in years (anny's calibration)."""
        return age_to_years(self.age)

    def values(self) -> tuple[float, ...]:
        """The six anny values in :data:`PHENOTYPE_FIELDS` order."""
        return tuple(getattr(self, name) for name in PHENOTYPE_FIELDS)


def _load_shape_calibration() -> dict[str, dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]]:
    """anny's age-conditional Beta tables: {"boys"|"girls": {field: (ages, alpha, beta)}}."""
    from anny.paths import get_anny_root_dir

    out = {}
    for sex in ("boys", "girls"):
        state = torch.load(
            get_anny_root_dir() / "data" / "shape_calibration" / f"{sex}.pth",
            weights_only=True, map_location="cpu",
        )
        out[sex] = {
            field: tuple(
                state[f"conditional_{field}_distribution"][key].double().numpy()
                for key in ("age_anchors", "alpha_anchors", "beta_anchors")
            )
            for field in ("height", "weight", "muscle", "proportions")
        }
    return out


_CALIBRATION: dict | None = None

AGE_GROUPS: tuple[tuple[str, float, float, float], ...] = (
    ("child", 0.12, 4.0, 14.0),
    ("adult", 0.73, 15.0, 65.0),
    ("elderly", 0.15, 65.0, 90.0),
)
"""(group, probability, min years, max years) of :func:`sample_phenotype`'s age."""


def sample_phenotype(
    rng: np.random.Generator, body: BodyModel | None = None, measure: bool = True
) -> Phenotype:
    """Draw a person: children, adults, elderly, slim to heavy; deterministic in ``rng``.

    Age in years: 12 % children uniform in [4, 14), 73 % adults in [15, 65),
    15 % elderly in [65, 90) (:data:`AGE_GROUPS`), mapped to anny's age by
    :func:`years_to_age`. Gender uniform in [0, 1] (anny's own sampler does the
    same; <= 0.5 uses the boys' tables). Height, weight, muscle and
    proportions are Beta draws whose parameters are interpolated at that age
    from anny's WHO-calibrated tables (``anny/data/shape_calibration``, as in
    ``anny.shape_distribution.SimpleShapeDistribution``): heights follow the
    height-for-age spread, weight and muscle are wide and U-shaped for adults
    (slim and heavy people are both common).

    ``height_m`` is then measured on the full-mesh rest pose by ``body`` (or a
    process-wide CPU :class:`BodyModel`; ~3-7 ms, plus the one-time anny load;
    the rest state stays cached for :meth:`BodyModel.posed_meshes`), unless
    ``measure`` is False (no anny needed; ``height_m`` None). The draws from
    ``rng`` are the same either way.
    """
    global _CALIBRATION
    if _CALIBRATION is None:
        _CALIBRATION = _load_shape_calibration()
    probs = np.array([g[1] for g in AGE_GROUPS])
    group = AGE_GROUPS[int(rng.choice(len(AGE_GROUPS), p=probs / probs.sum()))]
    years = rng.uniform(group[2], group[3])
    age = years_to_age(years)
    gender = rng.uniform(0.0, 1.0)
    tables = _CALIBRATION["boys" if gender <= 0.5 else "girls"]
    values = {}
    for field in ("height", "weight", "muscle", "proportions"):
        ages, alpha, beta = tables[field]
        a = max(float(np.interp(age, ages, alpha)), 1e-3)
        b = max(float(np.interp(age, ages, beta)), 1e-3)
        values[field] = float(np.clip(rng.beta(a, b), 0.0, 1.0))
    phenotype = Phenotype(gender=float(gender), age=age, **values)
    if not measure:
        return phenotype
    return (BodyModel() if body is None else body).measure(phenotype)


# --------------------------------------------------------------------------- meshes


@dataclasses.dataclass(frozen=True, eq=False)
class BodyMesh:
    """One posed body in the body frame (module docstring). Arrays are read-only.

    vertices: float32 (V, 3) metres; faces: int32 (F, 3) triangles (shared
    between meshes of one LOD); vertex_part / face_part: int8 ids into
    :data:`PARTS`; height_m: standing height of this body (rest pose, not the
    posed extent), metres.
    """

    vertices: np.ndarray
    faces: np.ndarray
    vertex_part: np.ndarray
    face_part: np.ndarray
    height_m: float


def choose_lod(projected_height_px: float) -> str:
    """LOD for a figure ``projected_height_px`` pixels tall on screen (:data:`LOD_THRESHOLDS_PX`)."""
    h = float(projected_height_px)
    if not h >= 0.0:  # negative or NaN
        raise ValueError(f"projected_height_px must be >= 0, got {projected_height_px!r}")
    for min_px, lod in LOD_THRESHOLDS_PX:
        if h >= min_px:
            return lod
    return LOD_THRESHOLDS_PX[-1][1]


def _check_lod(lod: str) -> str:
    if lod not in LOD_LEVELS:
        raise ValueError(f"unknown LOD {lod!r}; available: {', '.join(LOD_LEVELS)}")
    return lod


def _anny_topology(lod: str) -> str:
    """Our LOD name -> anny's ``topology`` argument (anny calls its full mesh "anny")."""
    return "anny" if lod == "default" else lod


# One anny model per (topology, device) per process: workers share nothing, but
# several BodyModel objects in one process share the same (large) model.
_MODELS: dict[tuple[str, str], _LodModel] = {}
_MODELS_LOCK = threading.Lock()


BATCH_MAX_VERTICES = 5000
"""Bodies of a LOD with at most this many vertices are skinned together by
:meth:`BodyModel.posed_meshes_many`. Measured (one thread, 3 poses per body):
on the coarse LODs (369-1229 vertices) one call for 16 bodies costs about as
much as 4-6 calls for one; on the full mesh (13,718 vertices) a call for 8
bodies took 1.5x as long as 8 calls for one."""


class _RestBody:
    """Per-phenotype rest state of one LOD, in the body frame (cached)."""

    __slots__ = ("vertices", "bone_poses", "default_rot", "parent_default_rot", "height_m")

    def __init__(self, vertices, bone_poses, default_rot, parent_default_rot, height_m):
        self.vertices = vertices  # (V, 3) anny's A-pose rest vertices, body frame
        self.bone_poses = bone_poses  # (J, 4, 4) anny's rest bone frames, body frame
        self.default_rot = default_rot  # (J, 3, 3) local rotations giving arms-down
        self.parent_default_rot = parent_default_rot  # (J, 3, 3) parent's cumulative default
        self.height_m = height_m


class _LodModel:
    """An ``anny.Anny`` of one topology plus what this module derives from it once."""

    def __init__(self, lod: str, device: str) -> None:
        import anny

        self.lod = lod
        self.device = torch.device(device)
        self.dtype = torch.float32
        # 'lbs' (dense torch) rather than the default 'warp_lbs': as fast on CPU
        # here (~3 ms for 3 poses) without Warp's kernel compilation and banner.
        with _quiet_warp():
            model = anny.Anny(topology=_anny_topology(lod), skinning_method="lbs")
        self.model = model.to(dtype=self.dtype, device=self.device).eval()
        labels = list(self.model.bone_labels)
        self.bone_labels = labels
        if list(self.model.phenotype_labels) != list(PHENOTYPE_FIELDS):
            raise RuntimeError(f"unexpected anny phenotype labels {self.model.phenotype_labels}")
        self.bone = {name: labels.index(name) for name in labels}
        self.joint_bones = torch.tensor([self.bone[JOINT_BONES[j]] for j in JOINTS], device=self.device)
        self.parents = list(self.model.bone_parents)
        self.chain = (self.model.kinematic_chain_levels, self.model.kinematic_chain_indices)
        faces = self.model.faces
        if faces.shape[1] != 3:
            faces = self.model.get_triangular_faces()
        self.faces = _readonly(faces.cpu().numpy().astype(np.int32))
        self.vertex_part = _readonly(_vertex_parts(self.model))
        self.face_part = _readonly(_face_parts(self.faces, self.vertex_part))
        self._rest_cache: OrderedDict[tuple[float, ...], _RestBody] = OrderedDict()
        self.rest_cache_size = _REST_CACHE_SIZE  # raised by BodyModel.reserve_rest_cache, never lowered
        self._blend_z: tuple[torch.Tensor, torch.Tensor] | None = None
        self._lock = threading.Lock()

    # ---- per phenotype

    def rest_body(self, phenotype: Phenotype) -> _RestBody:
        key = phenotype.values()
        with self._lock:
            hit = self._rest_cache.get(key)
            if hit is not None:
                self._rest_cache.move_to_end(key)
                return hit
        rest = self._build_rest(phenotype)
        with self._lock:
            self._rest_cache[key] = rest
            while len(self._rest_cache) > self.rest_cache_size:
                self._rest_cache.popitem(last=False)
        return rest

    def _coefficients(self, phenotype: Phenotype) -> torch.Tensor:
        m = self.model
        values = torch.tensor([phenotype.values()], dtype=self.dtype, device=self.device)
        _, pheno, local, facial = m.get_tensor_inputs(None, values, None, None)
        return m._get_phenotype_blendshape_coefficients(pheno, local, facial)

    def rest_height(self, phenotype: Phenotype) -> float:
        """Rest-pose height (metres) of ``phenotype``: the vertices' Z range,
        blended on the Z coordinate alone (~1 ms instead of the ~4 ms of a
        full rest body with its skeleton, which a measured phenotype that is
        then redrawn or rendered at another LOD would never use). Equal to
        :meth:`rest_body`'s ``height_m`` up to float32 rounding; never read
        from the rest-body cache, so that a phenotype measured again (a body
        pool generation evicted while samples of it are still in flight,
        :mod:`~thermalsynth_torch.blocks`) gets the same height whatever is
        cached."""
        if self._blend_z is None:
            self._blend_z = (self.model.template_vertices[:, 2].contiguous(),
                             self.model.blendshapes[:, :, 2].contiguous())
        template_z, shapes_z = self._blend_z
        z = template_z + self._coefficients(phenotype)[0] @ shapes_z
        return float(z.max() - z.min())

    def _build_rest(self, phenotype: Phenotype) -> _RestBody:
        m = self.model
        # The phenotype's blend-shape coefficients and rest skeleton, once per
        # phenotype (anny's forward() would redo them for every call).
        coeffs = self._coefficients(phenotype)
        rest = m.get_rest_model(coeffs)
        to_body = torch.as_tensor(_ANNY_TO_BODY, dtype=self.dtype, device=self.device)
        verts = rest["rest_vertices"][0] @ to_body.T
        poses = rest["rest_bone_poses"][0].clone()
        poses[:, :3, :3] = to_body @ poses[:, :3, :3]
        poses[:, :3, 3] = poses[:, :3, 3] @ to_body.T
        ankles = poses[[self.bone["foot.L"], self.bone["foot.R"]], :3, 3].mean(0)
        shift = torch.stack([-ankles[0], -ankles[1], -verts[:, 2].min()])
        verts = verts + shift
        poses[:, :3, 3] += shift
        heads = poses[:, :3, 3].double().cpu().numpy()
        default = _arms_down_rotations(heads, self.bone, len(self.bone_labels))
        parent_default = _parent_cumulative(default, self.parents)
        height = float(verts[:, 2].max() - verts[:, 2].min())
        as_t = lambda a: torch.as_tensor(a, dtype=self.dtype, device=self.device)  # noqa: E731
        return _RestBody(verts, poses, as_t(default), as_t(parent_default), height)

    # ---- per call

    def skin_many(self, rests: Sequence[_RestBody], rotvecs: Sequence[np.ndarray]) -> torch.Tensor:
        """Several bodies in one call: body ``k`` (``rests[k]``) in each of its
        poses ``rotvecs[k]`` (B_k, len(JOINTS), 3) -> (sum B_k, V, 3) vertices,
        body after body: the same vertices as one call per body, bit for bit
        (tests; anny's skinning product is one matrix product over the call,
        checked with 1 and 2 torch threads)."""
        from anny.utils.kinematics import forward_kinematic

        counts = [len(r) for r in rotvecs]
        batch = sum(counts)

        def per_pose(field: str) -> torch.Tensor:
            """A rest field of every body, repeated for each of its poses."""
            if len(rests) == 1:
                t = getattr(rests[0], field)
                return t.expand(batch, *t.shape)
            return torch.cat([getattr(r, field).expand(c, *getattr(r, field).shape)
                              for r, c in zip(rests, counts, strict=True)])

        default_rot, bone_poses = per_pose("default_rot"), per_pose("bone_poses")
        nbones = len(self.bone_labels)
        local = default_rot.clone()
        user = torch.as_tensor(rotvec_to_matrix(np.concatenate(rotvecs)), dtype=self.dtype, device=self.device)
        idx = self.joint_bones
        # A body-frame rotation at joint c, for a chain whose parents carry the
        # default (arms-down) rotation A_p, is A_p^T R A_p in the rest frame the
        # kinematics works in; then the joint's own default rotation applies.
        a_p = per_pose("parent_default_rot")[:, idx]
        local[:, idx] = a_p.transpose(-1, -2) @ user @ a_p @ default_rot[:, idx]
        deltas = torch.zeros(batch, nbones, 4, 4, dtype=self.dtype, device=self.device)
        deltas[..., :3, :3] = local
        deltas[..., 3, 3] = 1.0
        # 'local-ref' without reference orientations: delta c is a rotation about
        # bone c's rest head in rest-frame axes, composed down the chain. The
        # root's delta is its world pose; setting it to the rest pose keeps the
        # body where the rest pose puts it.
        root_rot = bone_poses[:, 0, :3, :3]
        deltas[:, 0, :3, :3] = root_rot
        deltas[:, 0, :3, 3] = (root_rot @ bone_poses[:, 0, :3, 3, None])[..., 0]
        transforms, _ = forward_kinematic(self.chain, bone_poses, deltas, "local-ref", None)
        return self.model.get_skinned_vertices(per_pose("vertices"), transforms)


@contextlib.contextmanager
def _quiet_warp():
    """Hide Warp's greeting and timing lines while anny builds a reduced topology.

    Only a first build (cache miss) uses Warp, for the projection onto the full
    mesh; Warp's previous log level is restored afterwards.
    """
    try:
        import warp
        import warp.config as config
        previous, config.log_level = config.log_level, warp.LOG_ERROR
    except Exception:  # no Warp, or another version without these names
        yield
        return
    try:
        yield
    finally:
        config.log_level = previous


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _bone_part(label: str) -> int:
    """Part id of an anny bone label."""
    low = label.lower()
    for prefix, part in _BONE_PARTS:
        if low.startswith(prefix):
            return PARTS.index(part)
    raise ValueError(f"no body part for anny bone {label!r}")


def _vertex_parts(model) -> np.ndarray:
    """int8 (V,) part of each vertex: the part with the largest summed skinning weight."""
    bone_part = torch.tensor([_bone_part(b) for b in model.bone_labels])
    weights = model.vertex_bone_weights.double().cpu()
    parts = bone_part[model.vertex_bone_indices.long().cpu()]
    per_part = torch.zeros(weights.shape[0], len(PARTS), dtype=torch.float64)
    per_part.scatter_add_(1, parts, weights)
    return per_part.argmax(1).numpy().astype(np.int8)


def _face_parts(faces: np.ndarray, vertex_part: np.ndarray) -> np.ndarray:
    """int8 (F,) majority part of each face's vertices (first vertex's if all differ)."""
    a, b, c = (vertex_part[faces[:, k]] for k in range(3))
    return np.where(b == c, b, a).astype(np.int8)


def _arms_down_rotations(heads: np.ndarray, bone: dict[str, int], nbones: int) -> np.ndarray:
    """(J, 3, 3) local rotations turning anny's A-pose into the arms-down rest pose.

    ``heads``: (J, 3) rest bone heads in the body frame. Per side: straighten
    the elbow (about its own hinge axis) to :data:`ELBOW_REST_DEG`, then swing
    the upper arm down to :data:`ARM_HANG_DEG` from the vertical, outwards.
    """
    rots = np.tile(np.eye(3), (nbones, 1, 1))
    for side, out_x in (("L", -1.0), ("R", 1.0)):
        shoulder = heads[bone[f"upperarm01.{side}"]]
        elbow = heads[bone[f"lowerarm01.{side}"]]
        wrist = heads[bone[f"wrist.{side}"]]
        upper, fore = elbow - shoulder, wrist - elbow
        hinge = np.cross(upper, fore)
        bend = math.atan2(np.linalg.norm(hinge), float(np.dot(upper, fore)))
        if np.linalg.norm(hinge) > 1e-9:
            hinge /= np.linalg.norm(hinge)
            rots[bone[f"lowerarm01.{side}"]] = rotvec_to_matrix(hinge * (math.radians(ELBOW_REST_DEG) - bend))
        hang = math.radians(ARM_HANG_DEG)
        target = np.array([out_x * math.sin(hang), 0.0, -math.cos(hang)])
        rots[bone[f"upperarm01.{side}"]] = rotation_between(upper, target)
    return rots


def _parent_cumulative(local: np.ndarray, parents: Sequence[int]) -> np.ndarray:
    """(J, 3, 3): for each bone, the product of its ancestors' local rotations (root first)."""
    cumulative = np.empty_like(local)
    for c, p in enumerate(parents):  # anny lists parents before children
        cumulative[c] = local[c] if p < 0 else cumulative[p] @ local[c]
    parent_cum = np.tile(np.eye(3), (len(parents), 1, 1))
    for c, p in enumerate(parents):
        if p >= 0:
            parent_cum[c] = cumulative[p]
    return parent_cum


def _lod_model(lod: str, device: str) -> _LodModel:
    key = (lod, str(device))
    with _MODELS_LOCK:
        model = _MODELS.get(key)
        if model is None:
            model = _LodModel(lod, device)
            _MODELS[key] = model
    return model


class BodyModel:
    """anny bodies, posed in batches; builds nothing until first used.

    ``topology``: the default LOD ("default" = anny's full mesh, or one of
    :data:`LOD_LEVELS`); ``device``: torch device for the skinning ("cpu").
    Each LOD's ``anny.Anny`` is built on first use, once per process, and
    reused by every BodyModel of that process (construct it in the DataLoader
    parent for free; workers build their own). ``$ANNY_CACHE_DIR`` (default
    ``~/.cache/anny``) holds anny's build cache.
    """

    def __init__(self, topology: str = "default", device: str = "cpu") -> None:
        self.topology = _check_lod(topology)
        self.device = str(torch.device(device))
        self.rest_cache_size = _REST_CACHE_SIZE

    def _lod(self, lod: str | None) -> _LodModel:
        model = _lod_model(self.topology if lod is None else _check_lod(lod), self.device)
        # the LOD models are shared by the BodyModels of a process: the largest reservation holds
        model.rest_cache_size = max(model.rest_cache_size, self.rest_cache_size)
        return model

    def reserve_rest_cache(self, n: int) -> int:
        """Keep at least ``n`` rest bodies per LOD (never shrinks; ~0.2 MB each
        on the full mesh). A pool of phenotypes reused over many clips
        (:mod:`~thermalsynth_torch.body_pool`) asks for room for all of its
        bodies so that they are built once. Returns the size now in force."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"rest cache size must be a positive integer, got {n!r}")
        self.rest_cache_size = max(self.rest_cache_size, int(n))
        return self.rest_cache_size

    def posed_meshes(
        self, phenotype: Phenotype, poses: Sequence[Pose], lod: str | None = None
    ) -> list[BodyMesh]:
        """The same body in each of ``poses``, skinned in one batched anny call.

        ``lod``: one of :data:`LOD_LEVELS` (default: this model's topology).
        Returns one :class:`BodyMesh` per pose, in the body frame; the faces
        and part arrays are shared between them.
        """
        return self.posed_meshes_many([(phenotype, poses, lod)])[0]

    def posed_meshes_many(
        self, requests: Sequence[tuple[Phenotype, Sequence[Pose], str | None]]
    ) -> list[list[BodyMesh]]:
        """Several bodies, each ``(phenotype, poses, lod)`` as for
        :meth:`posed_meshes`, whose list of meshes each gets, in order.

        The bodies of one coarse LOD (at most :data:`BATCH_MAX_VERTICES`
        vertices) are skinned in one anny call; the same vertices as one
        call per body, in a fraction of the time.
        """
        checked = []
        for phenotype, poses, lod in requests:
            if not isinstance(phenotype, Phenotype):
                raise TypeError(f"phenotype must be a Phenotype, got {type(phenotype).__name__}")
            if isinstance(poses, Mapping) or not isinstance(poses, Sequence) or len(poses) == 0:
                raise ValueError("poses must be a non-empty list of Pose dicts")
            checked.append((phenotype, pose_arrays(poses), self._lod(lod)))
        groups: dict[str, list[int]] = {}
        for k, (_, _, model) in enumerate(checked):
            groups.setdefault(model.lod, []).append(k)
        out: list[list[BodyMesh]] = [[] for _ in checked]
        # inference mode, not no_grad: no version counters or view tracking on the ~40 small tensor ops of
        # a body's skinning (0.8x its time; the same vertices)
        with torch.inference_mode():
            for members in groups.values():
                model = checked[members[0]][2]
                # one call per body on the fine meshes: there a batch is memory-bound and slower
                calls = [members] if len(model.vertex_part) <= BATCH_MAX_VERTICES else [[k] for k in members]
                for call in calls:
                    rest_of = [model.rest_body(checked[k][0]) for k in call]
                    verts = model.skin_many(rest_of, [checked[k][1] for k in call])
                    verts = verts.cpu().numpy().astype(np.float32, copy=False)
                    first = 0
                    for k, rest in zip(call, rest_of, strict=True):
                        n = len(checked[k][1])
                        out[k] = [BodyMesh(vertices=_readonly(verts[first + i]), faces=model.faces,
                                           vertex_part=model.vertex_part, face_part=model.face_part,
                                           height_m=rest.height_m) for i in range(n)]
                        first += n
        return out

    def rest_mesh(self, phenotype: Phenotype, lod: str | None = None) -> BodyMesh:
        """The body in the rest pose (standing, arms down)."""
        return self.posed_meshes(phenotype, [{}], lod=lod)[0]

    def measure(self, phenotype: Phenotype) -> Phenotype:
        """``phenotype`` with ``height_m`` measured on the full-mesh rest pose (metres)."""
        with torch.no_grad():
            height = _lod_model("default", self.device).rest_height(phenotype)
        return dataclasses.replace(phenotype, height_m=height)

    def vertex_part(self, lod: str | None = None) -> np.ndarray:
        """int8 (V,) part ids of a LOD's vertices (builds that LOD if needed)."""
        return self._lod(lod).vertex_part

    def bone_labels(self, lod: str | None = None) -> list[str]:
        """anny's bone labels (for debugging and tests)."""
        return list(self._lod(lod).bone_labels)

    def anny_model(self, lod: str | None = None):
        """The underlying ``anny.Anny`` (float32) of a LOD."""
        return self._lod(lod).model


__all__ = [
    "AGE_GROUPS", "ARM_HANG_DEG", "BodyMesh", "BodyModel", "ELBOW_REST_DEG", "JOINTS",
    "JOINT_BONES", "LOD_LEVELS", "LOD_THRESHOLDS_PX", "PARTS", "PHENOTYPE_FIELDS", "Phenotype",
    "Pose", "age_to_years", "choose_lod", "elbow_bend", "hip_flex", "knee_bend", "pose_array",
    "sample_phenotype", "shoulder_abduct", "shoulder_flex", "spine_bend", "years_to_age",
]
