"""The VLM planner: LLaVA-NeXT backbone + ``planning`` LoRA + ``<goal>`` embedding + trajectory head.

``forward(batch) -> PlannerOutput`` in one multimodal forward pass (no text generation):

1. ``batch["depth"] [B, 1, H, W]`` clean metres (or ``batch["rgb"] [B, 3, H, W]`` 0..1 for the RGB
   ablation) -> 3-channel image at ``config.image_size`` (:meth:`VLMPlanner.processor`,
   :mod:`dearllava.data.processor`) -> Any-Resolution tiles ``[B, 1 + rows*cols, 3, tile, tile]``;
2. ``batch["goal"] [B, 3]`` (robot base frame, metres) -> planning prompt with ``<goal>``
   (coordinates as text, or as a learned embedding);
3. backbone with the ``planning`` adapter active (vision tower frozen, its adapters off) -> last
   hidden states ``[B, T, d]``;
4. trajectory head (float32): pooling -> MLP -> ``keypoints [B, 5, 3]`` and ``fear [B]``;
5. keypoints -> :func:`dearllava.geometry.spline.spline_trajectory` -> ``trajectory [B, M, 3]``.

Only the LoRA weights, the head and the goal encoder are trainable; see :mod:`.checkpoint` for
what is saved. ``VLMPlanner.from_pretrained(dir)`` rebuilds a planner from a checkpoint folder and
``planner.save_pretrained(dir)`` writes one (:mod:`dearllava.models.pretrained`).
"""

from __future__ import annotations

import contextlib
import logging
from pathlib import Path

import torch
from torch import nn

from dearllava.data.processor import Processor, ProcessorConfig
from dearllava.models.outputs import PlannerOutput
from dearllava.models.vlm.adapters import PLANNING_ADAPTER
from dearllava.models.vlm.backbone import LoraSpec, VLMBackbone
from dearllava.models.vlm.checkpoint import (
    check_vlm_files,
    load_vlm_parts,
    load_vlm_weights,
    read_vlm_config,
    save_vlm_checkpoint,
)
from dearllava.models.vlm.config import VLMPlannerConfig  # re-exported: defined in the light config module
from dearllava.models.vlm.goal import GoalEncoder
from dearllava.models.vlm.head import HeadConfig, TrajectoryHead, select_hypothesis
from dearllava.models.vlm.inputs import AnyResSplitter, PromptEncoder
from dearllava.models.vlm.prompt import ensure_goal_token

log = logging.getLogger(__name__)


def _pinpoint_holders(model, processor) -> list:
    """The objects whose ``image_grid_pinpoints`` LLaVA-NeXT reads (model config(s), image processor)."""
    holders = [model.config]
    inner = getattr(model, "model", None)
    if inner is not None and getattr(inner, "config", None) is not None and inner.config is not model.config:
        holders.append(inner.config)
    holders.append(processor.image_processor)
    return holders


def grid_pinpoints(model, processor, rows: int, cols: int) -> list[list[int]]:
    """The single grid pinpoint ``[[rows * tile, cols * tile]]`` (pixels) for this backbone."""
    ip = processor.image_processor
    crop = getattr(ip, "crop_size", None)
    tile = (
        crop.get("height") if isinstance(crop, dict) else getattr(crop, "height", None)
    ) or model.config.vision_config.image_size
    return [[rows * int(tile), cols * int(tile)]]


def set_anyres_grid(model, processor, rows: int, cols: int) -> None:
    """Use exactly one grid pinpoint ``[rows * tile, cols * tile]`` in the model and its processor."""
    pinpoints = grid_pinpoints(model, processor, rows, cols)
    for holder in _pinpoint_holders(model, processor):
        holder.image_grid_pinpoints = pinpoints


