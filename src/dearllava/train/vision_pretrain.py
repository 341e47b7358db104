"""``dearllava model pretrain-tiny``: pretrain the tiny backbone's vision tower on simulator labels.

The one place that joins the simulator's labelled views (:class:`dearllava.sim.semantic_views.SemanticViewSet`),
optionally the depth images of iPlanner folders (:class:`dearllava.data.depth_views.DepthViewSet`),
and the model side (:func:`dearllava.models.vlm.vision_pretrain.pretrain_backbone_on_views`): models
never import the simulator, the simulator never imports models.
"""

from __future__ import annotations

from dearllava.errors import ConfigError
from dearllava.models.vlm.vision_pretrain_config import VisionPretrainConfig


def pretrain_tiny_backbone(worlds: list[str], out_dir, backbone: str = "tiny", views_per_world: int = 200,
                           image_hw: tuple[int, int] = (180, 320), seed: int = 0,
                           config: VisionPretrainConfig | None = None, progress: bool = True,
                           depth_data: list | None = None, depth_every: int = 1,
                           depth_grid: tuple[int, int] | None = (1, 1), max_depth: float = 10.0,
                           mesh_colours: bool = False, grid: tuple[int, int] | None = None) -> dict:
    """Render labelled views of built-in ``worlds`` (``views_per_world`` each, ``image_hw`` = (H, W)),
    pretrain ``backbone``'s vision tower on them, and ``save_pretrained`` model + processor into
    ``out_dir`` (with ``vision_pretrain.json``). With ``depth_data`` (iPlanner folders) the tower
    also learns the depth images' geometric labels (every ``depth_every``-th training image), laid
    out on the depth planner's ``depth_grid`` with its ``max_depth``. ``mesh_colours``: the views draw
    people with skin, shirt and trousers (:class:`~dearllava.sim.camera.Renderer`). ``grid``: the Any-Res grid
    (rows, cols) the views are split on, e.g. the grounding adapter's for larger renders (None: the
    backbone's). Returns the JSON record (worlds, views, config, accuracies)."""
    config = VisionPretrainConfig() if config is None else config
    from dearllava.data.depth_views import DepthViewSet  # these import torch: here, so the CLI's
    from dearllava.models.vlm.vision_pretrain import pretrain_backbone_on_views  # options stay light
    from dearllava.sim.semantic_views import SemanticViewSet

    if not worlds:
        raise ConfigError("pretrain_tiny_backbone: no worlds given")
    if views_per_world < 1:
        raise ConfigError(f"pretrain_tiny_backbone: views per world must be >= 1, got {views_per_world}")
    if grid is not None and (len(grid) != 2 or not all(isinstance(v, int) and 1 <= v <= 8 for v in grid)):
        raise ConfigError(f"pretrain_tiny_backbone: grid must be (rows, cols) with 1..8 tiles each, got {grid!r}")
    views = SemanticViewSet(list(worlds), views_per_world, tuple(image_hw), seed, mesh_colours=mesh_colours)
    depth = None if not depth_data else DepthViewSet(list(depth_data), every=depth_every, max_depth=max_depth)
    return pretrain_backbone_on_views(views, out_dir, backbone=backbone, seed=seed, config=config, progress=progress,
                                      depth_views=depth, depth_grid=depth_grid, max_depth=max_depth,
                                      grid=None if grid is None else tuple(grid))
