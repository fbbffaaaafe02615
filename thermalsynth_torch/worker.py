"""What a dataset worker builds once and every sample reads: :class:`WorkerState`.

The state holds a GL context (through the renderer), the body model and
caches, so it is built lazily inside each loader worker process and never
pickled; :func:`~thermalsynth_torch.sample.render_sample` takes it with the
sample's own generator.
"""
from __future__ import annotations

import collections
import dataclasses
import os

import numpy as np

from .backgrounds import make_background_source
from .backgrounds.base import BackgroundClip, BackgroundSource
from .body_pool import BodyPool
from .config import Config
from .people import BodyModel
from .postprocess import ForegroundPipeline, composite_mode
from .render import RenderMesh
from .scene import HarbourScene
from .shader import ThermalShader
from .warp import warp_reach_mask, water_homography
from .weather import SceneDistances, scene_distance_m


def occluder_meshes(scene: HarbourScene) -> list[RenderMesh]:
    """The scene's static occluders as render meshes (black: they only hide)."""
    return [RenderMesh.solid(m.vertices, m.faces, (0.0, 0.0, 0.0), m.label, m.name) for m in scene.meshes]


@dataclasses.dataclass
class WorkerState:
    """Per-process state of the sample pipeline.

    ``scene``: camera, quay and occluders; ``source``: the background clips;
    ``body``: the parametric body model; ``shader`` and ``pipeline``: the
    thermal shader and the post-processing (blur, noise, JPEG, composite);
    ``homography``: (3, 3) float64, frame pixels -> warped-sample pixels;
    ``occluders``: the scene's occluders as render meshes; ``bg_cache``:
    background index -> clip, least recently used first (at most
    ``dataset.background_cache`` entries); ``pid``: the process that built
    it (a forked child must build its own); ``body_pool``: the shared
    phenotypes of ``people.body_pool`` (None when that is 0; made on first
    use by :meth:`pool` otherwise).
    """

    scene: HarbourScene
    source: BackgroundSource
    body: BodyModel
    shader: ThermalShader
    pipeline: ForegroundPipeline
    homography: np.ndarray
    occluders: list[RenderMesh]
    bg_cache: collections.OrderedDict[int, BackgroundClip]
    pid: int
    body_pool: BodyPool | None = None
    scene_distances: SceneDistances | None = None
    crop_reach: np.ndarray | None = None

    def warp_reach(self, cfg: Config) -> np.ndarray:
        """Bool (H, W): the frame pixels the water warp reads
        (:func:`~thermalsynth_torch.warp.warp_reach_mask`), made on first use."""
        if self.crop_reach is None:
            self.crop_reach = warp_reach_mask(self.homography, self.scene.frame_size, cfg.warp.height,
                                              cfg.warp.width)
        return self.crop_reach

    def weather_geometry(self) -> SceneDistances:
        """The scene's distances per pixel (:func:`~thermalsynth_torch.weather.scene_distance_m`),
        made on first use: only clips with mist or rain need them."""
        if self.scene_distances is None:
            sc = self.scene
            self.scene_distances = scene_distance_m(sc.camera, sc.frame_size, sc.drop_m, sc.wall_batter_m,
                                                    sc.occlusion_mask)
        return self.scene_distances

    def pool(self, cfg: Config) -> BodyPool:
        """The worker's :class:`~thermalsynth_torch.body_pool.BodyPool` for ``cfg`` (made or remade when
        ``people.body_pool``, ``people.body_pool_refresh`` or ``seed`` differ from the one held)."""
        pc, pool = cfg.people, self.body_pool
        if pool is None or (pool.size, pool.refresh, pool.seed) != (pc.body_pool, pc.body_pool_refresh, cfg.seed):
            pool = self.body_pool = BodyPool(pc.body_pool, pc.body_pool_refresh, cfg.seed, self.body)
        return pool

    @classmethod
    def from_config(cls, cfg: Config) -> WorkerState:
        """Build the state in this process (no GL context yet: the renderer opens it at the first render)."""
        scene = HarbourScene.from_config(cfg)
        return cls(scene=scene, source=make_background_source(cfg), body=BodyModel(),
                   shader=ThermalShader.from_config(cfg.shader),
                   pipeline=ForegroundPipeline.from_config(cfg.postprocess, composite_mode(cfg.shader)),
                   homography=water_homography(cfg.warp.polygon, cfg.warp.height, cfg.warp.width),
                   occluders=occluder_meshes(scene), bg_cache=collections.OrderedDict(), pid=os.getpid())