@contextlib.contextmanager
def anyres_grid(model, processor, pinpoints: list[list[int]] | None):
    """Within the block, the backbone uses ``pinpoints`` (None: leave them); restored afterwards.

    The planner and the grounding adapter share one backbone but may split images on different
    grids, so the planner sets its grid only around its own forward pass.
    """
    if pinpoints is None:
        yield
        return
    holders = _pinpoint_holders(model, processor)
    saved = [getattr(h, "image_grid_pinpoints", None) for h in holders]
    for h in holders:
        h.image_grid_pinpoints = pinpoints
    try:
        yield
    finally:
        for h, v in zip(holders, saved):
            h.image_grid_pinpoints = v


class VLMPlanner(nn.Module):
    """The trainable VLM planner (see module doc). ``forward(batch) -> PlannerOutput``.

    Args:
        config: :class:`VLMPlannerConfig`.
        backbone: an existing :class:`VLMBackbone` to share (e.g. with the grounding adapter); built
            from ``config.backbone`` when None.
        new_adapter: add a freshly initialised ``planning`` adapter (False when the caller loads a
            saved one, see :meth:`from_pretrained`).
        device_map: passed to ``from_pretrained`` when the backbone is built here.
    """

    def __init__(
        self,
        config: VLMPlannerConfig | None = None,
        backbone: VLMBackbone | None = None,
        new_adapter: bool = True,
        device_map=None,
    ):
        super().__init__()
        self.config = config = config or VLMPlannerConfig()
        if backbone is None:
            backbone = VLMBackbone.from_name(
                config.backbone, dtype=config.dtype, device_map=device_map, quantization=config.quantization
            )
        model, processor = backbone.model, backbone.processor
        # The planner's grid is set around its own passes only (see anyres_grid): a shared backbone
        # keeps its pinpoints for the grounding adapter.
        self._pinpoints = None if config.grid is None else grid_pinpoints(model, processor, *config.grid)
        self.goal_token_id = ensure_goal_token(processor.tokenizer, model)
        for name, p in model.named_parameters():  # resizing may have made new (trainable) embeddings
            if "lora_" not in name:
                p.requires_grad_(False)
        self.backbone = backbone
        if new_adapter:
            backbone.add_lora(PLANNING_ADAPTER, LoraSpec(r=config.lora_r, alpha=config.lora_alpha,
                                                          dropout=config.lora_dropout, targets=config.lora_targets,
                                                          vision_targets=config.vision_lora_targets))
        if config.gradient_checkpointing:
            backbone.enable_gradient_checkpointing()

        hidden = int(model.config.text_config.hidden_size)
        emb = model.get_input_embeddings().weight.detach()
        n_base = min(emb.shape[0], self.goal_token_id)  # rows of the original vocabulary
        base_rows = emb[:n_base].float()
        self.goal_encoder = GoalEncoder(hidden, config.goal_encoding, embedding_std=float(base_rows.std()))
        self.head = TrajectoryHead(
            HeadConfig(
                hidden=hidden,
                pooling=config.pooling,
                num_keypoints=config.num_keypoints,
                widths=config.head_widths,
                fear_width=config.fear_width,
                keypoints=config.head_keypoints,
                goal_skip=config.head_goal_skip,
                pool_queries=config.pool_queries,
                hypotheses=config.head_hypotheses,
            )
        )
        dev = emb.device
        self.goal_encoder.to(dev)
        self.head.to(dev)
        self.splitter = AnyResSplitter(processor.image_processor)
        self.prompts = PromptEncoder(processor, config.goal_encoding, config.template)
        if new_adapter and config.pooling == "attention" and config.pool_init == "goal":
            self.anchor_pooling_on_goal()

    @torch.no_grad()
    def anchor_pooling_on_goal(self) -> None:
        """Set the attention-pooling scores so ``<goal>`` starts with ``config.pool_init_weight``
        of the pooled vector (one forward pass on a blank depth image with the goal (2, 0, 0) m)."""
        h, w = self.config.image_size or (72, 128)
        batch = {
            "depth": torch.zeros(1, 1, h, w),
            "rgb": torch.zeros(1, 3, h, w),
            "goal": torch.tensor([[2.0, 0.0, 0.0]]),
        }
        was_training = self.training
        self.eval()
        try:
            with self._grid():
                pixels, sizes, tok = self.encode_inputs(batch)
                dev = pixels.device
                goal_vec = self.goal_encoder(batch["goal"].to(dev))
                hidden = self.backbone.hidden_states(
                    tok.input_ids.to(dev),
                    tok.attention_mask.to(dev),
                    pixels,
                    sizes,
                    tok.goal_mask.to(dev),
                    goal_vec,
                )
        finally:
            self.train(was_training)
        n = int(tok.attention_mask[0].sum())
        index = int(tok.goal_mask[0].nonzero()[0, 0])
        self.head.pool.anchor(hidden[0, :n], index, self.config.pool_init_weight)

    # ------------------------------------------------------------------ properties
    @property
    def image_size(self) -> tuple[int, int] | None:
        """Input size the :class:`~dearllava.models.inference.ModulePlanner` resizes depth to (or None)."""
        return self.config.image_size

    @property
    def processor(self) -> Processor:
        """The :class:`~dearllava.data.processor.Processor` of this planner's inputs (``max_depth``
        metres, ``image_size``, ``modality``): :meth:`encode_inputs` takes its backbone image."""
        c = self.config
        return Processor(ProcessorConfig(max_depth_m=c.max_depth, image_size=c.image_size, modality=c.modality))

    @property
    def hidden_size(self) -> int:
        return self.head.config.hidden

    def trainable_named_parameters(self) -> dict[str, nn.Parameter]:
        return {n: p for n, p in self.named_parameters() if p.requires_grad}

    def parameter_counts(self) -> dict[str, int]:
        """Parameter counts: ``lora`` (planning adapter), ``head``, ``goal`` (encoder), ``trainable``
        (their sum), ``backbone`` (base model without adapters)."""
        lora = sum(
            p.numel() for n, p in self.backbone.model.named_parameters() if f".{PLANNING_ADAPTER}." in n
        )
        adapters = sum(p.numel() for n, p in self.backbone.model.named_parameters() if "lora_" in n)
        base = sum(p.numel() for p in self.backbone.model.parameters()) - adapters
        head = sum(p.numel() for p in self.head.parameters())
        goal = sum(p.numel() for p in self.goal_encoder.parameters())
        return {"lora": lora, "head": head, "goal": goal, "trainable": lora + head + goal, "backbone": base}

    # ------------------------------------------------------------------ forward
    def encode_inputs(self, batch: dict):
        """Batch -> (pixel_values, image_sizes, TokenizedPrompts) on the backbone's device."""
        images = self.processor.backbone_image(batch)
        device = self.backbone.input_embeddings().weight.device
        pixels, sizes = self.splitter(images.to(device))
        h, w = images.shape[-2:]
        tok = self.prompts(batch["goal"], int(h), int(w))
        return pixels, sizes, tok

    def _grid(self):
        """Context in which the backbone splits images on this planner's grid."""
        return anyres_grid(self.backbone.model, self.backbone.processor, self._pinpoints)

    def forward(self, batch: dict) -> PlannerOutput:
        """``batch`` -> :class:`PlannerOutput` (see :meth:`_forward`), on this planner's Any-Res grid."""
        with self._grid():
            return self._forward(batch)

    def _forward(self, batch: dict) -> PlannerOutput:
        """``batch`` (see :class:`dearllava.data.dataset.PlannerDataset`) -> :class:`PlannerOutput`
        (``keypoints [B, K, 3]``, ``trajectory [B, M, 3]`` robot base frame metres, ``fear [B]``)."""
        from dearllava.geometry.spline import spline_trajectory

        if self.backbone.active != PLANNING_ADAPTER:
            self.backbone.use(PLANNING_ADAPTER)
        pixels, sizes, tok = self.encode_inputs(batch)
        device = pixels.device
        ids = tok.input_ids.to(device)
        mask = tok.attention_mask.to(device)
        goal_mask = tok.goal_mask.to(device)
        goal_vec = self.goal_encoder(batch["goal"].to(device))
        hidden = self.backbone.hidden_states(ids, mask, pixels, sizes, goal_mask, goal_vec)
        candidates, logits, fear = self.head.forward_hypotheses(hidden, mask, batch["goal"].to(device))
        B, H = candidates.shape[:2]
        trajectories = spline_trajectory(candidates.flatten(0, 1), step=self.config.spline_step)
        trajectories = trajectories.view(B, H, *trajectories.shape[1:])
        out = PlannerOutput(keypoints=select_hypothesis(candidates, logits),
                            trajectory=select_hypothesis(trajectories, logits), fear=fear)
        if H > 1:  # every candidate too, for the training objective (PlanningTask)
            out.candidates, out.candidate_trajectories, out.candidate_logits = candidates, trajectories, logits
        return out

    def token_counts(self, height: int, width: int) -> dict[str, int]:
        """Sequence length of one planning prompt for an ``H x W`` image: ``image``, ``text``, ``total``."""
        with self._grid():
            return self._token_counts(height, width)

    def _token_counts(self, height: int, width: int) -> dict[str, int]:
        import numpy as np

        n_img = self.prompts.num_image_tokens(height, width)
        tok = self.prompts(torch.tensor(np.array([[3.2, -1.05, 0.0]], np.float32)), height, width)
        total = int(tok.attention_mask.sum())
        return {"image": n_img, "text": total - n_img, "total": total}

    # ------------------------------------------------------------------ checkpoints
    def save_pretrained(self, directory: str | Path) -> Path:
        """Write the trained parts and ``config.json`` into ``directory`` (created); returns it."""
        return save_vlm_checkpoint(self, directory)

    @classmethod
    def from_pretrained(
        cls, directory: str | Path, device: str | torch.device = "cpu", backbone: VLMBackbone | None = None
    ) -> VLMPlanner:
        """Rebuild a planner from a checkpoint folder (:mod:`.checkpoint`), in eval mode.

        The base backbone is loaded by the name in ``config.json`` (``"tiny"`` from package data), then
        the saved ``planning`` adapter, the head and the goal encoder. ``backbone``: an existing
        :class:`~dearllava.models.vlm.backbone.VLMBackbone` to add the adapter to (shared with grounding).
        """
        d = Path(directory)
        cfg = read_vlm_config(d)
        config = VLMPlannerConfig.from_dict(cfg["config"])
        device = torch.device(device)
        device_map = {"": device} if device.type == "cuda" else None
        check_vlm_files(d)  # a corrupt file fails before the backbone is loaded
        planner = cls(config, backbone=backbone, new_adapter=False, device_map=device_map)
        load_vlm_parts(planner, d, cfg)
        planner.to(device)
        return planner.eval()

    def load_weights(self, directory: str | Path) -> list[str]:
        """Load a checkpoint's adapter, head and goal encoder into this planner (same config, or LoRA
        on more projections: :func:`~dearllava.models.vlm.checkpoint.load_vlm_weights`); returns
        the LoRA modules the checkpoint did not have."""
        return load_vlm_weights(self, directory)

    def save_checkpoint(self, directory: str | Path) -> Path:
        """Alias of :meth:`save_pretrained` (the trainer's name)."""
        return self.save_pretrained(directory)


def load_vlm_planner(directory: str | Path, device: str | torch.device = "cpu", backbone=None) -> VLMPlanner:
    """Alias of :meth:`VLMPlanner.from_pretrained`; the ``vlm`` loader of
    :func:`dearllava.models.registry.load_planner`."""
    return VLMPlanner.from_pretrained(directory, device, backbone=backbone)
